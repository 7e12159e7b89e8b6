"""Ingest, idempotency, rejected input, query, listing, deletion, rerun, export/import."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import cloud, snapshot, write_clouds

from index import BadRequest, Conflict, NotFound


def test_ingest_is_idempotent(db: Any, tmp_path: Path) -> None:
    write_clouds(tmp_path / "in", 5)
    rep = db.ingest([tmp_path / "in"], label="a", meta={"site": "X"})
    assert (rep["stored"], rep["exists"], rep["failed"]) == (5, 0, 0)
    assert [i["name"] for i in rep["items"]] == [f"s{i:03d}" for i in range(5)]
    again = db.ingest([str(tmp_path / "in" / "*.npy")], label="a")
    assert (again["stored"], again["exists"]) == (0, 5)
    assert again["fit_ids"] == rep["fit_ids"]
    assert len(db.list_fits()) == 5
    # same points under another file name: already stored, not duplicated
    np.save(tmp_path / "copy.npy", cloud(0))
    assert db.ingest([tmp_path / "copy.npy"])["exists"] == 1
    # a new config of the same scan is a new fit of the same scan
    more = db.ingest([tmp_path / "in" / "s000.npy"], options={"extra": 1})
    assert more["stored"] == 1 and more["items"][0]["scan_id"] == rep["items"][0]["scan_id"]
    assert db.check()["ok"]


@pytest.mark.parametrize("kind", ["missing", "garbage", "nan", "too_few", "wrong_shape"])
def test_rejected_input_changes_nothing(db: Any, tmp_path: Path, kind: str) -> None:
    write_clouds(tmp_path / "in", 3)
    db.ingest([tmp_path / "in"], label="a")
    before = snapshot(db)
    bad = tmp_path / f"bad_{kind}.xyz"
    if kind == "garbage":
        bad.write_bytes(b"\x00\x01garbage\xff" * 50)
    elif kind == "nan":
        bad.write_text("1 2 3\nnan 0 0\n" * 20)
    elif kind == "too_few":
        bad.write_text("1 2 3\n")
    elif kind == "wrong_shape":
        bad.write_text("1 2 3 4\n" * 20)
    rep = db.ingest([bad])
    assert rep["failed"] == 1 and bad.name in rep["items"][0]["path"]
    assert rep["items"][0]["error"]
    with pytest.raises(BadRequest):
        db.ingest_points(np.full((30, 3), np.nan), name="nan")
    with pytest.raises(BadRequest):
        db.import_(bad)
    with pytest.raises((BadRequest, NotFound)):
        db.query(path=bad)
    db.index.save()
    assert snapshot(db) == before


def test_bad_file_does_not_stop_batch(db: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 4)
    (tmp_path / "in" / "broken.txt").write_text("not numbers\n")
    rep = db.ingest([tmp_path / "in", tmp_path / "nonexistent.ply"])
    assert rep["stored"] == 4 and rep["failed"] == 2
    failed = sorted(Path(i["path"]).name for i in rep["items"] if i["status"] == "failed")
    assert failed == ["broken.txt", "nonexistent.ply"]
    assert len(files) == 4


def test_label_conflict_is_reported(db: Any) -> None:
    db.ingest_points(cloud(1), name="x", label="a")
    with pytest.raises(BadRequest, match="label"):
        db.ingest_points(cloud(2), name="x", label="b")


def test_argument_checks(db: Any) -> None:
    with pytest.raises(BadRequest, match="seed"):
        db.ingest([], seed=-1)
    with pytest.raises(BadRequest, match="jobs"):
        db.ingest([], jobs=0)
    with pytest.raises(BadRequest, match="models"):
        db.ingest([], models="superquadric")
    with pytest.raises(BadRequest, match="exactly one"):
        db.query()
    with pytest.raises(NotFound):
        db.query(fit_id=123)
    with pytest.raises(NotFound):
        db.get_fit(5)
    with pytest.raises(NotFound):
        db.delete_specimen(name="nobody")


def test_query_filters_and_exclusion(db: Any) -> None:
    for i in range(12):
        db.ingest_points(cloud(i), name=f"n{i}", label="even" if i % 2 == 0 else "odd",
                         meta={"site": "A" if i < 6 else "B"})
    res = db.query(fit_id=1, k=20)
    assert res["space"] == "fake-3d-v1"
    assert [r["fit_id"] for r in res["results"]].count(1) == 0 and len(res["results"]) == 11
    d = [r["distance"] for r in res["results"]]
    assert d == sorted(d)
    odd = db.query(fit_id=1, k=3, label="odd")["results"]
    assert len(odd) == 3 and all(r["label"] == "odd" for r in odd)
    b = db.query(fit_id=1, k=10, where={"site": "B"})["results"]
    assert sorted(r["name"] for r in b) == [f"n{i}" for i in sorted(range(6, 12), key=str)]
    assert db.query(fit_id=1, label="none")["results"] == []
    # query by points finds the identical cloud at distance 0
    hit = db.query(points=cloud(5), k=1)["results"][0]
    assert hit["name"] == "n5" and hit["distance"] == pytest.approx(0, abs=1e-6)
    # query vectors are Euclidean distances
    sig = np.asarray(db.get_fit(1)["signature"], np.float32)
    sig2 = np.asarray(db.get_fit(2)["signature"], np.float32)
    r = db.query_vector(sig, space="fake-3d-v1", k=2)
    assert r[0]["fit_id"] == 1 and r[0]["distance"] == 0
    assert any(x["fit_id"] == 2 for x in db.query_vector(sig2, space="fake-3d-v1", k=1))
    with pytest.raises(BadRequest):
        db.query_vector(sig[:2], space="fake-3d-v1")
    with pytest.raises(NotFound):
        db.query_vector(sig, space="nope")


def test_delete_removes_vectors(db: Any) -> None:
    for i in range(6):
        db.ingest_points(cloud(i), name=f"d{i}")
    db.rerun(fit_id=3)  # a rerun of d2: deleting d2 must remove both fits
    rep = db.delete_specimen(name="d2")
    assert rep["fits"] == 2
    ids = {r["fit_id"] for r in db.query(fit_id=1, k=100)["results"]}
    assert ids == {2, 4, 5, 6}
    assert db.check()["ok"]
    with pytest.raises(NotFound):
        db.get_fit(3)


def test_list_show_and_pagination(db: Any) -> None:
    for i in range(7):
        db.ingest_points(cloud(i), name=f"p{i}", label="L" if i < 4 else None)
    assert len(db.list_fits(label="L")) == 4
    seen, after = [], None
    while True:
        page = db.list_specimens(limit=3, after=after)
        seen += [s["name"] for s in page["specimens"]]
        after = page["next_after"]
        if after is None:
            break
    assert seen == [f"p{i}" for i in range(7)]
    f = db.get_fit(1)
    for key in ("fit_kwargs", "config", "versions", "host", "started_at", "finished_at",
                "runtime_s", "nfev", "status", "params", "eof", "signature", "signature_space",
                "signature_version", "scan", "specimen"):
        assert key in f
    assert f["scan"]["sha256"] and f["scan"]["sampling"]["seed"] == 0
    with pytest.raises(BadRequest):
        db.list_specimens(limit=0)


def test_rerun_match_and_provenance(db: Any) -> None:
    db.ingest_points(cloud(1), name="r1", options={"tag": "x"})
    db.ingest_points(cloud(2), name="r2")
    rows = db.rerun(all_fits=True)
    assert [r["match"] for r in rows] == [True, True]
    assert rows[0]["max_param_diff"] == 0 and rows[0]["max_signature_diff"] == 0
    new = db.get_fit(rows[0]["new_fit_id"])
    assert new["rerun_of"] == 1 and new["fit_kwargs"]["tag"] == "x"
    assert db.get_fit(1)["reruns"] == [rows[0]["new_fit_id"]]
    # --all reruns originals only
    assert len(db.rerun(all_fits=True)) == 2
    with pytest.raises(BadRequest):
        db.rerun()


def test_export_import_round_trip_exact(db: Any, backend: Any, tmp_path: Path) -> None:
    for i in range(4):
        db.ingest_points(cloud(i), name=f"e{i}", label="x", meta={"i": i})
    db.rerun(fit_id=2)
    db.export(tmp_path / "a.jsonl")
    with backend.open("b") as other:
        rep = other.import_(tmp_path / "a.jsonl")
        assert (rep["specimens"], rep["fits"]) == (4, 5)
        assert other.import_(tmp_path / "a.jsonl")["fits"] == 0  # idempotent
        other.export(tmp_path / "b.jsonl")
        assert other.check()["ok"]
        fit = other.get_fit(1)
    assert (tmp_path / "a.jsonl").read_bytes() == (tmp_path / "b.jsonl").read_bytes()
    line = json.loads((tmp_path / "a.jsonl").read_text().splitlines()[0])
    pts = np.asarray(line["scans"][0]["points"])
    assert np.array_equal(pts, cloud(0))
    assert fit["signature"] == db.get_fit(1)["signature"]


def test_import_rejects_tampered_file_atomically(db: Any, backend: Any,
                                                 tmp_path: Path) -> None:
    for i in range(3):
        db.ingest_points(cloud(i), name=f"t{i}")
    db.export(tmp_path / "a.jsonl")
    lines = (tmp_path / "a.jsonl").read_text().splitlines()
    d = json.loads(lines[2])
    d["scans"][0]["points"][0][0] += 1e-9  # no longer matches its sha256
    (tmp_path / "bad.jsonl").write_text("\n".join([*lines[:2], json.dumps(d)]) + "\n")
    with backend.open("c") as other:
        before = snapshot(other)
        with pytest.raises(BadRequest, match="line 3"):
            other.import_(tmp_path / "bad.jsonl")
        assert snapshot(other) == before
        other.ingest_points(cloud(50), name="t0", label="other")
        with pytest.raises(Conflict):
            other.import_(tmp_path / "a.jsonl")
        assert len(other.list_fits()) == 1
