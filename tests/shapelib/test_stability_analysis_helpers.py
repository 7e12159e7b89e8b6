"""The helpers of tests/bench/analyze_stability_metric.py and analyze_stability_search.py.

The analyses are not collected by pytest; their modules are imported by path (cheap: no data is
read and nothing is fitted at import).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shapelib.signature.moments import _surface_raw_3d

_BENCH = Path(__file__).resolve().parents[1] / "bench"
FAST = settings(max_examples=15, deadline=None, derandomize=True, database=None)


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_under_test", _BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def metric():
    return _load("analyze_stability_metric")


@pytest.fixture(scope="module")
def search():
    return _load("analyze_stability_search")


def _pairs(seed: int, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Halves of ``n`` random 'models': a shared point plus correlated within-pair noise."""
    rng = np.random.default_rng(seed)
    mix_b = rng.normal(size=(4, 4)) + 3.0 * np.eye(4)  # every direction varies across models
    mix_w = 0.2 * rng.normal(size=(4, 4))
    centre = rng.normal(size=(n, 4)) @ mix_b
    return (centre + rng.normal(size=(n, 4)) @ mix_w,
            centre + rng.normal(size=(n, 4)) @ mix_w)


@FAST
@given(st.integers(0, 2**31 - 1))
def test_lda_map_is_the_likelihood_ratio_metric(metric, seed):
    """``M M^T = S_within^-1 - S_total^-1``: squared distances under the map are the Gaussian
    log-likelihood-ratio form of same-model against different-model differences."""
    a, b = _pairs(seed)
    (off, mat), lam = metric.lda_map(a, b)
    d = (a - b) / np.sqrt(2.0)
    sw = d.T @ d / len(d)
    stot = np.cov(np.concatenate([a, b]).T)
    assert np.all(lam[:-1] >= lam[1:]) and lam[-1] > 1.0
    np.testing.assert_allclose(mat @ mat.T, np.linalg.inv(sw) - np.linalg.inv(stot),
                               rtol=1e-8, atol=1e-8 * np.abs(np.linalg.inv(sw)).max())
    np.testing.assert_allclose(off, np.concatenate([a, b]).mean(axis=0))


@FAST
@given(st.integers(0, 2**31 - 1))
def test_unweighted_lda_map_whitens_the_within_pair_scatter(metric, seed):
    a, b = _pairs(seed)
    (_, mat), _ = metric.lda_map(a, b, weighted=False)
    d = ((a - b) / np.sqrt(2.0)) @ mat
    np.testing.assert_allclose(d.T @ d / len(d), np.eye(4), atol=1e-8)


def test_stabilise_is_finite_and_keeps_each_invariants_order(metric):
    rng = np.random.default_rng(3)
    raw = np.array([_surface_raw_3d(np.exp(rng.uniform(np.log(0.25), 0.0, 3)),
                                    rng.uniform(0.1, 1.9, 2), 16) for _ in range(40)])
    out = metric.stabilise(raw)
    assert out.shape == raw.shape and np.all(np.isfinite(out))
    for j in range(raw.shape[1]):  # every transform is increasing
        o = np.argsort(raw[:, j], kind="stable")
        assert np.all(np.diff(out[o, j]) >= 0), j


def test_subset_ranks_match_a_naive_count(search):
    rng = np.random.default_rng(5)
    ga, gb = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    gb[4] = ga[4] + 1e-3  # a pair that finds itself first
    idx = np.array([4, 7, 19])
    got = search.subset_ranks(ga, gb, idx)
    want = []
    for q, g in ((ga, gb), (gb, ga)):
        for i in idx:
            own = np.linalg.norm(q[i] - g[i])
            want.append(int(np.sum(np.linalg.norm(q[i] - g, axis=1) <= own)))
    assert got.tolist() == want and got[0] == 1 and got[3] == 1


def test_tol_overrides_are_undone(search):
    from shapelib.defaults import TOL

    before = TOL.final_points
    old = search._set_tol({"final_points": before + 1})
    assert TOL.final_points == before + 1 and old == {"final_points": before}
    search._set_tol(old)
    assert TOL.final_points == before
