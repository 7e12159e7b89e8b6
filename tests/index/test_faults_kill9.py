"""kill -9 during ingest, reindex and export/import: nothing committed is lost, the index
does not drift, ``check`` is clean (a few trials each; bench_faults.py runs 50)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fault_trials import (
    bulk_fill,
    fill_specimens,
    kill_exchange_trial,
    kill_ingest_trial,
    kill_reindex_trial,
    open_db,
    time_exchange,
    verify,
    write_clouds,
)

TRIALS = 3


def _report(rows: list[dict[str, Any]]) -> None:
    for r in rows:
        print({k: r[k] for k in ("kind", "trial", "landed", "ok", "fits", "lost", "drift",
                                 "torn", "problems")})


@pytest.mark.slow
def test_kill9_during_ingest(backend: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 30)
    rng = np.random.default_rng(7)
    rows = [kill_ingest_trial(backend.url(f"i{t}"), backend.index_dir(f"i{t}"), files,
                              rng=rng, trial=t) for t in range(TRIALS)]
    _report(rows)
    assert all(r["ok"] for r in rows), rows
    # the kills landed mid-ingest, after commits the child had reported
    assert all(r["landed"] for r in rows)
    assert all(0 < r["committed_seen"] <= r["fits"] < len(files) for r in rows)


@pytest.mark.slow
def test_kill9_during_reindex(backend: Any) -> None:
    url, idx = backend.url("r"), backend.index_dir("r")
    with open_db(url, idx) as db:
        bulk_fill(db, 1500)
    rng = np.random.default_rng(8)
    rows = [kill_reindex_trial(url, idx, rng=rng, trial=t) for t in range(TRIALS)]
    _report(rows)
    assert all(r["ok"] for r in rows), rows
    assert all(r["landed"] for r in rows) and all(r["fits"] == 1500 for r in rows)


@pytest.mark.slow
def test_kill9_during_export_import(backend: Any, tmp_path: Path) -> None:
    src, sidx = backend.url("src"), backend.index_dir("src")
    with open_db(src, sidx) as db:
        fill_specimens(db, 60)
    export = tmp_path / "out.jsonl"
    period = time_exchange(src, sidx, backend.url("warm"), backend.index_dir("warm"), export)
    export.unlink()
    rng = np.random.default_rng(9)
    rows = [kill_exchange_trial(src, sidx, backend.url(f"d{t}"), backend.index_dir(f"d{t}"),
                                export, rng=rng, period=period, trial=t)
            for t in range(TRIALS)]
    _report(rows)
    assert all(r["ok"] for r in rows), rows
    assert all(r["imported_fits"] in (0, 60) for r in rows)


def test_verify_detects_violations(backend: Any) -> None:
    # the checker itself must be able to fail: a lost fit and a torn index file
    url, idx = backend.url("v"), backend.index_dir("v")
    with open_db(url, idx) as db:
        fill_specimens(db, 3)
    assert verify(url, idx)["ok"]
    assert verify(url, idx, committed={999})["lost"] == 1
    f = next(idx.glob("*.faiss"))
    f.write_bytes(f.read_bytes()[:10])
    bad = verify(url, idx)
    assert bad["torn"] and not bad["ok"]
