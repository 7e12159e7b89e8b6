"""The one rule for names, labels and metadata, and damaged index folders (issue 17)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from index import BadRequest, ShapeDB
from index.names import NAME_MAX, check_label, check_meta, check_name


@pytest.mark.parametrize("bad,words", [
    ("", "non-empty"), ("   ", "non-empty"), ("x" * (NAME_MAX + 1), "256 characters"),
    ("a\x00b", "control character (U+0000)"), ("evil\u202egpj.ply", "U+202E"),
    ("zero\u200bwidth", "U+200B"), ("two\u2028lines", "line separator"), ("tab\there", "U+0009"),
])
def test_bad_names_are_refused(bad: str, words: str) -> None:
    with pytest.raises(BadRequest, match=re.escape(words)):
        check_name(bad)


def test_good_names_are_kept() -> None:
    assert check_name("  Pongo pygmaeus — M1  ") == "Pongo pygmaeus — M1"
    assert check_name("x" * NAME_MAX) == "x" * NAME_MAX
    assert check_label(None) is None and check_label("Tarsius") == "Tarsius"


def test_meta_must_be_finite() -> None:
    assert check_meta({"a": [1, 2.5, {"b": "c"}]}) == {"a": [1, 2.5, {"b": "c"}]}
    for bad, where in (({"a": float("nan")}, "meta.a"), ({"a": [0, float("inf")]}, r"meta.a\[1\]"),
                       ({"a": {"b": -float("inf")}}, "meta.a.b")):
        with pytest.raises(BadRequest, match=where):
            check_meta(bad)


def _cloud(seed: int) -> np.ndarray:
    import shapelib

    return shapelib.generate("superquadric", size=(1, 0.7, 0.5), eps=(0.6, 1.2), n=300,
                             seed=seed)


def test_store_applies_the_rule_to_every_source(tmp_path: Path) -> None:
    import shapelib

    with ShapeDB(tmp_path / "lib.db") as db:
        for kw in ({"name": "a\u202eb"}, {"name": "ok", "label": "l\x07"},
                   {"name": "ok", "meta": {"x": float("nan")}}, {"name": "y" * 300}):
            with pytest.raises(BadRequest):
                db.ingest_points(_cloud(1), **kw)
        # a file whose stem breaks the rule fails alone; the rest of the batch is stored
        long_stem = tmp_path / "scan\u202egpj.xyz"  # shows as "scanjpg.xyz" reversed
        shapelib.save_points(long_stem, _cloud(2))
        shapelib.save_points(tmp_path / "fine.xyz", _cloud(3))
        rep = db.ingest([long_stem, tmp_path / "fine.xyz"])
        assert [i["status"] for i in rep["items"]] == ["failed", "stored"]
        assert "U+202E" in rep["items"][0]["error"]
        with pytest.raises(BadRequest, match="label"):
            db.ingest([tmp_path / "fine.xyz"], label="bad\u202e")
        assert db.count_fits() == 1


@pytest.mark.parametrize("damage", ["sidecar-list", "sidecar-no-sha256", "dir-is-file"])
def test_damaged_index_gives_no_traceback(tmp_path: Path, damage: str,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 17: query / check / ingest on a damaged index folder: a clean line or a repair,
    never a traceback (AttributeError, KeyError, FileExistsError before)."""
    import json
    import shutil

    from click.testing import CliRunner

    from api.cli import cli

    monkeypatch.setenv("SHAPELIB_CORE", "store_fakecore")
    db_file = tmp_path / "lib.db"
    with ShapeDB(db_file) as db:
        for i in range(4):
            db.ingest_points(_cloud(10 + i), name=f"s{i}")
    idx = tmp_path / "lib.db.faiss"
    sidecar = next(idx.glob("*.json"))
    if damage == "sidecar-list":
        sidecar.write_text("[]")
    elif damage == "sidecar-no-sha256":
        side = json.loads(sidecar.read_text())
        del side["sha256"]
        sidecar.write_text(json.dumps(side))
    else:
        shutil.rmtree(idx)
        idx.write_text("not a folder")
    np.save(tmp_path / "new.npy", _cloud(20))
    for args in (["query", "--fit", "1", "-k", "2"], ["check"],
                 ["ingest", str(tmp_path / "new.npy")], ["reindex"], ["check"]):
        res = CliRunner().invoke(cli, [*args, "--db", str(db_file)])
        assert res.exception is None or isinstance(res.exception, SystemExit), (
            args, repr(res.exception))
        assert "Traceback" not in res.output, (args, res.output)
        if res.exit_code:
            assert res.stderr.strip().splitlines()[-1].startswith("Error: "), (args, res.stderr)
