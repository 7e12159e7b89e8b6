"""Issue 14 end to end with the real core, through the CLI as a user runs it: ingest with the
defaults, ``rerun --all``, query, export and import.

Generated specimens always (they exercise every recipe decision: a partial view finished in
the orthogonal distance, strays that switch the robust stage on, a 2D outline, whole
shapes); the shared scans too when ``../shared/data`` is present (CI has no shared data).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import REPO

import shapelib
from index import ShapeDB

SCANS = REPO.parent / "shared" / "data" / "scans"


def _generated(directory: Path) -> dict[str, Any]:
    """Specimens written as point files; returns the recipe decision each should take."""
    directory.mkdir()
    specs: dict[str, dict[str, Any]] = {
        "half-egg": {"size": (1.0, 0.7, 0.5), "eps": (0.5, 1.2), "partial": True},
        "half-box": {"size": (1.0, 0.8, 0.6), "eps": (0.3, 0.4), "partial": True},
        "strays": {"size": (0.9, 0.6, 0.4), "eps": (0.6, 1.3), "outliers": 0.2},
        "egg": {"size": (0.9, 0.6, 0.4), "eps": (0.6, 1.3)},
        "cigar": {"size": (0.3, 0.3, 1.5), "eps": (1.0, 1.0)},
    }
    for i, (name, kw) in enumerate(specs.items()):
        pts = shapelib.generate(n=1500, noise=0.005, seed=20 + i, **kw)
        np.save(directory / f"{name}.npy", pts)
    outline = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.6,), n=400,
                                noise=0.005, seed=3)
    np.save(directory / "outline.npy", outline)
    return {"half-egg": {"finish": "orthogonal"}, "half-box": {"finish": "orthogonal"},
            "strays": {"robust": True}, "egg": {"finish": "eof", "robust": False}}


def _rows(db_path: Path) -> list[dict[str, Any]]:
    with ShapeDB(db_path) as db:
        return [{k: v for k, v in db.get_fit(f["fit_id"]).items()
                 if k in ("fit_id", "uid", "rerun_of", "params", "signature", "config",
                          "fit_kwargs", "specimen_id", "scan_id", "versions")}
                for f in db.list_fits(all_fits=True)]


def _check(cli_runner: Any, files: Path, tmp: Path) -> dict[str, dict[str, Any]]:
    db = str(tmp / "r.db")
    ing = cli_runner("ingest", str(files), "--db", db, "--json")
    assert ing.exit_code == 0, ing.output
    rr = cli_runner("rerun", "--all", "--db", db, "--json")
    rep = json.loads(rr.stdout)
    assert rr.exit_code == 0 and rep["match"], rep
    assert rep["identical"] and rep["n_reruns"] == json.loads(ing.stdout)["stored"]
    with ShapeDB(db) as store:
        current = store.list_fits()
        assert len(current) == len({f["specimen_id"] for f in current}) == rep["n_reruns"]
        for f in current:
            same_space = sum(g["signature_space"] == f["signature_space"] for g in current)
            k = min(5, same_space - 1)
            for fit_id in (f["fit_id"], f["rerun_of"]) if k else ():
                res = store.query(fit_id=fit_id, k=k)["results"]
                names = [r["name"] for r in res]
                assert len(set(names)) == k and f["name"] not in names, (fit_id, names)
        by_name = {f["name"]: store.get_fit(f["rerun_of"]) for f in current}
    assert cli_runner("export", str(tmp / "x.jsonl"), "--db", db, "--json").exit_code == 0
    im = cli_runner("import", str(tmp / "x.jsonl"), "--db", str(tmp / "b.db"), "--json")
    assert json.loads(im.stdout)["ids_kept"]
    assert _rows(tmp / "b.db") == _rows(Path(db))
    return by_name


@pytest.mark.slow
def test_generated_specimens_rerun_bit_identically(cli_runner: Any, tmp_path: Path) -> None:
    expect = _generated(tmp_path / "in")
    fits = _check(cli_runner, tmp_path / "in", tmp_path)
    for name, decisions in expect.items():
        for key, value in decisions.items():
            assert fits[name]["config"][key] == value, (name, key, fits[name]["config"])
    for f in fits.values():  # asked for the defaults; the recipe says what they became
        assert f["fit_kwargs"]["eof"] is None and f["fit_kwargs"]["finish"] == "auto"
        assert f["versions"]["kernels"] in ("numba", "numpy") and f["versions"]["platform"]


@pytest.mark.shared_data
@pytest.mark.slow
def test_shared_scans_rerun_bit_identically(shared_data: Path, cli_runner: Any,
                                            tmp_path: Path) -> None:
    fits = _check(cli_runner, shared_data / "scans", tmp_path)
    assert len(fits) == len([p for p in (shared_data / "scans").iterdir() if p.is_file()])
