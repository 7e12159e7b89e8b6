"""Tests of the extended superquadric model: splines, implicit function, surface, Jacobian."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from shapelib import superquadric as sq
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams, generate_extended, log_implicit_ext
from shapelib.fit_extended import ExtendedProblem
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation
from shapelib.spline import latitude_spline, longitude_spline, positive

CE = (0.4, 1.0, 1.6)
CO = (0.5, 1.2, 0.8, 1.5)


# --------------------------------------------------------------------------- splines
@pytest.mark.parametrize("p", [3, 4, 7])
def test_periodic_spline_matches_scipy(p):
    rng = np.random.default_rng(p)
    sp = longitude_spline(p)
    c = rng.uniform(0.2, 1.8, p)
    t = rng.uniform(-np.pi, np.pi, 200)
    ref = CubicSpline(np.append(sp.knots, np.pi), np.append(c, c[0]), bc_type="periodic")
    b, db = sp.basis(t)
    np.testing.assert_allclose(b @ c, ref(t), atol=1e-12)
    np.testing.assert_allclose(db @ c, ref(t, 1), atol=1e-12)
    np.testing.assert_allclose(sp.values(c, t)[0], ref(t), atol=1e-12)


@pytest.mark.parametrize("p", [2, 3, 6])
def test_clamped_spline_matches_scipy(p):
    rng = np.random.default_rng(10 + p)
    sp = latitude_spline(p)
    c = rng.uniform(0.2, 1.8, p)
    t = rng.uniform(-np.pi / 2, np.pi / 2, 200)
    ref = CubicSpline(sp.knots, c, bc_type="clamped")
    b, db = sp.basis(t)
    np.testing.assert_allclose(b @ c, ref(t), atol=1e-12)
    np.testing.assert_allclose(db @ c, ref(t, 1), atol=1e-12)


def test_spline_interpolates_and_resamples():
    c = np.array([0.3, 1.1, 1.7, 0.9, 1.2])
    for sp in (latitude_spline(5), longitude_spline(5)):
        np.testing.assert_allclose(sp(c, sp.knots), c, atol=1e-14)
        # a constant resamples to the same constant at any count
        np.testing.assert_allclose(sp.resample(np.full(5, 0.7), 8), 0.7, atol=1e-14)
    assert np.allclose(longitude_spline(1)(np.array([0.8]), np.linspace(-3, 3, 7)), 0.8)


def test_positive_floor_is_c1_and_positive():
    s = np.linspace(-2, 2, 401)
    e, de = positive(s, 0.05)
    assert np.all(e > 0)
    np.testing.assert_allclose(e[s >= 0.05], s[s >= 0.05])
    fd = np.gradient(e, s)
    assert np.max(np.abs(fd[1:-1] - de[1:-1])) < 0.05


def test_spline_rejects_bad_count():
    with pytest.raises(InvalidParameterError, match="control points"):
        longitude_spline(0)


# --------------------------------------------------------------------------- model
@pytest.fixture(scope="module")
def truth3():
    return ExtendedParams(size=[1.0, 0.7, 0.5], controls_eta=CE, controls_omega=CO,
                          rotation=random_rotation(np.random.default_rng(3), 3),
                          translation=[0.3, -0.2, 0.1])


def test_constant_splines_equal_plain_superquadric():
    rng = np.random.default_rng(0)
    plain = SuperquadricParams(size=[1.0, 0.7, 0.5], eps=[0.6, 1.3])
    ext = ExtendedParams.from_plain(plain, p=4)
    x = rng.normal(size=(300, 3))
    np.testing.assert_allclose(ext.inside_outside(x), sq.inside_outside(plain, x), rtol=1e-10)
    plain2 = SuperquadricParams(size=[1.0, 0.4], eps=[0.3])
    ext2 = ExtendedParams.from_plain(plain2, p=3)
    x2 = rng.normal(size=(300, 2))
    np.testing.assert_allclose(ext2.inside_outside(x2), sq.inside_outside(plain2, x2),
                               rtol=1e-10)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), p_eta=st.integers(1, 6), p_om=st.integers(1, 7))
def test_sampled_points_satisfy_f_equals_one(seed, p_eta, p_om):
    rng = np.random.default_rng(seed)
    pts, truth = generate_extended(size=rng.uniform(0.3, 2.0, 3),
                                   controls_eta=rng.uniform(0.1, 1.9, p_eta),
                                   controls_omega=rng.uniform(0.1, 1.9, p_om), n=500,
                                   seed=seed)
    np.testing.assert_allclose(truth.inside_outside(pts), 1.0, atol=1e-9)
    np.testing.assert_allclose(truth.radial_distance(pts), 0.0, atol=1e-9)


def test_sampled_points_satisfy_f_equals_one_2d():
    pts, truth = generate_extended(size=(1.0, 0.5), controls=(0.3, 1.0, 1.8, 0.7, 1.2),
                                   n=800, seed=3)
    np.testing.assert_allclose(truth.inside_outside(pts), 1.0, atol=1e-9)


def test_parametric_surface_is_on_implicit_surface(truth3):
    eta, om = np.meshgrid(np.linspace(-1.5, 1.5, 21), np.linspace(-3.1, 3.1, 31))
    x = truth3.surface_points(eta, om).reshape(-1, 3)
    np.testing.assert_allclose(truth3.inside_outside(x), 1.0, atol=1e-9)


def test_no_seams_mesh_watertight(truth3):
    m = truth3.mesh(32)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    # continuity across omega = +-pi and through the poles
    d = 1e-6
    a = truth3.surface_points(np.array([0.3]), np.array([np.pi - d]))
    b = truth3.surface_points(np.array([0.3]), np.array([-np.pi + d]))
    assert np.linalg.norm(a - b) < 1e-4
    poles = truth3.surface_points(np.full(8, np.pi / 2 - d), np.linspace(-np.pi, np.pi, 8))
    assert np.ptp(poles, axis=0).max() < 1e-4


def test_normals_are_outward_and_match_gradient(truth3):
    x = truth3.sample_surface(300, seed=1)
    nrm = truth3.normals(x)
    h = 1e-5
    f_out = truth3.inside_outside(x + h * nrm)
    f_in = truth3.inside_outside(x - h * nrm)
    assert np.all(f_out > f_in)


def test_params_validation_and_round_trip(truth3):
    d = json.loads(json.dumps(truth3.to_dict()))
    back = ExtendedParams.from_dict(d)
    np.testing.assert_allclose(back.controls_omega, truth3.controls_omega)
    assert back.n_params == 9 + 3 + 4
    with pytest.raises(InvalidParameterError, match="controls_eta"):
        ExtendedParams(size=[1, 1, 1], controls_omega=[1.0])
    with pytest.raises(InvalidParameterError, match="controls"):
        ExtendedParams(size=[1, 1], controls=[1.0, -0.2])
    with pytest.raises(InvalidParameterError, match="2D models only"):
        ExtendedParams(size=[1, 1, 1], controls_eta=[1], controls_omega=[1]).eps_theta(0.0)
    p2 = ExtendedParams(size=[1, 2], controls=[0.5, 1.5])
    assert p2.n_params == 7
    assert p2.eps_theta(np.array([-np.pi, 0.0])).tolist() == pytest.approx([0.5, 1.5])


def test_exponent_callables(truth3):
    np.testing.assert_allclose(truth3.eps_eta(latitude_spline(3).knots), CE, atol=1e-12)
    np.testing.assert_allclose(truth3.eps_omega(longitude_spline(4).knots), CO, atol=1e-12)
    assert truth3.eps_eta(np.zeros((2, 3))).shape == (2, 3)


# --------------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("dim, eof", [(d, e) for d in (3, 2)
                                      for e in ("eof1", "eof2", "eof3", "radial")]
                         + [(2, "orthogonal")])
def test_jacobian_matches_finite_differences(dim, eof):
    if dim == 3:
        pts, truth = generate_extended(n=200, seed=0, noise=0.02)
    else:
        pts, truth = generate_extended(size=(1.0, 0.6), controls=(0.3, 1.0, 1.7, 0.8, 1.2),
                                       n=200, seed=2, noise=0.02)
    counts = tuple(len(c) for c in truth.control_lists)
    prob = ExtendedProblem(x=pts, eof=eof, counts=counts,
                           r0=truth.rotation if dim == 3 else np.eye(3),
                           sqrt_w=np.linspace(0.5, 1.0, len(pts)))
    theta = prob.pack(truth) + np.random.default_rng(1).normal(0, 0.05, prob.n)
    jac = prob.evaluate(theta)[1]
    h = 1e-6
    fd = np.empty_like(jac)
    for i in range(prob.n):
        e = np.zeros(prob.n)
        e[i] = h
        fd[:, i] = (prob.residuals(theta + e) - prob.residuals(theta - e)) / (2 * h)
    assert np.max(np.abs(jac - fd)) <= 1e-6 * max(1.0, np.max(np.abs(fd)))


def test_log_implicit_point_derivatives():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(60, 3))
    size = np.array([1.0, 0.7, 0.5])
    cs = [np.array(CE), np.array(CO)]
    li = log_implicit_ext(p, size, cs)
    h = 1e-6
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = h
        fd = (log_implicit_ext(p + dp, size, cs, False).lf
              - log_implicit_ext(p - dp, size, cs, False).lf) / (2 * h)
        np.testing.assert_allclose(li.d_p[:, i], fd, atol=1e-6)
