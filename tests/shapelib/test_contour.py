"""Tests of the orthogonal distance to extended superellipses (:mod:`shapelib.contour`) and of
the 2D extended fit that minimises it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import shapelib
from shapelib.contour import curve_points, foot_angles, orthogonal_residuals
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams, generate_extended
from shapelib.fit_extended import check_ext_eof, ext_eof_value

OUTLINES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "outlines"
SIZE = np.array([1.3, 0.6])
CTRL = np.array([0.3, 1.5, 0.8, 1.2, 0.2])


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
    # points on the curve are at distance 0 and their feet (nearly) at their own angles: the
    # residual is second order in a foot's error, and Newton slows down next to the axis
    # points, where an exponent near 2 makes the curvature unbounded
    np.testing.assert_allclose(orthogonal_residuals(on, SIZE, CTRL, False).r, 0, atol=1e-9)
    t_on = foot_angles(SIZE, CTRL, on)
    np.testing.assert_allclose(model.surface_points(t_on), on, atol=1e-4)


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
    # fit it starts from
    lvl1 = res.history[0]
    assert lvl1["control_points"] == 1 and len(lvl1["controls"]) == 1
    plain_orth = ext_eof_value(ExtendedParams.from_plain(plain.params), xy, "orthogonal")
    assert lvl1["eof"] <= plain_orth * (1 + 1e-9)
