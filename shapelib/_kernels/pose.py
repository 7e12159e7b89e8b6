"""Pose helpers of the kernels: ``R0 exp(v)`` with its right Jacobian, the 2D rotation."""

from __future__ import annotations

import math

import numpy as np

from ._jit import inline, jit


@jit
def pose3(theta, iv, r0, rot, jr):  # type: ignore[no-untyped-def]
    """Fill ``rot = r0 @ exp(v)`` and ``jr = J_r(v)`` (3, 3), ``v = theta[iv:iv + 3]``."""
    v0, v1, v2 = theta[iv], theta[iv + 1], theta[iv + 2]
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 0] = -v2, v1, v2
    k[1, 2], k[2, 0], k[2, 1] = -v0, -v1, v0
    k2 = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += k[i, m] * k[m, j]
            k2[i, j] = s
    th2 = v0 * v0 + v1 * v1 + v2 * v2
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
        c = 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
        c = (th - math.sin(th)) / (th2 * th)
    ex = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            e = a * k[i, j] + b * k2[i, j]
            g = -b * k[i, j] + c * k2[i, j]
            if i == j:
                e += 1.0
                g += 1.0
            ex[i, j] = e
            jr[i, j] = g
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += r0[i, m] * ex[m, j]
            rot[i, j] = s


@jit
def prepare(d, theta, r0, rot, aux):  # type: ignore[no-untyped-def]
    """Rotation (and its derivative matrix) of a plain ``theta``; returns the EOF3 size factor.

    3D: ``aux`` gets the right Jacobian of ``exp``; 2D: ``d rot / d phi``.
    """
    if d == 3:
        pose3(theta, 5, r0, rot, aux)
        return math.exp((theta[0] + theta[1] + theta[2]) / 4.0)
    rot2(theta[3], rot, aux)
    return math.exp((theta[0] + theta[1]) / 4.0)


@inline
def rot2(phi, rot, drot):  # type: ignore[no-untyped-def]
    """Fill the 2D rotation by ``phi`` and its derivative (2, 2)."""
    c, s = math.cos(phi), math.sin(phi)
    rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1] = c, -s, s, c
    drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1] = -s, -c, c, -s


@inline
def unroll3(m):  # type: ignore[no-untyped-def]
    """The nine entries of a (3, 3) matrix as scalars (row-major), for the point loops."""
    return (m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2])
