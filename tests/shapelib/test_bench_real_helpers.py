"""The helper functions of tests/bench/bench_real.py whose logic could be silently wrong.

The benchmark is not collected by pytest; its module is imported by path (cheap: no data is
read and nothing is fitted at import).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_real.py"


@pytest.fixture(scope="module")
def br():
    spec = importlib.util.spec_from_file_location("bench_real_under_test", _PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _naive_ranks(q: np.ndarray, g: np.ndarray) -> list[int]:
    out = []
    for i in range(len(q)):
        d = [float(np.linalg.norm(q[i] - g[j])) for j in range(len(g))]
        out.append(sum(1 for x in d if x <= d[i]))
    return out


def test_pair_ranks_known_layout(br):
    # 1D distances from each query to the gallery (own partner starred):
    # q0: 0.1*, 13, 5, 11 -> 1;  q1: 9.9, 3*, 15, 1 -> 2;  q2: 19.9, 7, 25*, 9 -> 4;
    # q3: 29.9, 17, 35, 19* -> 2
    q = np.array([[0.0], [10.0], [20.0], [30.0]])
    g = np.array([[0.1], [13.0], [-5.0], [11.0]])
    assert br.pair_ranks(q, g).tolist() == [1, 2, 4, 2]


def test_pair_ranks_matches_brute_force_and_ties_count_against(br):
    rng = np.random.default_rng(3)
    q = rng.normal(size=(40, 5))
    g = q + rng.normal(scale=0.8, size=q.shape)
    g[7] = g[3]  # a duplicate gallery row: a tie for query 3 and query 7
    assert br.pair_ranks(q, g).tolist() == _naive_ranks(q, g)
    assert br.pair_ranks(q, g)[3] >= 2 and br.pair_ranks(q, g)[7] >= 2


def test_pair_ranks_lost_fit_is_last(br):
    q = np.array([[0.0, 0.0], [1.0, 1.0], [np.nan, np.nan]])
    g = np.array([[0.0, 0.1], [np.nan, np.nan], [5.0, 5.0]])
    r = br.pair_ranks(q, g)
    assert r.tolist() == [1, 3, 3]


def test_distance_ratio(br):
    a = np.array([[0.0], [10.0], [20.0]])
    b = a + 1.0
    out = br.distance_ratio(a, b)
    assert out["within_median"] == pytest.approx(1.0)
    # off-diagonal |a_i - b_j|: 11, 21, 9, 11, 19, 9 -> median 11
    assert out["between_median"] == pytest.approx(11.0)
    assert out["ratio"] == pytest.approx(1.0 / 11.0)


@pytest.mark.parametrize(("angles", "spread"), [
    ([10.0, 20.0], 10.0),
    ([89.5, 0.3], 0.8),  # across the wrap
    ([-0.4, 0.4, 90.2], 0.8),
    ([0.0, 45.0], 45.0),
    ([5.0], 0.0),
])
def test_circular_spread(br, angles, spread):
    assert br.circular_spread(angles, 90.0) == pytest.approx(spread)


def test_circular_offset(br):
    assert br.circular_offset(91.0) == pytest.approx(1.0)
    assert br.circular_offset(-44.0) == pytest.approx(-44.0)
    assert br.circular_offset(46.0) == pytest.approx(-44.0)
    assert br.circular_offset(-179.5) == pytest.approx(0.5)


def test_on_bound(br):
    lo, hi = br.TOL.eps_min, br.TOL.eps_max
    assert br.on_bound([lo + 5e-4, 1.0])
    assert br.on_bound([1.0, hi - 5e-4])
    assert not br.on_bound([lo + 2e-3, hi - 2e-3])


def test_stratified_order_is_balanced_and_seeded(br):
    labels = np.array(["a"] * 10 + ["b"] * 3 + ["c"] * 6 + ["d"] * 1)
    order = br.stratified_order(labels, seed=5)
    assert sorted(order.tolist()) == list(range(len(labels)))
    assert order.tolist() == br.stratified_order(labels, seed=5).tolist()
    assert order.tolist() != br.stratified_order(labels, seed=6).tolist()
    # rounds of one per class: 4 (a, b, c, d), then 3 (d is out), then one more
    first = labels[order[:8]]
    counts = {c: int((first == c).sum()) for c in "abcd"}
    assert counts["d"] == 1
    assert sorted(counts[c] for c in "abc") == [2, 2, 3]


def test_make_halves_disjoint_and_posed(br):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 3)) * [3.0, 2.0, 1.0]
    a, b = br.make_halves(pts, seed=1, index=4)
    a2, _ = br.make_halves(pts, seed=1, index=4)
    assert a.shape == b.shape == (100, 3)
    assert np.array_equal(a, a2)  # seeded by (seed, index)
    # the same model index under a different seed is posed differently
    assert not np.allclose(a, br.make_halves(pts, seed=2, index=4)[0])
    # a rigid motion plus scale plus 1 % noise: sorted centred radii match the source's up
    # to the scale, so the ratio of RMS radii is the scale and the shapes agree
    perm = np.random.default_rng([1, 4]).permutation(200)
    src = pts[perm[:100]]
    r_src = np.linalg.norm(src - src.mean(0), axis=1)
    r_a = np.linalg.norm(a - a.mean(0), axis=1)
    s = np.sqrt(np.mean(r_a**2) / np.mean(r_src**2))
    assert 0.1 <= s <= 10.0
    assert np.allclose(r_a / s, r_src, atol=0.05 * np.sqrt(np.mean(r_src**2)))
