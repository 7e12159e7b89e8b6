"""Tests of :mod:`shapelib.rotation`: SO(3) exp/log, the right Jacobian, random rotations."""

from __future__ import annotations

import numpy as np
import pytest

from shapelib.rotation import (
    angle2d,
    d_rot2d,
    exp_so3,
    log_so3,
    proper,
    random_rotation,
    right_jacobian_so3,
    rot2d,
    skew,
)


def _random_vectors(seed: int, n: int, max_norm: float) -> np.ndarray:
    """``n`` rotation vectors with uniformly random directions and norms in (0, max_norm)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(0.0, max_norm, (n, 1))


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation about a unit axis, written out independently of Rodrigues' formula:
    the component along the axis is kept and the orthogonal plane is turned by ``angle``."""
    axis = axis / np.linalg.norm(axis)
    # an orthonormal frame (u, w, axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    frame = np.column_stack([u, w, axis])
    c, s = np.cos(angle), np.sin(angle)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return frame @ rz @ frame.T


def test_skew_is_the_cross_product() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        v, w = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), atol=1e-14)


def test_exp_matches_axis_angle_construction() -> None:
    for v in _random_vectors(1, 50, 3.1):
        th = np.linalg.norm(v)
        np.testing.assert_allclose(exp_so3(v), _axis_angle_matrix(v, th), atol=1e-12)


def test_exp_is_a_proper_rotation() -> None:
    for v in _random_vectors(2, 50, 10.0):
        r = exp_so3(v)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("max_norm", [1e-9, 1e-4, 1.0, 3.0, np.pi - 1e-3])
def test_log_exp_round_trip(max_norm: float) -> None:
    for v in _random_vectors(3, 40, max_norm):
        np.testing.assert_allclose(log_so3(exp_so3(v)), v, atol=1e-9, rtol=1e-9)


def test_exp_log_round_trip_on_random_matrices() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        r = random_rotation(rng, 3)
        v = log_so3(r)
        assert np.linalg.norm(v) <= np.pi + 1e-12
        np.testing.assert_allclose(exp_so3(v), r, atol=1e-10)


def test_log_near_pi_gives_the_same_rotation() -> None:
    # at |v| ~ pi the vector is only defined up to sign; the rotation must still round-trip
    for v in _random_vectors(5, 20, 1.0):
        v = v / np.linalg.norm(v) * (np.pi - 1e-9)
        w = log_so3(exp_so3(v))
        assert np.linalg.norm(w) == pytest.approx(np.pi, abs=1e-6)
        np.testing.assert_allclose(exp_so3(w), exp_so3(v), atol=1e-7)
    w = log_so3(np.diag([1.0, -1.0, -1.0]))  # exactly pi about x
    np.testing.assert_allclose(np.abs(w), [np.pi, 0.0, 0.0], atol=1e-12)


def test_log_of_identity_is_zero() -> None:
    np.testing.assert_allclose(log_so3(np.eye(3)), np.zeros(3), atol=1e-15)


@pytest.mark.parametrize("max_norm", [1e-7, 0.5, 2.0, 3.0])
def test_right_jacobian_matches_finite_differences(max_norm: float) -> None:
    # exp(v + h e_i) ~= exp(v) exp(h J_r e_i)  =>  J_r e_i ~= log(exp(v)^T exp(v + h e_i)) / h
    h = 1e-6
    for v in _random_vectors(6, 15, max_norm):
        r = exp_so3(v)
        fd = np.empty((3, 3))
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            fd[:, i] = (log_so3(r.T @ exp_so3(v + e)) - log_so3(r.T @ exp_so3(v - e))) / (2 * h)
        np.testing.assert_allclose(right_jacobian_so3(v), fd, atol=1e-7)


def test_right_jacobian_at_zero_is_identity() -> None:
    np.testing.assert_allclose(right_jacobian_so3(np.zeros(3)), np.eye(3), atol=1e-15)


@pytest.mark.parametrize("dim", [2, 3])
def test_random_rotation_is_proper(dim: int) -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        r = random_rotation(rng, dim)
        assert r.shape == (dim, dim)
        np.testing.assert_allclose(r.T @ r, np.eye(dim), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_random_rotation_is_uniform(dim: int) -> None:
    # Haar measure: E[R] = 0, and E[R_ij^2] = 1/dim for every entry
    rng = np.random.default_rng(8)
    n = 4000
    rs = np.array([random_rotation(rng, dim) for _ in range(n)])
    se = 4.0 / np.sqrt(n)  # every entry has variance <= 1 / dim <= 1/2
    np.testing.assert_allclose(rs.mean(axis=0), 0.0, atol=se)
    np.testing.assert_allclose((rs**2).mean(axis=0), 1.0 / dim, atol=se)


def test_random_rotation_is_seeded() -> None:
    a = random_rotation(np.random.default_rng(9), 3)
    b = random_rotation(np.random.default_rng(9), 3)
    np.testing.assert_array_equal(a, b)


def test_rot2d_angle_round_trip_and_derivative() -> None:
    rng = np.random.default_rng(10)
    h = 1e-6
    for phi in rng.uniform(-np.pi + 1e-6, np.pi, 30):
        r = rot2d(phi)
        np.testing.assert_allclose(r @ [1.0, 0.0], [np.cos(phi), np.sin(phi)], atol=1e-15)
        assert angle2d(r) == pytest.approx(phi, abs=1e-12)
        fd = (rot2d(phi + h) - rot2d(phi - h)) / (2 * h)
        np.testing.assert_allclose(d_rot2d(phi), fd, atol=1e-8)


def test_proper_returns_nearest_rotation() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        r = random_rotation(rng, 3)
        noisy = r + 1e-3 * rng.normal(size=(3, 3))
        out = proper(noisy)
        np.testing.assert_allclose(out.T @ out, np.eye(3), atol=1e-12)
        assert np.linalg.det(out) == pytest.approx(1.0)
        assert np.abs(out - r).max() < 1e-2
        # a reflection is turned into a proper rotation
        refl = r @ np.diag([1.0, 1.0, -1.0])
        assert np.linalg.det(proper(refl)) == pytest.approx(1.0)
