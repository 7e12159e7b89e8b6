"""Tests of the orthogonal distance to extended superellipses (:mod:`shapelib.contour`) and of
the 2D extended fit that minimises it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import shapelib
from shapelib.contour import curve_points, foot_angles, orthogonal_residuals
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams, generate_extended
from shapelib.fit_extended import _tied_finalists, check_ext_eof, ext_eof_value

OUTLINES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "outlines"
SIZE = np.array([1.3, 0.6])
CTRL = np.array([0.3, 1.5, 0.8, 1.2, 0.2])


def brute_distance(size: np.ndarray, controls: np.ndarray, p: np.ndarray,
                   dense: int = 200_000) -> np.ndarray:
    """Distances (N,) from object-frame points ``p`` (N, 2) to the curve by brute force: the
    nearest of ``dense`` vertices equally spaced in the angle, then golden-section search of
    ``|p - s(t)|`` between its two neighbours (all points at once, to rounding)."""
    t = np.linspace(-np.pi, np.pi, dense, endpoint=False)
    d, k = cKDTree(curve_points(size, controls, t).s).query(p)
    h = 2.0 * np.pi / dense

    def dist(tt: np.ndarray) -> np.ndarray:
        return np.linalg.norm(curve_points(size, controls, tt).s - p, axis=1)

    lo, hi = t[k] - h, t[k] + h
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = dist(x1), dist(x2)
    for _ in range(90):
        left = f1 < f2  # the minimum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x1, x2 = np.where(left, hi - g * (hi - lo), x2), np.where(left, x1, lo + g * (hi - lo))
        f1, f2 = dist(x1), dist(x2)
    return np.minimum(np.minimum(f1, f2), d)


@pytest.fixture(scope="module")
def model() -> ExtendedParams:
    return ExtendedParams(size=SIZE, controls=CTRL)


def test_curve_points_are_the_model_surface(model):
    t = np.random.default_rng(0).uniform(-np.pi, np.pi, 80)
    cp = curve_points(SIZE, CTRL, t, control_derivatives=True)
    np.testing.assert_allclose(cp.s, model.surface_points(t), atol=1e-12)
    h = 1e-6
    fd = (curve_points(SIZE, CTRL, t + h).s - curve_points(SIZE, CTRL, t - h).s) / (2 * h)
    np.testing.assert_allclose(cp.ds_dt, fd, atol=1e-7)
    for j in range(len(CTRL)):
        dc = np.zeros(len(CTRL))
        dc[j] = h
        fd = (curve_points(SIZE, CTRL + dc, t).s - curve_points(SIZE, CTRL - dc, t).s) / (2 * h)
        np.testing.assert_allclose(cp.s * (cp.dlng_de * cp.de_dc[:, j])[:, None], fd, atol=1e-7)


def test_orthogonal_distance_is_the_nearest_curve_distance(model):
    rng = np.random.default_rng(1)
    on = model.sample_surface(300, seed=2)
    p = on + rng.normal(0, 0.05, on.shape)
    o = orthogonal_residuals(p, SIZE, CTRL)
    dense = np.vstack([model.polyline(200_000), model.surface_points(o.t)])
    d, _ = cKDTree(dense).query(p)
    np.testing.assert_allclose(np.abs(o.r), d, atol=2e-6)
    # signed like the radial distance: positive outside, negative inside
    far = np.abs(o.r) > 1e-3
    assert np.all(np.sign(o.r[far]) == np.sign(model.radial_distance(p[far])))
    # points on the curve are at distance 0 and their feet at their own angles
    np.testing.assert_allclose(orthogonal_residuals(on, SIZE, CTRL, False).r, 0, atol=1e-12)
    t_on = foot_angles(SIZE, CTRL, on)
    np.testing.assert_allclose(model.surface_points(t_on), on, atol=1e-9)


def _kernel_residuals(size: np.ndarray, ctrl: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The compiled kernel's residuals of object-frame points (identity pose)."""
    from shapelib.fit_extended import ExtendedProblem

    prob = ExtendedProblem(x=p, eof="orthogonal", counts=(len(ctrl),))
    return prob.evaluate(prob.pack(ExtendedParams(size=size, controls=ctrl)))[0]


@pytest.mark.parametrize("e_axis", [1.2, 1.6, 1.9])
def test_feet_next_to_axis_points_of_unbounded_curvature(e_axis):
    # an exponent above 1 at an axis angle makes the curvature unbounded there (locally
    # |x|^(2/e) with 2/e < 2): Newton alone overshoots the feet of points near the axes, and
    # the tangent computed at a foot exact to rounding is still off; both sides of the seam
    # at +-pi included
    size = np.array([0.9, 0.6])
    ctrl = np.tile([e_axis, 0.7], 4)  # knots -pi + k pi/4: the axis knots get e_axis
    axes = np.array([-np.pi, -np.pi / 2, 0.0, np.pi / 2, np.pi])
    dt = np.array([0.0, 1e-9, -1e-9, 1e-6, -1e-6, 1e-4, -1e-4, 1e-2, -1e-2])
    t = (axes[:, None] + dt[None, :]).ravel()
    on = curve_points(size, ctrl, t).s
    p = np.vstack([on * f for f in (0.8, 0.97, 1.03, 1.3)])
    o = orthogonal_residuals(p, size, ctrl, derivatives=False)
    d = brute_distance(size, ctrl, p)
    np.testing.assert_allclose(np.abs(o.r), d, rtol=0, atol=1e-11)
    np.testing.assert_array_equal(np.sign(o.r), np.repeat([-1.0, -1.0, 1.0, 1.0], len(t)))
    np.testing.assert_allclose(_kernel_residuals(size, ctrl, p), o.r, rtol=1e-12, atol=1e-15)
    # the feet are the nearest curve points
    np.testing.assert_allclose(np.linalg.norm(curve_points(size, ctrl, o.t).s - p, axis=1), d,
                               rtol=0, atol=1e-11)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), p=st.integers(1, 8))
def test_orthogonal_residual_is_the_brute_force_distance(seed, p):
    # random models (corners, and exponents above 1 at the axes), noisy points outside the
    # curve: reference and kernel both give the distance to the nearest curve point.  Inside,
    # next to a ridge of the distance (two feet at nearly equal distances more than one grid
    # spacing apart), the nearest grid vertex can pick the farther foot: a known limit of the
    # grid start, measured by tests/bench/check_kernels_2d.py
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.3, 1.0, 2)
    ctrl = rng.uniform(0.1, 1.5, p)
    m = ExtendedParams(size=size, controls=ctrl)
    pts = m.sample_surface(120, seed=seed % 1000)
    pts = pts * (1.0 + np.abs(rng.normal(0, 0.03, (len(pts), 1))))
    pts = pts[m.radial_distance(pts) > 1e-6]
    o = orthogonal_residuals(pts, size, ctrl, derivatives=False)
    d = brute_distance(size, ctrl, pts)
    np.testing.assert_allclose(np.abs(o.r), d, rtol=0, atol=1e-9 * size.max())
    assert np.all(o.r > 0)
    np.testing.assert_allclose(_kernel_residuals(size, ctrl, pts), o.r, rtol=1e-11,
                               atol=1e-13 * size.max())


def test_check_ext_eof():
    assert check_ext_eof(None, 2) == "orthogonal"
    assert check_ext_eof(None, 3) == "eof3"
    assert check_ext_eof("EOF2", 2) == "eof2"
    with pytest.raises(InvalidParameterError, match="2D"):
        check_ext_eof("orthogonal", 3)
    with pytest.raises(InvalidParameterError, match="orthogonal"):
        check_ext_eof("bogus", 2)


def _contour_rms(xy: np.ndarray, line: np.ndarray) -> float:
    d, _ = cKDTree(line).query(xy)
    return float(np.sqrt(np.mean(d**2)))


def test_orthogonal_fit_recovers_a_synthetic_outline():
    pts, truth = generate_extended(size=(1.0, 0.45), controls=(0.3, 1.2, 1.7, 0.6, 1.0, 1.5),
                                   n=400, noise=0.004, seed=3)
    res = shapelib.fit(pts, model="extended", control_points=(1, 8), seed=0)
    assert res.eof_name == "orthogonal" and res.config["eof"] == "orthogonal"
    assert res.history[0]["control_points"] == 1
    # close to the truth in both directions, at the noise level
    fwd = _contour_rms(truth.polyline(4000), res.params.polyline(4000))
    back = _contour_rms(res.params.polyline(4000), truth.polyline(4000))
    assert max(fwd, back) < 0.01
    assert res.metrics["rms_orthogonal"] < 0.006
    # the chosen level's recorded EOF (taken from its polish cost in the normalised frame)
    # is the result's own world-frame EOF
    chosen = next(h for h in res.history if h["control_points"] == res.metrics["control_points"])
    assert np.all(res.weights == 1.0)
    assert chosen["eof"] == pytest.approx(res.eof, rel=1e-9)
    assert res.eof == pytest.approx(ext_eof_value(res.params, pts, "orthogonal"), rel=1e-12)


def test_orthogonal_fit_beats_the_ray_eof_on_the_contour():
    pts, _ = generate_extended(size=(1.0, 0.3), controls=(0.2, 1.6, 0.9, 1.8, 0.4, 1.1),
                               n=300, noise=0.01, seed=8)
    kw = {"model": "extended", "control_points": (1, 6), "seed": 0}
    orth = shapelib.fit(pts, **kw)
    ray = shapelib.fit(pts, eof="eof2", **kw)
    e_orth = _contour_rms(pts, orth.params.polyline(4000))
    e_ray = _contour_rms(pts, ray.params.polyline(4000))
    assert e_orth <= e_ray * 1.001


@pytest.mark.skipif(not OUTLINES.is_dir(), reason=f"{OUTLINES} not found (shared data absent)")
# Mandibles (apodemus) are the outlines the extended model reaches least well (README, #3):
# against a plain fit that the robust stage no longer degrades, apodemus 1 gains ~11%, so it
# is held to "better than plain" rather than to the 0.8 ratio of the others.
@pytest.mark.parametrize("name, index, ratio", [("hearts", 0, 0.8), ("bot", 1, 0.8),
                                                ("apodemus", 1, 1.0)])
def test_real_outlines_beat_the_plain_error(name, index, ratio):
    line = (OUTLINES / f"{name}.jsonl").read_text().splitlines()[index]
    xy = np.asarray(json.loads(line)["points"], float)
    plain = shapelib.fit(xy)
    res = shapelib.fit(xy, model="extended", control_points=(1, 10), seed=0)
    # the robust stage may not throw most of an outline away
    assert res.metrics["inlier_fraction"] >= 0.5
    assert (_contour_rms(xy, res.params.polyline(4000))
            < ratio * _contour_rms(xy, plain.mesh(1000)))
    # level 1 is a plain superellipse refined in the same distance: never worse than the plain
    # model it starts from (the plain fit's answer or a finalist tied with it, see
    # fit_extended's module docstring)
    lvl1 = res.history[0]
    assert lvl1["control_points"] == 1 and len(lvl1["controls"]) == 1
    start = [plain.params, *_tied_finalists(plain, xy, "eof2")][res.metrics["start_finalist"]]
    plain_orth = ext_eof_value(ExtendedParams.from_plain(start), xy, "orthogonal")
    assert lvl1["eof"] <= plain_orth * (1 + 1e-9)
