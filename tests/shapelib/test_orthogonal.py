"""Orthogonal point-to-surface distances (shapelib.orthogonal) and the partial-view polish."""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib import _kernels as K
from shapelib import orthogonal as O
from shapelib.eof import Problem, pack_theta
from shapelib.fit_select import partial_view
from shapelib.metrics import point_to_surface, surface_distance
from shapelib.rotation import exp_so3


def _cloud(seed: int, noise: float = 0.01, partial: bool = False):
    rng = np.random.default_rng(seed)
    size, eps = rng.uniform(0.3, 1.0, 3), rng.uniform(0.3, 1.7, 2)
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=800, noise=noise,
                                              partial=partial, seed=seed)
    return pts, truth


@pytest.mark.parametrize("seed", range(4))
def test_distances_match_a_dense_surface_sampling(seed) -> None:
    pts, truth = _cloud(seed, noise=0.02)
    d = O.orthogonal_distance(truth, pts)
    ref = point_to_surface(pts, truth, n_ref=200000)
    assert np.median(np.abs(np.abs(d) - ref)) < 2e-4 * truth.size.max()
    # signed: positive outside (F > 1)
    outside = shapelib.superquadric.inside_outside(truth, pts) > 1
    assert np.mean((d > 0) == outside) > 0.99


@pytest.mark.skipif(not K.HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("weighted", [False, True])
def test_kernel_matches_numpy(weighted) -> None:
    rng = np.random.default_rng(5)
    pts, truth = _cloud(5)
    r0 = exp_so3(rng.normal(size=3))
    theta = pack_theta(truth, r0) + rng.normal(0, 0.02, 11)
    sw = rng.uniform(0, 1, len(pts)) if weighted else None
    r_ref, j_ref = O.evaluate_numpy(pts, theta, r0, sw)
    r, j = O.evaluate(pts, theta, r0, sw)
    np.testing.assert_allclose(r, r_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(j, j_ref, rtol=1e-8, atol=1e-10)


def test_jacobian_matches_finite_differences() -> None:
    # exact only at exact foot points; the one-round iteration is close on a smooth shape
    pts, truth = shapelib.generate_with_truth(size=(0.8, 0.6, 0.5), eps=(0.9, 1.1), n=500,
                                              noise=0.02, seed=3)
    r0 = truth.rotation
    theta = pack_theta(truth, r0)
    _, j = O.evaluate_numpy(pts, theta, r0)
    fd = np.empty_like(j)
    for k in range(11):
        dt = np.zeros(11)
        dt[k] = 1e-6
        fd[:, k] = (O.evaluate_numpy(pts, theta + dt, r0, jacobian=False)[0]
                    - O.evaluate_numpy(pts, theta - dt, r0, jacobian=False)[0]) / 2e-6
    err = np.abs(fd - j)
    assert np.median(err) < 1e-5 * np.max(np.abs(j))
    assert np.max(err) < 1e-2 * np.max(np.abs(j))  # measured 2.6e-3


def test_partial_views_are_told_from_whole_clouds() -> None:
    for seed in range(6):
        for partial in (False, True):
            pts, truth = _cloud(seed, partial=partial)
            assert partial_view(truth, pts, np.ones(len(pts))) is partial


def test_a_half_view_is_refined_in_the_orthogonal_distance() -> None:
    # shape 15 of tests/bench/bench_fit.py, on whose half view EOF3's own optimum (LM started
    # at the truth) lies 3% away; the orthogonal optimum, 0.1%
    rng = np.random.default_rng(2026)
    for _ in range(16):
        size, eps = rng.uniform(0.3, 1.0, 3), rng.uniform(0.2, 1.8, 2)
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=0.01,
                                              partial=True, seed=1015)
    prob = Problem(x=pts, eof="eof3", r0=truth.rotation)
    th, *_ = shapelib.fit_lsq.polish(prob, prob.pack(truth), 200)
    assert surface_distance(prob.unpack(th), truth, n=3000) > 0.02 * size.max()
    res = shapelib.fit(pts, seed=0)
    assert "orthogonal" in res.message
    assert surface_distance(res.params, truth, n=3000) < 0.01 * size.max()
    # naming the EOF minimises that EOF alone
    named = shapelib.fit(pts, seed=0, eof="eof3")
    assert "orthogonal" not in named.message
    assert surface_distance(named.params, truth, n=3000) > 0.02 * size.max()


def test_whole_clouds_keep_the_eof_fit() -> None:
    pts, _ = _cloud(2)
    res = shapelib.fit(pts, seed=0)
    assert "orthogonal" not in res.message
    named = shapelib.fit(pts, seed=0, eof="eof3")
    np.testing.assert_array_equal(res.params.size, named.params.size)
