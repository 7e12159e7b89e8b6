"""Tests of :mod:`shapelib.eof`: residuals, analytic Jacobians, EOF relations."""

from __future__ import annotations

import numpy as np
import pytest

from shapelib import superquadric as sq
from shapelib.eof import EOF_NAMES, Problem, check_eof, eof_value, n_params
from shapelib.errors import InvalidParameterError, ShapelibError
from shapelib.params import SuperquadricParams
from shapelib.rotation import exp_so3, random_rotation


def _random_vector(rng: np.random.Generator, max_norm: float) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d) * rng.uniform(0.5, max_norm)


def _random_problem(dim: int, eof: str, seed: int, weighted: bool
                    ) -> tuple[Problem, np.ndarray]:
    """A problem on points around a random shape, and a random parameter vector near it.

    3D: the reference rotation ``r0`` is a random rotation and ``v`` has norm up to 3, so the
    Jacobian is checked far from ``R0 = I, v = 0``.
    """
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.3, 1.5, dim)
    eps = rng.uniform(0.3, 1.7, 2 if dim == 3 else 1)
    t = rng.normal(0.0, 1.0, dim)
    if dim == 3:
        r0 = random_rotation(rng, 3)
        v = _random_vector(rng, 3.0)
        rot = r0 @ exp_so3(v)
        theta = np.concatenate([np.log(size), eps, v, t])
    else:
        r0 = np.eye(3)
        phi = rng.uniform(-3.0, 3.0)
        rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        theta = np.concatenate([np.log(size), eps, [phi], t])
    truth = SuperquadricParams(size=size, eps=eps, rotation=rot, translation=t)
    # points around the surface (factor 0.7..1.3 along the ray), away from the symmetry planes
    # where F is only once differentiable
    n = 600
    if dim == 3:
        ang = (rng.uniform(-1.4, 1.4, n), rng.uniform(-np.pi, np.pi, n))
    else:
        ang = (rng.uniform(-np.pi, np.pi, n),)
    obj = sq.to_object(truth, sq.surface_points(truth, *ang)) * rng.uniform(0.7, 1.3, (n, 1))
    obj = obj[np.all(np.abs(obj) > 0.05 * size, axis=1)][:200]
    x = sq.to_world(truth, obj)
    sqrt_w = np.sqrt(rng.uniform(0.0, 1.0, len(x))) if weighted else None
    # perturb theta so that the derivatives are not taken exactly at the points' shape
    theta = theta + rng.normal(0.0, 0.02, theta.size)
    return Problem(x=x, eof=eof, r0=r0, sqrt_w=sqrt_w), theta


def _central_differences(prob: Problem, theta: np.ndarray, h: float = 1e-6) -> np.ndarray:
    jac = np.empty((len(prob.x), theta.size))
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = h
        jac[:, k] = (prob.residuals(theta + e) - prob.residuals(theta - e)) / (2 * h)
    return jac


@pytest.mark.parametrize("weighted", [False, True], ids=["unweighted", "weighted"])
@pytest.mark.parametrize("eof", EOF_NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_jacobian_matches_finite_differences(dim: int, eof: str, weighted: bool) -> None:
    for seed in range(4):
        prob, theta = _random_problem(dim, eof, seed=100 * dim + seed, weighted=weighted)
        jac = prob.jacobian(theta)
        fd = _central_differences(prob, theta)
        assert jac.shape == (len(prob.x), n_params(dim))
        scale = np.maximum(np.abs(fd).max(axis=0), 1.0)  # per-parameter magnitude
        err = np.abs(jac - fd).max(axis=0) / scale
        assert err.max() < 1e-5, (seed, err)
        r, j2 = prob.evaluate(theta)
        np.testing.assert_array_equal(r, prob.residuals(theta))
        np.testing.assert_array_equal(j2, jac)


@pytest.mark.parametrize("dim", [2, 3])
def test_pack_unpack_round_trip(dim: int) -> None:
    prob, theta = _random_problem(dim, "eof2", seed=7, weighted=False)
    p = prob.unpack(theta)
    np.testing.assert_allclose(prob.pack(p), theta, atol=1e-10)
    assert prob.n == theta.size == n_params(dim)


def _independent_residuals(params: SuperquadricParams, x: np.ndarray, eof: str) -> np.ndarray:
    """Residuals written out from the table in the module docstring, via ``inside_outside``."""
    f = sq.inside_outside(params, x)
    e = params.eps[0]
    if eof == "eof1":
        return 1.0 - f
    if eof == "eof2":
        return 1.0 - f**e
    if eof == "eof3":
        return np.prod(params.size) ** 0.25 * (1.0 - f**e)
    rho = np.linalg.norm(sq.to_object(params, x), axis=1)
    return rho * (1.0 - f ** (-e / 2))


@pytest.mark.parametrize("eof", EOF_NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_eof_value_matches_its_definition(dim: int, eof: str) -> None:
    prob, theta = _random_problem(dim, eof, seed=11, weighted=False)
    params = prob.unpack(theta)
    w = np.random.default_rng(12).uniform(0.0, 1.0, len(prob.x))
    r = _independent_residuals(params, prob.x, eof)
    assert eof_value(params, prob.x, eof) == pytest.approx(float(r @ r), rel=1e-9)
    assert eof_value(params, prob.x, eof, weights=w) == pytest.approx(float(w @ r**2), rel=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_eof3_is_sqrt_volume_factor_times_eof2(dim: int) -> None:
    for seed in range(5):
        prob, theta = _random_problem(dim, "eof2", seed=20 + seed, weighted=False)
        params = prob.unpack(theta)
        e2 = eof_value(params, prob.x, "eof2")
        e3 = eof_value(params, prob.x, "eof3")
        assert e3 == pytest.approx(np.sqrt(np.prod(params.size)) * e2, rel=1e-12)


def test_radial_distance_is_the_true_distance_for_a_sphere() -> None:
    rng = np.random.default_rng(30)
    c = np.array([0.3, -1.0, 2.0])
    rad = 1.7
    p = SuperquadricParams(size=[rad] * 3, eps=(1.0, 1.0), rotation=random_rotation(rng, 3),
                           translation=c)
    x = c + rng.normal(size=(500, 3)) * rng.uniform(0.1, 3.0, (500, 1))
    true = np.linalg.norm(x - c, axis=1) - rad
    np.testing.assert_allclose(sq.radial_distance(p, x), true, atol=1e-12)
    assert eof_value(p, x, "radial") == pytest.approx(float(true @ true), rel=1e-10)
    # 2D: a circle
    p2 = SuperquadricParams(size=[rad, rad], eps=[1.0], translation=c[:2])
    x2 = x[:, :2]
    np.testing.assert_allclose(sq.radial_distance(p2, x2),
                               np.linalg.norm(x2 - c[:2], axis=1) - rad, atol=1e-12)


def test_eof_is_zero_on_exact_surface_points() -> None:
    rng = np.random.default_rng(31)
    p = SuperquadricParams(size=(1.0, 0.6, 0.4), eps=(0.5, 1.5),
                           rotation=random_rotation(rng, 3), translation=(1.0, 2.0, 3.0))
    x = sq.surface_points(p, rng.uniform(-1.5, 1.5, 300), rng.uniform(-np.pi, np.pi, 300))
    for name in EOF_NAMES:
        assert eof_value(p, x, name) < 1e-18


def test_check_eof_accepts_any_case() -> None:
    for name in EOF_NAMES:
        assert check_eof(name.upper()) == name


@pytest.mark.parametrize("bad", ["eof4", "", "chamfer", None, 3])
def test_check_eof_rejects_unknown_names(bad) -> None:
    with pytest.raises(InvalidParameterError) as info:
        check_eof(bad)
    msg = str(info.value)
    assert isinstance(info.value, ShapelibError)
    assert "\n" not in msg and msg.startswith("eof must be one of")
    assert all(name in msg for name in EOF_NAMES) and repr(bad) in msg
    with pytest.raises(InvalidParameterError):
        eof_value(SuperquadricParams(size=(1.0, 1.0), eps=(1.0,)), np.ones((3, 2)), bad)
