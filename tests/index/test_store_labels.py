"""Issue 15 item 5: per-file labels (CSV, parent folder, stem), relabelling, specimens by name
or id, fits by ``--fit`` (CLI with the fake core; the shared molars' labels.csv)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import FAKE, cloud

from index import BadRequest
from index.labels import labels_for, read_labels_csv


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    monkeypatch.setenv("SHAPELIB_CORE", FAKE)
    monkeypatch.setenv("SHAPELIB_DB", str(tmp_path / "l.db"))
    monkeypatch.delenv("SHAPELIB_INDEX_DIR", raising=False)
    return tmp_path


def _tree(root: Path) -> list[Path]:
    """Four clouds in two genus folders."""
    out = []
    for i, genus in enumerate(["Tarsius", "Tarsius", "Mirza", "Mirza"]):
        p = root / "meshes" / genus / f"m{i}.npy"
        p.parent.mkdir(parents=True, exist_ok=True)
        np.save(p, cloud(i))
        out.append(p)
    return out


def _json(cli_runner: Any, *args: str) -> Any:
    res = cli_runner(*args, "--json")
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_ingest_labels_csv_sets_labels_and_metadata(cli_runner: Any, fake: Path) -> None:
    _tree(fake)
    (fake / "labels.csv").write_text(
        "file,label,species,n_faces\n"
        "meshes/Tarsius/m0.npy,Tarsius,tarsius syrichta,9999\n"
        "meshes/Tarsius/m1.npy,Tarsius,,10000\n"
        "m2.npy,Mirza,mirza coquereli,5000\n")  # matched by its unique file name
    rep = _json(cli_runner, "ingest", str(fake / "meshes"), "--labels",
                str(fake / "labels.csv"), "--label", "unlisted")
    assert rep["stored"] == 4
    specs = {s["name"]: s for s in _json(cli_runner, "specimens")["specimens"]}
    assert {n: s["label"] for n, s in specs.items()} == {
        "m0": "Tarsius", "m1": "Tarsius", "m2": "Mirza", "m3": "unlisted"}
    m0 = _json(cli_runner, "show", "m0")
    assert m0["meta"] == {"species": "tarsius syrichta", "n_faces": "9999"}
    assert _json(cli_runner, "show", "m1")["meta"] == {"n_faces": "10000"}
    hits = _json(cli_runner, "query", "--fit", str(m0["fits"][0]["fit_id"]), "--label",
                 "Tarsius")["results"]
    assert {h["name"] for h in hits} == {"m1"}


@pytest.mark.parametrize(("how", "expect"), [
    ("parent", {"m0": "Tarsius", "m1": "Tarsius", "m2": "Mirza", "m3": "Mirza"}),
    ("stem", {"m0": "m0", "m1": "m1", "m2": "m2", "m3": "m3"}),
])
def test_ingest_label_from(cli_runner: Any, fake: Path, how: str,
                           expect: dict[str, str]) -> None:
    _tree(fake)
    assert _json(cli_runner, "ingest", str(fake / "meshes"), "--label-from", how)["stored"] == 4
    specs = _json(cli_runner, "specimens")["specimens"]
    assert {s["name"]: s["label"] for s in specs} == expect


def test_labels_csv_wins_over_label_from(fake: Path) -> None:
    files = _tree(fake)
    (fake / "l.csv").write_text("file,label\nmeshes/Mirza/m3.npy,Other\n")
    labels, metas = labels_for(files, labels_csv=fake / "l.csv", label_from="parent")
    assert labels == ["Tarsius", "Tarsius", "Mirza", "Other"]
    assert metas == [None, None, None, {}]


@pytest.mark.parametrize(("text", "needle"), [
    ("name,label\nx,y\n", "'file' and 'label'"),
    ("file,label\na.npy,x\na.npy,y\n", "listed twice"),
    ("file,label\n,x\n", "empty 'file'"),
])
def test_bad_labels_csv_is_one_clear_error(fake: Path, text: str, needle: str) -> None:
    (fake / "bad.csv").write_text(text)
    with pytest.raises(BadRequest, match=needle):
        read_labels_csv(fake / "bad.csv")


def test_relabel_by_name_and_id_reaches_filtered_search(cli_runner: Any, fake: Path) -> None:
    _tree(fake)
    _json(cli_runner, "ingest", str(fake / "meshes"), "--label-from", "parent")
    fit0 = _json(cli_runner, "show", "m0")["fits"][0]["fit_id"]
    before = _json(cli_runner, "query", "--fit", str(fit0), "--label", "Mirza")["results"]
    assert {h["name"] for h in before} == {"m2", "m3"}
    rep = _json(cli_runner, "label", "m2", "Tarsius")
    assert rep["previous"] == "Mirza" and rep["label"] == "Tarsius"
    after = _json(cli_runner, "query", "--fit", str(fit0), "--label", "Mirza")["results"]
    assert {h["name"] for h in after} == {"m3"}
    sid = _json(cli_runner, "show", "m3")["id"]
    assert _json(cli_runner, "label", str(sid), "--remove")["label"] is None
    assert _json(cli_runner, "show", str(sid))["label"] is None
    assert _json(cli_runner, "check")["ok"]
    res = cli_runner("label", "ghost", "X")
    assert res.exit_code == 1 and "no specimen with id or name 'ghost'" in res.stderr


def test_show_and_delete_take_name_id_or_fit(cli_runner: Any, fake: Path) -> None:
    _tree(fake)
    _json(cli_runner, "ingest", str(fake / "meshes"))
    m1 = _json(cli_runner, "show", "m1")
    assert _json(cli_runner, "show", str(m1["id"]))["name"] == "m1"
    fit = _json(cli_runner, "show", "--fit", str(m1["fits"][0]["fit_id"]))
    assert fit["specimen"]["name"] == "m1" and fit["scan"]["sha256"]
    assert cli_runner("show", "m1", "--fit", "1").exit_code == 2  # one of them
    n_fits = len(_json(cli_runner, "list")["fits"])
    gone = _json(cli_runner, "delete", "--fit", str(m1["fits"][0]["fit_id"]))
    assert gone["fits"] == 1 and len(_json(cli_runner, "list")["fits"]) == n_fits - 1
    assert _json(cli_runner, "show", "m1")["fits"] == []  # the specimen stays
    assert _json(cli_runner, "delete", "m1")["name"] == "m1"
    m2 = _json(cli_runner, "show", "m2")
    assert _json(cli_runner, "delete", str(m2["id"]))["name"] == "m2"
    assert _json(cli_runner, "check")["ok"]
    assert {s["name"] for s in _json(cli_runner, "specimens")["specimens"]} == {"m0", "m3"}


@pytest.mark.shared_data
def test_primate_molars_labels_csv_matches_every_mesh(shared_data: Path) -> None:
    root = shared_data / "specimens" / "primate-molars"
    if not (root / "labels.csv").is_file():
        pytest.skip(f"{root / 'labels.csv'} absent")
    from index import expand_paths

    files = expand_paths([root / "meshes"], strict=True)
    labels, metas = labels_for(files, labels_csv=root / "labels.csv")
    assert len(files) == 59 and None not in labels
    assert {lb: labels.count(lb) for lb in set(labels)} == {
        "Tarsius": 33, "Microcebus": 11, "Saimiri": 9, "Mirza": 6}
    assert all(m and {"n_vertices", "n_faces", "in_repo_HEAD"} <= set(m) for m in metas)
