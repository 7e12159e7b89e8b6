"""Issue 14: reruns replay the stored recipe, stay out of search, and survive export/import
with their ids and links (fake core, fresh database per test)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import select, update
from store_helpers import cloud, write_clouds

from index.db import write_session
from index.models import Experiment, ImportedId


def _family_of(db: Any, fit_id: int) -> set[int]:
    """The original of ``fit_id`` and every rerun (of a rerun...) of it."""
    root = fit_id
    while db.get_fit(root)["rerun_of"] is not None:
        root = db.get_fit(root)["rerun_of"]
    fam, todo = set(), [root]
    while todo:
        i = todo.pop()
        fam.add(i)
        todo += db.get_fit(i)["reruns"]
    return fam


def test_rerun_replays_the_stored_config_not_the_request(db: Any) -> None:
    db.ingest_points(cloud(1), name="r1", options={"tag": "asked"})
    with write_session(db.engine) as s:  # the resolved recipe differs from the request
        e = s.get(Experiment, 1)
        e.config = {**e.config, "tag": "resolved"}
    row = db.rerun(fit_id=1)[0]
    new = db.get_fit(row["new_fit_id"])
    assert new["fit_kwargs"]["tag"] == "resolved"
    assert row["match"] and row["identical"] and row["differences"] == []
    assert new["metrics"]["rerun"]["of"] == 1 and new["metrics"]["rerun"]["identical"]


def test_mismatch_is_reported_with_its_differences_and_kept_in_history(db: Any) -> None:
    db.ingest_points(cloud(3), name="m")
    with write_session(db.engine) as s:
        e = s.get(Experiment, 1)
        e.params = {**e.params, "spread": [v + 0.5 for v in e.params["spread"]]}
        e.versions = {**e.versions, "numpy": "0.0"}
    row = db.rerun(fit_id=1)[0]
    assert not row["match"] and not row["identical"]
    assert abs(row["max_param_diff"] - 0.5) < 1e-9 and row["max_signature_diff"] == 0
    text = " ".join(row["differences"])
    assert "exceeded" in text and "numpy: '0.0' then" in text
    hist = db.get_fit(1)["rerun_history"]
    assert [h["fit_id"] for h in hist] == [row["new_fit_id"]]
    assert hist[0]["match"] is False and hist[0]["max_param_diff"] == row["max_param_diff"]


def test_reruns_are_versions_not_new_specimens(db: Any) -> None:
    for i in range(6):
        db.ingest_points(cloud(i), name=f"q{i}", label="a" if i % 2 else "b")
    rows = db.rerun(all_fits=True)
    assert len(rows) == 6 and all(r["identical"] for r in rows)
    db.rerun(fit_id=rows[0]["new_fit_id"])  # a rerun of a rerun: still the same family
    current = db.list_fits()
    assert len(current) == 6 and len({f["specimen_id"] for f in current}) == 6
    assert all(f["rerun_of"] is not None for f in current)  # the newest version stands
    assert len(db.list_fits(all_fits=True)) == 13
    assert len(db.list_fits(label="a")) == 3
    for fit_id in (1, rows[0]["new_fit_id"], 13):
        fam = _family_of(db, fit_id)
        for k in (1, 3, 5):
            res = db.query(fit_id=fit_id, k=k)["results"]
            assert len(res) == k and len({r["specimen_id"] for r in res}) == k
            assert not fam & {r["fit_id"] for r in res}
            assert [r["rank"] for r in res] == list(range(1, k + 1))
        every = db.query(fit_id=fit_id, k=12, all_fits=True)["results"]
        assert len(every) == 13 - len(fam) and not fam & {r["fit_id"] for r in every}
    # a query by points finds the specimen once, at distance 0
    res = db.query(points=cloud(2), k=6)["results"]
    assert res[0]["name"] == "q2" and res[0]["distance"] < 1e-6
    assert len({r["specimen_id"] for r in res}) == 6
    labelled = db.query(fit_id=2, k=3, label="a")["results"]  # q1, q3, q5 less q1's family
    assert {r["name"] for r in labelled} == {"q3", "q5"}


def _rows(db: Any) -> list[dict[str, Any]]:
    out = []
    for f in db.list_fits(all_fits=True):
        d = db.get_fit(f["fit_id"])
        out.append({k: d[k] for k in ("fit_id", "uid", "rerun_of", "params", "signature",
                                      "config", "fit_kwargs", "metrics", "specimen_id",
                                      "scan_id")})
    return out


def test_export_import_keeps_ids_and_links(db: Any, backend: Any, tmp_path: Path) -> None:
    for i in range(5):
        db.ingest_points(cloud(i), name=f"e{i}", label="x")
    db.delete_specimen(name="e1")  # a gap in every id sequence
    db.rerun(all_fits=True)
    db.rerun(fit_id=6)
    db.export(tmp_path / "a.jsonl")
    with backend.open("empty") as other:
        rep = other.import_(tmp_path / "a.jsonl")
        assert rep["ids_kept"] and rep["id_map"] == {"specimens": {}, "scans": {}, "fits": {}}
        assert _rows(other) == _rows(db)
        assert other.check()["ok"]
        other.export(tmp_path / "b.jsonl")
        ingest = other.ingest_points(cloud(40), name="later")  # ids continue after the import
        assert ingest["fit_ids"][0] > max(f["fit_id"] for f in _rows(db))
    assert (tmp_path / "a.jsonl").read_bytes() == (tmp_path / "b.jsonl").read_bytes()


def test_import_into_a_database_with_those_ids_maps_and_stores_them(
        db: Any, backend: Any, tmp_path: Path) -> None:
    for i in range(3):
        db.ingest_points(cloud(i), name=f"e{i}")
    db.rerun(fit_id=2)
    db.export(tmp_path / "a.jsonl")
    with backend.open("busy") as other:
        other.ingest_points(cloud(70), name="first")
        other.ingest_points(cloud(71), name="second")
        rep = other.import_(tmp_path / "a.jsonl")
        assert not rep["ids_kept"] and rep["fits"] == 4
        fmap = {int(k): v for k, v in rep["id_map"]["fits"].items()}
        assert set(fmap) == {1, 2, 3, 4}  # 1 and 2 taken; the ids after them moved along
        rerun = other.get_fit(fmap[4])
        assert rerun["rerun_of"] == fmap[2] and rerun["uid"] == db.get_fit(4)["uid"]
        assert rerun["signature"] == db.get_fit(4)["signature"]
        with other.engine.connect() as c:
            stored = {(r.kind, r.source_id): r.new_id for r in c.execute(
                select(ImportedId).where(ImportedId.import_uid == rep["import_uid"]))}
        assert {s: n for (kind, s), n in stored.items() if kind == "fit"} == fmap
        assert other.import_(tmp_path / "a.jsonl")["fits"] == 0  # idempotent


def test_cli_rerun_exit_status_and_json(cli_runner: Any, env: Path, backend: Any) -> None:
    write_clouds(env / "in", 3)
    assert cli_runner("ingest", str(env / "in"), "--json").exit_code == 0
    ok = cli_runner("rerun", "--all", "--json")
    assert ok.exit_code == 0
    rep = json.loads(ok.stdout)
    assert rep["match"] and rep["identical"] and rep["n_reruns"] == 3
    with backend.open("env") as db, write_session(db.engine) as s:
        s.execute(update(Experiment).where(Experiment.id == 2)
                  .values(signature=np.zeros(4, "<f4").tobytes()))
    bad = cli_runner("rerun", "2", "--json")
    assert bad.exit_code == 3
    rep = json.loads(bad.stdout)  # the report either way
    assert not rep["match"] and rep["n_mismatched"] == 1 and rep["reruns"][0]["differences"]
    text = cli_runner("rerun", "2")
    assert text.exit_code == 3 and "MISMATCH" in text.output and "0 of 1" in text.output
    assert "Exit status 0" in cli_runner("rerun", "--help").output
    listed = json.loads(cli_runner("list", "--json").stdout)["fits"]
    assert len(listed) == 3
    assert len(json.loads(cli_runner("list", "--all-fits", "--json").stdout)["fits"]) == 8
    q = json.loads(cli_runner("query", "--fit", "1", "-k", "2", "--json").stdout)["results"]
    assert len({r["specimen_id"] for r in q}) == 2 and 1 not in {r["fit_id"] for r in q}
    show = cli_runner("show", "--fit", "2")
    assert show.exit_code == 0 and "reruns (3):" in show.output and "MISMATCH" in show.output
    assert "identical" in show.output  # the first rerun, made before the tampering


def test_ranked_hits_widens_until_k_specimens_and_prefers_the_newest_version() -> None:
    from index.query import ranked_hits

    # 10 specimens with 5 versions each (ids 5s+1..5s+5, all at the specimen's distance)
    rows = {5 * s + v: {"fit_id": 5 * s + v, "specimen_id": s,
                        "rerun_of": None if v == 1 else 5 * s + 1} for s in range(10)
            for v in range(1, 6)}
    order = sorted(rows, key=lambda i: (rows[i]["specimen_id"], i))
    calls: list[int] = []

    def search(n: int) -> tuple[np.ndarray, np.ndarray]:
        calls.append(n)
        ids = np.array(order[:n])
        return np.array([float(rows[i]["specimen_id"]) for i in ids]), ids

    def describe(ids: list[int]) -> dict[int, dict[str, Any]]:
        return {i: rows[i] for i in ids if i in rows}

    res = ranked_hits(search, describe, k=5, total=50, query_fit=3)
    assert [r["specimen_id"] for r in res] == [1, 2, 3, 4, 5]  # specimen 0 is the query's
    assert [r["fit_id"] for r in res] == [10, 15, 20, 25, 30]  # the newest of each
    assert len(calls) > 1 and calls[-1] <= 50
    every = ranked_hits(search, describe, k=50, total=50, query_fit=3, all_fits=True)
    assert len(every) == 45 and not {1, 2, 3, 4, 5} & {r["fit_id"] for r in every}


def _slow(db: Any, fit_id: int, delay: float) -> None:
    """Make the stored recipe of ``fit_id`` sleep ``delay`` s when replayed."""
    with write_session(db.engine) as s:
        e = s.get(Experiment, fit_id)
        e.config = {**e.config, "delay": delay}


def _fit_workers() -> list[Any]:
    """Fit workers alive: the forkserver's children (it is ours; they are its)."""
    import os

    import psutil

    return [p for p in psutil.Process().children(recursive=True) if p.ppid() != os.getpid()]


def test_a_rerun_fits_in_a_worker_process(db: Any) -> None:
    """Reruns go through the time-limited fit workers, as the server's do."""
    import os

    import psutil

    db.ingest_points(cloud(4), name="w", options={"report_pid": True})
    assert db.get_fit(1)["config"]["pid"] == os.getpid()
    row = db.rerun(fit_id=1)[0]
    assert row["identical"]
    worker = db.get_fit(row["new_fit_id"])["config"]["pid"]
    assert worker != os.getpid()
    assert not psutil.pid_exists(worker)  # stopped when the rerun returned
    assert _fit_workers() == []


def test_a_rerun_past_the_time_limit_is_stopped_and_stores_nothing(
        backend: Any, monkeypatch: Any) -> None:
    import time

    from index.errors import FitTimeLimit

    monkeypatch.setenv("SHAPELIB_FIT_TIMEOUT_S", "1.5")
    with backend.open("slow") as db:
        assert db.settings.fit_timeout_s == 1.5
        for i in range(3):
            db.ingest_points(cloud(i), name=f"t{i}")
        _slow(db, 2, 60.0)
        t0 = time.monotonic()
        with pytest.raises(FitTimeLimit, match=r"rerun of fit 2 ran past the time limit of "
                                               r"1.5 s .*\(1 earlier rerun\(s\) stored\)"):
            db.rerun(all_fits=True)
        assert time.monotonic() - t0 < 30  # stopped, not slept through
        fits = db.list_fits(all_fits=True)
        assert sorted((f["fit_id"], f["rerun_of"]) for f in fits) == [
            (1, None), (2, None), (3, None), (4, 1)]
        assert _fit_workers() == []  # the killed worker and the idle one are gone
        assert db.check()["ok"]
        _slow(db, 2, 0.0)  # within the limit again: the same rerun now works
        assert db.rerun(fit_id=2)[0]["new_fit_id"] == 5


def test_the_cli_rerun_has_the_time_limit(cli_runner: Any, env: Path, backend: Any,
                                          monkeypatch: Any) -> None:
    write_clouds(env / "in", 2)
    assert cli_runner("ingest", str(env / "in"), "--json").exit_code == 0
    with backend.open("env") as db:
        _slow(db, 1, 60.0)
    monkeypatch.setenv("SHAPELIB_FIT_TIMEOUT_S", "1")
    res = cli_runner("rerun", "1")
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: the rerun of fit 1 ran past the "
                                                   "time limit of 1 s"), lines
    assert len(json.loads(cli_runner("list", "--all-fits", "--json").stdout)["fits"]) == 2


@pytest.mark.parametrize("raw", ["abc", "0", "-3", "nan", "inf"])
def test_a_bad_fit_time_limit_is_one_clear_error(cli_runner: Any, env: Path,
                                                 monkeypatch: Any, raw: str) -> None:
    monkeypatch.setenv("SHAPELIB_FIT_TIMEOUT_S", raw)
    res = cli_runner("rerun", "1")
    assert res.exit_code == 1
    assert res.output.strip() == (f"Error: SHAPELIB_FIT_TIMEOUT_S must be a positive number of "
                                  f"seconds, got {raw!r}")
