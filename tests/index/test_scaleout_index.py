"""Index at scale: the automatic index choice (one rule for the store and bench-index), the
synthetic signatures, and ``shapelib bench-index`` at 10^4 (larger sizes: bench_index.py)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest
from store_helpers import cloud

from index import BadRequest
from index import vectors as vectors_mod
from index.defaults import DEFAULTS
from index.scale import SignatureGenerator, bench_index, synthetic_signatures
from index.vectors import auto_index_type

SPACE = "fake-3d-v1"


def test_auto_rule_thresholds_and_hysteresis() -> None:
    f, h = DEFAULTS.auto_flat_max, DEFAULTS.auto_hnsw_max
    assert [auto_index_type(n) for n in (0, f - 1, f, h - 1, h)] == \
        ["flat", "flat", "hnsw", "hnsw", "ivf"]
    # shrinking a little below a threshold keeps the bigger type (no rebuild ping-pong)
    assert auto_index_type(f - 1, "hnsw") == "hnsw"
    assert auto_index_type(int(f * DEFAULTS.auto_hysteresis) - 1, "hnsw") == "flat"
    assert auto_index_type(h - 1, "ivf") == "ivf"


def test_store_switches_type_by_size(backend: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(vectors_mod, "DEFAULTS",
                        dataclasses.replace(DEFAULTS, auto_flat_max=20, auto_hnsw_max=10**9))
    with backend.open("a") as db:
        for i in range(19):
            db.ingest_points(cloud(i, n=30), name=f"a{i}")
        assert db.index.get(SPACE).index_type == "flat"
        assert db.spaces()[0]["index_type"] == "auto"
        db.ingest_points(cloud(19, n=30), name="a19")  # the 20th vector
        acts: list[str] = []
        assert db.index.get(SPACE, actions=acts).index_type == "hnsw"
        db.delete_specimen(name="a0")  # 19 >= 0.8 * 20: stays hnsw
        assert db.index.get(SPACE).index_type == "hnsw"
        assert db.check()["ok"]
    with backend.open("a") as db:  # the saved hnsw file is accepted under auto
        acts = []
        assert db.index.get(SPACE, actions=acts).index_type == "hnsw" and acts == []
        for i in range(1, 5):
            db.delete_specimen(name=f"a{i}")  # 15 < 16: back to flat
        assert db.index.get(SPACE).index_type == "flat"
        rows = db.reindex(index_type="hnsw")  # pinned: no longer follows the size
        assert rows[0]["configured"] == "hnsw" and rows[0]["index_type"] == "hnsw"
        assert db.reindex(index_type="auto")[0]["index_type"] == "flat"
        with pytest.raises(BadRequest, match="auto"):
            db.reindex(index_type="auto", options={"M": 8})
        assert db.check()["ok"]


def test_synthetic_signatures_are_seeded_and_standardised() -> None:
    a = synthetic_signatures(3000, 26, seed=1)
    assert a.shape == (3000, 26) and a.dtype == np.float32
    assert np.array_equal(a, synthetic_signatures(3000, 26, seed=1))
    assert not np.array_equal(a, synthetic_signatures(3000, 26, seed=2))
    assert np.allclose(a.mean(0), 0, atol=0.15) and np.allclose(a.std(0), 1, atol=0.15)
    # clustered, low intrinsic dimension like real signatures: a few components dominate
    ev = np.linalg.svd(a - a.mean(0), compute_uv=False) ** 2
    assert np.searchsorted(np.cumsum(ev) / ev.sum(), 0.9) + 1 <= 10
    gen = SignatureGenerator(26, seed=1)
    assert np.array_equal(gen.sample(10, seed=5), gen.sample(10, seed=5))


def test_bench_index_small_hnsw_meets_recall() -> None:
    r = bench_index(5000, dim=26, index_type="hnsw", n_queries=200)
    assert r["index_type"] == "hnsw" and r["recall_at_10"] >= 0.95
    assert r["memory_mb"] > 0 and r["query_p50_ms"] > 0
    with pytest.raises(BadRequest, match="index_type"):
        bench_index(100, index_type="annoy")


def test_cli_bench_index_json(cli_runner: Any) -> None:
    import api.cli.bench_cmds  # noqa: F401  (registers bench-index)

    res = cli_runner("bench-index", "--n", "10000", "--queries", "200", "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert set(d) >= {"index_type", "build_s", "memory_mb", "query_p50_ms", "query_p99_ms",
                      "recall_at_10"}
    assert d["index_type"] == auto_index_type(10_000) == "flat" and d["recall_at_10"] == 1.0
    human = cli_runner("bench-index", "--n", "2000", "--type", "ivf", "--queries", "50")
    assert human.exit_code == 0 and "recall@10" in human.output
    assert cli_runner("bench-index", "--n", "5").exit_code == 2
