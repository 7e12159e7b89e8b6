"""Orthogonal (foot-point) distances to a plain superquadric and their Jacobian, in 3D."""

from __future__ import annotations

import math

import numpy as np

from ._jit import TINY, inline, jit
from .pose import pose3, unroll3
from .vecmath import logaddexp_libm


@inline
def _lf3(a0, a1, a2, l0, l1, l2, k1, k2, ratio):  # type: ignore[no-untyped-def]
    """``log F`` at a first-octant object point and ``a_i d log F / d a_i`` (i = 0, 1, 2)."""
    lx = k2 * (math.log(a0) - l0)
    ly = k2 * (math.log(a1) - l1)
    lz = k1 * (math.log(a2) - l2)
    la_xy, sx = logaddexp_libm(lx, ly)
    lt = la_xy * ratio
    lf, qt = logaddexp_libm(lt, lz)
    return lf, k1 * qt * sx, k1 * qt * (1.0 - sx), k1 * (1.0 - qt), lx, ly, lz, la_xy, lt


@jit
def orthogonal3(xt, sw, theta, r0, want, r_out, j_out):  # type: ignore[no-untyped-def]
    """Signed orthogonal distances (N,) and, when ``want``, their Jacobian (11, N), in 3D.

    The mathematics of :func:`shapelib.orthogonal.evaluate_numpy` (foot point: radial
    projection, one tangent-plane step, one Newton step; keep the two in step).
    """
    n_pts = xt.shape[1]
    rot = np.zeros((3, 3))
    jr = np.zeros((3, 3))
    pose3(theta, 5, r0, rot, jr)
    t0, t1, t2 = theta[8], theta[9], theta[10]
    l0, l1, l2 = theta[0], theta[1], theta[2]
    e1 = theta[3]
    e2 = theta[4]
    k1 = 2.0 / e1
    k2 = 2.0 / e2
    ratio = e2 / e1
    inv_e1 = 1.0 / e1
    weighted = sw.shape[0] > 0
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = unroll3(rot)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = unroll3(jr)
    x0 = xt[0]
    x1 = xt[1]
    x2 = xt[2]
    for i in range(n_pts):
        y0 = x0[i] - t0
        y1 = x1[i] - t1
        y2 = x2[i] - t2
        p0 = y0 * r00 + y1 * r10 + y2 * r20
        p1 = y0 * r01 + y1 * r11 + y2 * r21
        p2 = y0 * r02 + y1 * r12 + y2 * r22
        a0 = max(abs(p0), TINY)
        a1 = max(abs(p1), TINY)
        a2 = max(abs(p2), TINY)
        lf = _lf3(a0, a1, a2, l0, l1, l2, k1, k2, ratio)[0]
        h = math.exp(-0.5 * e1 * lf)
        q0 = max(a0 * h, 1e-12)
        q1 = max(a1 * h, 1e-12)
        q2 = max(a2 * h, 1e-12)
        # tangent-plane step: move within the plane normal to the gradient at q towards a
        d0, d1, d2 = _lf3(q0, q1, q2, l0, l1, l2, k1, k2, ratio)[1:4]
        g0, g1, g2 = d0 / q0, d1 / q1, d2 / q2
        dq0, dq1, dq2 = a0 - q0, a1 - q1, a2 - q2
        c = (dq0 * g0 + dq1 * g1 + dq2 * g2) / (g0 * g0 + g1 * g1 + g2 * g2)
        q0 = max(q0 + dq0 - c * g0, 1e-12)
        q1 = max(q1 + dq1 - c * g1, 1e-12)
        q2 = max(q2 + dq2 - c * g2, 1e-12)
        # Newton step on log F = 0 along the gradient
        lf, d0, d1, d2 = _lf3(q0, q1, q2, l0, l1, l2, k1, k2, ratio)[:4]
        g0, g1, g2 = d0 / q0, d1 / q1, d2 / q2
        c = lf / (g0 * g0 + g1 * g1 + g2 * g2)
        q0 = max(q0 - c * g0, 1e-12)
        q1 = max(q1 - c * g1, 1e-12)
        q2 = max(q2 - c * g2, 1e-12)
        lf, d0, d1, d2, lx, ly, lz, la_xy, lt = _lf3(q0, q1, q2, l0, l1, l2, k1, k2, ratio)
        g0, g1, g2 = d0 / q0, d1 / q1, d2 / q2
        gn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        res = ((a0 - q0) * g0 + (a1 - q1) * g1 + (a2 - q2) * g2) / gn
        w = sw[i] if weighted else 1.0
        r_out[i] = res * w
        if want:
            # back to the signed object frame: q -> s q, gradient -> s g (log F is even)
            s0 = -1.0 if p0 < 0 else 1.0
            s1 = -1.0 if p1 < 0 else 1.0
            s2 = -1.0 if p2 < 0 else 1.0
            u0, u1, u2 = s0 * q0, s1 * q1, s2 * q2
            v0, v1, v2 = s0 * g0, s1 * g1, s2 * g2
            sx = d0 / (d0 + d1) if d0 + d1 > 0 else 0.5
            qt = (d0 + d1) / k1
            qz = 1.0 - qt
            de0 = -(qt * lt + qz * lz) * inv_e1
            de1 = (qt * inv_e1) * (la_xy - (sx * lx + (1.0 - sx) * ly))
            f = w / gn
            c0 = v1 * u2 - v2 * u1
            c1 = v2 * u0 - v0 * u2
            c2 = v0 * u1 - v1 * u0
            j_out[0, i] = -d0 * f
            j_out[1, i] = -d1 * f
            j_out[2, i] = -d2 * f
            j_out[3, i] = de0 * f
            j_out[4, i] = de1 * f
            j_out[5, i] = (c0 * j00 + c1 * j10 + c2 * j20) * f
            j_out[6, i] = (c0 * j01 + c1 * j11 + c2 * j21) * f
            j_out[7, i] = (c0 * j02 + c1 * j12 + c2 * j22) * f
            j_out[8, i] = -(v0 * r00 + v1 * r01 + v2 * r02) * f
            j_out[9, i] = -(v0 * r10 + v1 * r11 + v2 * r12) * f
            j_out[10, i] = -(v0 * r20 + v1 * r21 + v2 * r22) * f
