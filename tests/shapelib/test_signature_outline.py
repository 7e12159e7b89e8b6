"""Tests of ``extended-2d-v2`` (:mod:`shapelib.signature.outline`): a signature of the fitted
outline model's parameters alone, invariant to pose, scale, start point and point order,
stable across samplings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams, generate_extended
from shapelib.params import SuperquadricParams
from shapelib.rotation import rot2d
from shapelib.signature import get_space, signature, signature_spaces
from shapelib.signature import outline as ol

V2 = "extended-2d-v2"
EXACT = settings(max_examples=25, deadline=None, derandomize=True, database=None)
FITS = settings(max_examples=6, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def random_ext(rng: np.random.Generator, p: int = 8) -> ExtendedParams:
    """A smooth random extended superellipse in a random pose."""
    return ExtendedParams(size=np.exp(rng.uniform(np.log(0.4), 0.0, 2)),
                          controls=rng.uniform(0.4, 1.6, p), rotation=rot2d(rng.uniform(-3, 3)),
                          translation=rng.normal(0, 3, 2))


def _shift(c: np.ndarray, turns: float) -> np.ndarray:
    """Control values of f(theta - 2 pi turns) at the same knots (periodic spline values)."""
    p = ExtendedParams(size=[1.0, 1.0], controls=c)
    knots = np.linspace(-np.pi, np.pi, len(c), endpoint=False)
    return np.asarray(p.eps_theta(np.mod(knots - 2 * np.pi * turns + np.pi, 2 * np.pi) - np.pi))


# ---------------------------------------------------------------------------- registry
def test_registered_with_its_levels_and_the_shared_coarse_level():
    s = signature_spaces()[V2]
    assert s["model"] == "extended" and s["spatial_dim"] == 2 and s["version"] == 2
    assert s["levels"] == {"coarse": 4, "exponent": 15, "curve": 52}
    assert s["components"][:4] == signature_spaces()["superellipse-2d-v1"]["components"][:4]
    p = random_ext(np.random.default_rng(0))
    np.testing.assert_array_equal(signature(p, V2)[:4], signature(p, "extended-2d-v1")[:4])


def test_parameters_only():
    """A fit's vector is its parameters' vector: the points are never read."""
    pts, _ = generate_extended(size=(1.0, 0.5), controls=(0.5, 1.4, 0.8, 1.2, 0.6), n=400,
                               noise=0.01, seed=3)
    res = shapelib.fit(pts, model="extended", seed=0)
    v = signature(res, V2)
    np.testing.assert_array_equal(v, signature(res.params, V2))
    np.testing.assert_array_equal(v, signature(res, V2, points=pts[::-1] * 2.0))


# ---------------------------------------------------------------------------- exact invariance
@EXACT
@given(st.integers(0, 2**31 - 1))
def test_pose_scale_and_frame_symmetries_exact(seed):
    """Rigid motion, scale, the half turn of the frame (same curve, controls shifted by pi) and
    the quarter turn with swapped sizes (the start point of the model's curve moves): one
    vector."""
    rng = np.random.default_rng(seed)
    p = random_ext(rng)
    base = signature(p, V2)
    moved = p.replace(rotation=rot2d(rng.uniform(-3, 3)), translation=rng.normal(0, 9, 2),
                      size=p.size * 10 ** rng.uniform(-2, 2))
    np.testing.assert_allclose(signature(moved, V2), base, atol=2e-4)
    half = p.replace(controls=_shift(p.controls, 0.5), rotation=p.rotation @ rot2d(np.pi))
    np.testing.assert_allclose(half.polyline(64), p.polyline(64)[np.r_[32:64, 0:32]],
                               atol=1e-9)  # the same curve, started half way round
    np.testing.assert_allclose(signature(half, V2), base, atol=2e-4)
    # a quarter turn: sizes swapped, f(theta) -> f(theta + pi/2) at the same knots (exact for
    # a knot count divisible by 4)
    quarter = p.replace(size=p.size[::-1], controls=_shift(p.controls, 0.25),
                        rotation=p.rotation @ rot2d(-np.pi / 2))
    np.testing.assert_allclose(quarter.polyline(64), p.polyline(64)[np.r_[48:64, 0:48]],
                               atol=1e-9)
    np.testing.assert_allclose(signature(quarter, V2), base, atol=2e-4)


def test_control_count_and_plain_models():
    """A plain superellipse and its extended copies with any control count: one vector, and
    the exponent level is the plain model's own."""
    plain = SuperquadricParams(size=[1.0, 0.6], eps=[0.6], rotation=rot2d(0.4))
    v = signature(plain, V2)
    for p in (1, 4, 9):
        np.testing.assert_allclose(signature(ExtendedParams.from_plain(plain, p=p), V2), v,
                                   atol=1e-5)
    ellipse = SuperquadricParams(size=[1.0, 0.6], eps=[1.0])
    np.testing.assert_allclose(ol.exponent_level(ellipse), 0.0, atol=1e-12)
    assert np.all(ol.exponent_level(plain)[:-1] > 0)  # a squarer curve lies outside the ellipse


def test_tells_shapes_apart():
    rng = np.random.default_rng(7)
    a, b = random_ext(rng), random_ext(rng)
    bumpy = a.replace(controls=a.controls * (1 + 0.4 * np.cos(
        3 * np.linspace(-np.pi, np.pi, len(a.controls), endpoint=False))))
    sa = signature(a, V2)
    assert np.linalg.norm(signature(b, V2) - sa) > 1.0
    assert np.linalg.norm(signature(bumpy, V2) - sa) > 0.3


def test_even_harmonic_sign_is_continuous():
    """The soft sign fades the even harmonics continuously through f = 0 (no jump)."""
    from shapelib import _signature_outline as c

    p = random_ext(np.random.default_rng(11))
    e = ol.curve_efd(p)
    f = ol.even_projection(e, c.EVEN_AXIS)
    flipped = e.copy()
    flipped[1::2] *= -1  # the other normalisation of the same curve
    assert ol.even_projection(flipped, c.EVEN_AXIS) == pytest.approx(-f)
    np.testing.assert_allclose(flipped[1::2] * np.tanh(-f / c.TAU), e[1::2] * np.tanh(f / c.TAU))


# ---------------------------------------------------------------------------- fitted outlines
def _posed(pts: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    scale = 10 ** rng.uniform(-1, 1)
    x = scale * pts @ rot2d(rng.uniform(-np.pi, np.pi)).T + rng.normal(0, 5, 2)
    return np.roll(x, int(rng.integers(len(x))), axis=0)


def test_fit_invariance_pose_scale_start_point_and_order():
    """The same points rigidly moved, rescaled, started elsewhere, reversed or shuffled give
    (nearly) the same vector -- far nearer than another shape's."""
    rng = np.random.default_rng(5)
    pts, _ = generate_extended(size=(1.0, 0.55), controls=(0.5, 1.3, 0.7, 1.5, 0.6, 1.1), n=300,
                               noise=0.005, pose="identity", seed=5)
    base = signature(shapelib.fit(pts, model="extended", seed=0), V2)
    other = signature(shapelib.fit(generate_extended(
        size=(1.0, 0.8), controls=(1.2, 0.6, 1.4, 0.9), n=300, noise=0.005, seed=6)[0],
        model="extended", seed=0), V2)
    gap = np.linalg.norm(other - base)
    for x in (_posed(pts, rng), _posed(pts, rng)[::-1], pts[rng.permutation(len(pts))]):
        d = np.linalg.norm(signature(shapelib.fit(x, model="extended", seed=0), V2) - base)
        assert d < 0.1 * gap


@FITS
@given(st.integers(0, 2**31 - 1))
def test_stable_across_samplings(seed):
    """Two samplings of one outline at 1 % noise in random poses: on every level the two fits'
    vectors are nearer each other than a third of the median distance between the outline and
    other random outlines of the same family.

    A parameter-only vector is as stable as the fit: pairs where either fit is in a wrong
    basin (RMS residual above 1.5 % of the size, the benchmarks' criterion; e.g. near-equal
    sizes fitted once as a round p = 6 model and once as an oblong p = 10 one) are not this
    test's subject (``bench_signature.py --only outlines`` measures every pair)."""
    rng = np.random.default_rng(seed)
    truth = random_ext(rng, p=6)
    sigs = []
    for _ in range(2):
        pts, _ = generate_extended(size=truth.size, controls=truth.controls, n=400, noise=0.01,
                                   seed=int(rng.integers(2**31)))
        res = shapelib.fit(_posed(pts, rng), model="extended", seed=0)
        assume(res.metrics["rms_orthogonal"] < 0.015 * float(np.max(res.params.size)))
        sigs.append(signature(res, V2))
    others = np.stack([signature(random_ext(rng, p=6), V2) for _ in range(20)])
    start = 0
    for name, end in get_space(V2).levels.items():
        sl = slice(start, end)
        within = float(np.linalg.norm(sigs[0][sl] - sigs[1][sl]))
        between = float(np.median(np.linalg.norm(others[:, sl] - sigs[0][sl], axis=1)))
        assert within < between / 3, (name, within, between)
        start = end


# ---------------------------------------------------------------------------- bad input
def test_bad_input_one_clear_error():
    p3 = SuperquadricParams(size=[1.0, 0.6, 0.4], eps=[0.5, 1.0])
    with pytest.raises(InvalidParameterError, match="'extended-2d-v2' is 2D but the model is 3D"):
        signature(p3, V2)
    with pytest.raises(InvalidParameterError, match="expected a FitResult"):
        signature(np.ones(5), V2)
    with pytest.raises(InvalidParameterError, match="extended-2d-v9"):
        signature(random_ext(np.random.default_rng(0)), "extended-2d-v9")
    with pytest.raises(InvalidParameterError, match="needs a 2D model"):
        ol.exponent_function(p3, np.zeros(3))
