"""Tests of the robust (EM inlier-weighting) stage of :func:`shapelib.fit`."""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib.metrics import surface_distance
from shapelib.superquadric import radial_distance

SHAPES = [
    ((0.9, 0.6, 0.4), (0.5, 1.2), 1),
    ((1.0, 0.8, 0.5), (1.0, 1.0), 2),
    ((0.7, 0.5, 0.9), (0.3, 0.6), 3),
    ((0.8, 0.4, 0.35), (1.5, 0.4), 4),
]


def _with_outliers(size, eps, seed: int, fraction: float = 0.2, noise: float = 0.01):
    """1% noise, then ``fraction`` of the points replaced by strays uniform in a box 1.5x the
    clean cloud's bounding box.  Written here (not via ``generate``) to know which are strays."""
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=noise, seed=seed)
    rng = np.random.default_rng(1000 + seed)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, 0.75 * (hi - lo)
    k = int(fraction * len(pts))
    idx = rng.choice(len(pts), k, replace=False)
    pts = pts.copy()
    pts[idx] = rng.uniform(mid - half, mid + half, (k, 3))
    stray = np.zeros(len(pts), bool)
    stray[idx] = True
    return pts, truth, stray


@pytest.mark.parametrize(("size", "eps", "seed"), SHAPES)
def test_recovers_shape_among_twenty_percent_outliers(size, eps, seed) -> None:
    pts, truth, stray = _with_outliers(size, eps, seed)
    res = shapelib.fit(pts, seed=0)
    err = surface_distance(res.params, truth, n=2000) / max(size)
    assert err < 0.01
    # strays that happen to fall on the surface cannot be told apart; most are far from it
    recall = np.mean(~res.inliers[stray])
    kept = np.mean(res.inliers[~stray])
    assert recall > 0.8, recall
    assert kept > 0.9, kept
    assert res.metrics["robust_iters"] > 0
    assert res.metrics["inlier_fraction"] == pytest.approx(res.inliers.mean())
    assert np.all((res.weights >= 0) & (res.weights <= 1))


def test_robust_beats_the_plain_fit_on_outliers() -> None:
    size, eps, seed = SHAPES[0]
    pts, truth, _ = _with_outliers(size, eps, seed)
    robust = shapelib.fit(pts, seed=0, robust=True)
    plain = shapelib.fit(pts, seed=0, robust=False)
    e_r = surface_distance(robust.params, truth, n=2000) / max(size)
    e_p = surface_distance(plain.params, truth, n=2000) / max(size)
    assert e_r < 0.01
    assert e_p > 2 * e_r  # the strays pull the unweighted fit off the surface
    assert plain.inliers.all() and plain.metrics["robust_iters"] == 0


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_auto_leaves_clean_data_alone(noise) -> None:
    pts, truth = shapelib.generate_with_truth(size=(0.9, 0.6, 0.4), eps=(0.7, 1.1), n=1500,
                                              noise=noise, seed=9)
    res = shapelib.fit(pts, seed=0, robust="auto")
    assert res.inliers.all()
    np.testing.assert_array_equal(res.weights, 1.0)
    assert res.metrics["robust_iters"] == 0
    assert surface_distance(res.params, truth, n=2000) / 0.9 < 0.01


def test_robust_fit_is_deterministic() -> None:
    pts, _, _ = _with_outliers(*SHAPES[1])
    a = shapelib.fit(pts, seed=2)
    b = shapelib.fit(pts, seed=2)
    np.testing.assert_array_equal(a.params.size, b.params.size)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def _mandible_like(n: int = 64) -> np.ndarray:
    """A closed, lobed outline no superellipse fits well (its residual tail is model misfit)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 1.0 + 0.35 * np.cos(3 * t) + 0.15 * np.sin(5 * t)
    return np.c_[2.0 * r * np.cos(t), r * np.sin(t)]


def test_model_misfit_does_not_make_the_robust_stage_discard_the_outline() -> None:
    pts = _mandible_like()
    res = shapelib.fit(pts, model="superellipse", seed=0)
    # misfit alone (no strays by the density test) does not switch the robust stage on
    assert res.metrics["stages"]["robust"] is False
    assert res.metrics["inlier_fraction"] == 1.0
    assert np.isfinite(res.metrics["rms_radial"])
    plain = shapelib.fit(pts, model="superellipse", seed=0, robust=False)
    # whatever the robust stage did, the reported fit explains the outline as well as the
    # unweighted one (within 10% RMS over every point)
    rms_all = float(np.sqrt(np.mean(radial_distance(res.params, pts) ** 2)))
    rms_plain = float(np.sqrt(np.mean(radial_distance(plain.params, pts) ** 2)))
    assert rms_all <= 1.1 * rms_plain


def test_real_outlines_keep_most_points(shared_data) -> None:
    import json

    worst = 1.0
    for name in ("apodemus", "bot"):
        with open(shared_data / "outlines" / f"{name}.jsonl") as fh:
            for k, line in enumerate(fh):
                if k >= 5:
                    break
                pts = np.asarray(json.loads(line)["points"], float)
                res = shapelib.fit(pts, model="superellipse", seed=0)
                worst = min(worst, res.metrics["inlier_fraction"])
                assert np.isfinite(res.metrics["rms_radial"]), (name, k)
    assert worst >= 0.6  # most of every outline kept


def test_em_from_a_wrong_basin_does_not_absorb_the_strays() -> None:
    # shape 1 of tests/bench/bench_fit.py with 20% strays: EM run from the probe's wrong basin
    # widened its Gaussian until 88-95% of the points were inliers of a shape 10% off; its
    # spread is now bounded by a multiple of the measured surface noise
    rng = np.random.default_rng(2026)
    for _ in range(2):
        size, eps = rng.uniform(0.3, 1.0, 3), rng.uniform(0.2, 1.8, 2)
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=0.01,
                                              outliers=0.2, seed=1001)
    for seed in (0, 1):
        res = shapelib.fit(pts, seed=seed)
        assert surface_distance(res.params, truth, n=3000) < 0.01 * size.max()
        assert 0.75 < res.metrics["inlier_fraction"] < 0.85
