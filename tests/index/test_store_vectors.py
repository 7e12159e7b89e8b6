"""FAISS wrapper and index files: search, removal, atomic save, corruption detection."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from index.errors import BadRequest, IndexCorrupt
from index.maintenance import measure_recall
from index.vectors import IndexFiles, VectorIndex


def _data(n: int = 500, d: int = 8, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.arange(1, n + 1, dtype=np.int64) * 3, rng.standard_normal((n, d)).astype(np.float32)


def _brute(ids: np.ndarray, vecs: np.ndarray, q: np.ndarray, k: int) -> np.ndarray:
    d2 = ((vecs - q) ** 2).sum(1)
    return ids[np.argsort(d2, kind="stable")[:k]]


def test_flat_matches_brute_force_and_removes() -> None:
    ids, vecs = _data()
    vi = VectorIndex.build(space="s", dim=8, ids=ids, vectors=vecs)
    q = vecs[7] + 0.01
    d2, got = vi.search(q[None], 5)
    assert got[0].tolist() == _brute(ids, vecs, q, 5).tolist()
    assert np.allclose(d2[0], np.sort(((vecs - q) ** 2).sum(1))[:5], rtol=1e-4)
    assert vi.remove(ids[:100])
    keep = slice(100, None)
    _, got = vi.search(q[None], 5)
    assert got[0].tolist() == _brute(ids[keep], vecs[keep], q, 5).tolist()
    assert sorted(vi.ids().tolist()) == ids[keep].tolist()


def test_subset_search() -> None:
    ids, vecs = _data()
    vi = VectorIndex.build(space="s", dim=8, ids=ids, vectors=vecs)
    sub = ids[::7]
    _, got = vi.search(vecs[0][None], 4, subset=sub)
    mask = np.isin(ids, sub)
    assert got[0].tolist() == _brute(ids[mask], vecs[mask], vecs[0], 4).tolist()


@pytest.mark.parametrize("kind", ["hnsw", "ivf"])
def test_approximate_recall_and_no_inplace_removal(kind: str) -> None:
    ids, vecs = _data(3000, 8)
    vi = VectorIndex.build(space="s", dim=8, index_type=kind, ids=ids, vectors=vecs)
    assert measure_recall(vi, ids, vecs) >= 0.9
    assert not vi.remove(ids[:1])  # the caller rebuilds instead


def test_bad_index_type() -> None:
    with pytest.raises(BadRequest, match="index_type"):
        VectorIndex.build(space="s", dim=3, index_type="annoy")
    with pytest.raises(BadRequest, match="unknown option"):
        VectorIndex.build(space="s", dim=3, index_type="hnsw", options={"bogus": 1})


def test_files_round_trip_and_corruption(tmp_path: Path) -> None:
    ids, vecs = _data(50, 4)
    files = IndexFiles(tmp_path / "idx")
    assert files.load("s") is None
    vi = VectorIndex.build(space="s", dim=4, ids=ids, vectors=vecs)
    vi.state_uid, vi.seq = "u", 9
    side = files.save(vi)
    assert side["count"] == 50 and side["last_id"] == int(ids.max()) and side["metric"] == "l2"
    back = files.load("s")
    assert back is not None and back.seq == 9 and back.state_uid == "u"
    assert np.array_equal(np.sort(back.ids()), ids)
    # a second save replaces the file and removes the old one
    vi.add(np.array([1000]), np.ones((1, 4)))
    files.save(vi)
    assert len(list((tmp_path / "idx").glob("s.*.faiss"))) == 1
    # flip a byte of the index file: checksum mismatch
    f = next((tmp_path / "idx").glob("s.*.faiss"))
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(IndexCorrupt, match="checksum"):
        files.load("s")
    # a torn sidecar
    files.sidecar_path("s").write_text("{not json")
    with pytest.raises(IndexCorrupt, match="unreadable"):
        files.load("s")
    files.sidecar_path("s").write_text(json.dumps({"format": "x", "space": "s"}))
    with pytest.raises(IndexCorrupt, match="format"):
        files.load("s")
    files.remove("s")
    assert files.load("s") is None
