"""Rotations: rotation vectors (3D), angles (2D), their derivatives and random draws.

A rotation vector ``v`` encodes the rotation by ``|v|`` radians about ``v / |v|``; it has no
gimbal lock, and least-squares fits parameterise a rotation as ``R0 @ exp(v)`` around a fixed
reference ``R0`` so that ``v`` stays small.
"""

from __future__ import annotations

import math

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]x`` of a (3,) vector, shape (3, 3)."""
    x, y, z = (float(c) for c in v)
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2], out[1, 0] = -z, y, z
    out[1, 2], out[2, 0], out[2, 1] = -x, -y, x
    return out


def exp_so3(v: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of rotation vector ``v`` (3,) (Rodrigues' formula)."""
    k = skew(v)
    k2 = k @ k
    th2 = -0.5 * float(np.trace(k2))  # |v|^2
    if th2 < 1e-16:
        return np.eye(3) + k + 0.5 * k2
    th = math.sqrt(th2)
    return np.eye(3) + (math.sin(th) / th) * k + ((1.0 - math.cos(th)) / th2) * k2


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) with norm in [0, pi] of a rotation matrix ``r`` (3, 3)."""
    r = np.asarray(r, dtype=float)
    # on Python floats (called for every start of a fit; numpy's scalar calls cost
    # microseconds each): the same operations in the same order as trace / clip
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r.tolist()
    cos = min(max((r00 + r11 + r22 - 1.0) / 2.0, -1.0), 1.0)
    th = float(np.arccos(cos))
    w = np.array([r21 - r12, r02 - r20, r10 - r01])
    if th < 1e-8:
        return 0.5 * w
    if np.pi - th < 1e-6:
        # near pi: axis from the symmetric part
        m = (r + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(m)))
        axis = m[:, i] / np.sqrt(max(m[i, i], 1e-300))
        if np.dot(axis, w) < 0:
            axis = -axis
        return axis * th
    return w * (th / (2.0 * np.sin(th)))


def right_jacobian_so3(v: np.ndarray) -> np.ndarray:
    """Right Jacobian (3, 3) of SO(3): ``exp(v + dv) ~= exp(v) exp(J_r(v) dv)``."""
    k = skew(v)
    k2 = k @ k
    th2 = -0.5 * float(np.trace(k2))
    if th2 < 1e-12:
        return np.eye(3) - 0.5 * k + k2 / 6.0
    th = math.sqrt(th2)
    return np.eye(3) - ((1 - math.cos(th)) / th2) * k + ((th - math.sin(th)) / (th2 * th)) * k2


def rot2d(phi: float) -> np.ndarray:
    """2D rotation matrix (2, 2) by ``phi`` radians (counter-clockwise)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def d_rot2d(phi: float) -> np.ndarray:
    """Derivative (2, 2) of :func:`rot2d` with respect to ``phi``."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[-s, -c], [c, -s]])


def angle2d(r: np.ndarray) -> float:
    """Angle in (-pi, pi] of a 2D rotation matrix."""
    return float(np.arctan2(r[1, 0], r[0, 0]))


def random_rotation(rng: np.random.Generator, dim: int) -> np.ndarray:
    """A uniformly random proper rotation matrix (dim, dim), dim in (2, 3)."""
    if dim == 2:
        return rot2d(rng.uniform(-np.pi, np.pi))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def proper(r: np.ndarray) -> np.ndarray:
    """Nearest proper rotation to ``r`` (orthonormalised by SVD, det = +1)."""
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, -1] *= d
    return u @ vt


def proper_batch(r: np.ndarray) -> np.ndarray:
    """:func:`proper` of a stack of matrices (K, d, d) in one call each of svd, det and
    matmul (the same LAPACK routine per matrix, so each result equals :func:`proper`'s)."""
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=float))
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, -1] *= d[..., None]
    return u @ vt


def exp_so3_batch(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations and right Jacobians of K rotation vectors at once.

    Parameters
    ----------
    v : (K, 3) float

    Returns
    -------
    rot : (K, 3, 3) float
        ``exp_so3(v[k])``.
    jr : (K, 3, 3) float
        ``right_jacobian_so3(v[k])``.
    """
    v = np.asarray(v, dtype=float)
    kk = len(v)
    k = np.zeros((kk, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 0] = -v[:, 2], v[:, 1], v[:, 2]
    k[:, 1, 2], k[:, 2, 0], k[:, 2, 1] = -v[:, 0], -v[:, 1], v[:, 0]
    k2 = k @ k
    th2 = np.einsum("ki,ki->k", v, v)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / safe**3)
    eye = np.eye(3)
    rot = eye + a[:, None, None] * k + b[:, None, None] * k2
    jr = eye - b[:, None, None] * k + c[:, None, None] * k2
    return rot, jr
