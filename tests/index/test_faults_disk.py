"""A failed index write (disk full) keeps the previous index usable; a corrupted or truncated
index file is detected and rebuilt from the database."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fault_trials import (
    DAMAGE,
    cloud,
    damage_trial,
    disk_full,
    disk_full_trial,
    open_db,
    real_disk_full_trial,
    tiny_tmpfs,
)


def test_disk_full_keeps_previous_index(backend: Any) -> None:
    rng = np.random.default_rng(3)
    url, idx = backend.url("f"), backend.index_dir("f")
    rows = [disk_full_trial(url, idx, rng=rng, trial=t) for t in range(4)]
    assert all(r["ok"] for r in rows), rows
    assert all(r["landed"] for r in rows)


def test_disk_full_ingest_reports_and_recovers(backend: Any, tmp_path: Path) -> None:
    url, idx = backend.url("g"), backend.index_dir("g")
    with open_db(url, idx) as db:
        db.ingest_points(cloud(1), name="a")
        np.save(tmp_path / "b.npy", cloud(2))
        with disk_full(0.5):
            rep = db.ingest([tmp_path / "b.npy"])
        assert rep["stored"] == 1 and rep["warnings"]
        assert "No space left" in rep["warnings"][0]
    # close() after the disk was freed wrote the index: nothing to catch up
    with open_db(url, idx) as db:
        acts: list[str] = []
        db.index.get("fake-3d-v1", actions=acts)
        assert acts == [] and db.check()["ok"]


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_disk_full_on_a_real_tmpfs(backend: Any, tmp_path: Path) -> None:
    with tiny_tmpfs(tmp_path / "mnt", 512) as mnt:
        if mnt is None:
            pytest.skip("cannot mount a tmpfs here (needs root); the simulated ENOSPC tests "
                        "cover the same path")
        res = real_disk_full_trial(backend.url("t"), mnt / "idx")
    assert res["ok"], res


@pytest.mark.parametrize("damage", DAMAGE)
def test_corrupt_index_detected_and_rebuilt(backend: Any, damage: str) -> None:
    rng = np.random.default_rng(DAMAGE.index(damage))
    res = damage_trial(backend.url("c"), backend.index_dir("c"), rng=rng, damage=damage)
    assert res["ok"], res
