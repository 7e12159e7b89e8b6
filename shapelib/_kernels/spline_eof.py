"""Residuals and Jacobian columns of the extended (spline-exponent) EOFs, 3D and 2D.

The mathematics of :meth:`shapelib.fit_extended.ExtendedProblem.evaluate_numpy` (through
:func:`shapelib.extended.log_implicit_ext` and :mod:`shapelib.spline`), one pass over the
points; the tests check the two against each other.  Parameter vectors: 3D ``[ln a (3),
c_eta (pe), c_omega (po), v (3), t (3)]`` with rotation ``r0 @ exp(v)``; 2D ``[ln a (2),
c (p), phi, t (2)]``.  EOF codes are those of :data:`.eof_columns.EOF_CODES`.

A spline is passed as its map ``smap`` (p, p) from control values to knot second derivatives
(:attr:`shapelib.spline.AngleSpline.curvature_map`); ``p`` is its number of rows.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import TINY, inline, jit
from .eof_columns import _outer
from .pose import pose3, rot2, unroll3
from .vecmath import logaddexp_libm

_PI = math.pi


@inline
def locate(t, p, periodic):  # type: ignore[no-untyped-def]
    """Interval ``(i0, i1)``, local coordinates ``(tau, 1 - tau)`` and spacing ``h`` of angle
    ``t`` on a periodic spline over [-pi, pi) or a clamped one over [-pi/2, pi/2] (p >= 2)."""
    if periodic:
        h = 2.0 * _PI / p
        v = t + _PI
        v -= 2.0 * _PI * math.floor(v / (2.0 * _PI))  # np.mod into [0, 2 pi)
        u = v / h
        i0 = min(int(math.floor(u)), p - 1)
        i1 = 0 if i0 + 1 == p else i0 + 1
    else:
        h = _PI / (p - 1)
        u = min(max(t + 0.5 * _PI, 0.0), _PI) / h
        i0 = min(int(math.floor(u)), p - 2)
        i1 = i0 + 1
    tau = u - i0
    return i0, i1, tau, 1.0 - tau, h


@inline
def spline_value(t, c, m, periodic, floor):  # type: ignore[no-untyped-def]
    """Exponent ``e = positive(s(t))``, ``de/dt``, ``de/ds`` and the interval of ``t``.

    ``m`` (p,) are the knot second derivatives.  Returns ``(e, e_t, de_ds, i0, i1, tau, om,
    h)``; ``p == 1`` is the constant ``c[0]``.
    """
    p = c.shape[0]
    if p == 1:
        s, ds, i0, i1, tau, om, h = c[0], 0.0, 0, 0, 0.0, 1.0, 1.0
    else:
        i0, i1, tau, om, h = locate(t, p, periodic)
        c0, c1, m0, m1 = c[i0], c[i1], m[i0], m[i1]
        s = om * c0 + tau * c1 + (h * h / 6.0) * ((om * om * om - om) * m0
                                                   + (tau * tau * tau - tau) * m1)
        ds = (c1 - c0) / h + (h / 6.0) * ((1.0 - 3.0 * om * om) * m0
                                          + (3.0 * tau * tau - 1.0) * m1)
    if s < floor:  # shapelib.spline.positive: the C1 map keeping the exponent > 0
        e = floor * math.exp((s - floor) / floor)
        de_ds = e / floor
    else:
        e = s
        de_ds = 1.0
    return e, de_ds * ds, de_ds, i0, i1, tau, om, h


@inline
def basis_into(out, col, smap, i0, i1, tau, om, h, scale, m):  # type: ignore[no-untyped-def]
    """``out[col + k, m] = scale * B_k(t)`` for the p basis functions at one angle."""
    p = smap.shape[0]
    if p == 1:
        out[col, m] = scale
        return
    z0 = (h * h / 6.0) * (om * om * om - om)
    z1 = (h * h / 6.0) * (tau * tau * tau - tau)
    for k in range(p):
        out[col + k, m] = scale * (z0 * smap[i0, k] + z1 * smap[i1, k])
    out[col + i0, m] += scale * om
    out[col + i1, m] += scale * tau


@jit
def knot_curvatures(smap, c, m):  # type: ignore[no-untyped-def]
    """``m = smap @ c``: the knot second derivatives of a spline."""
    p = c.shape[0]
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += smap[i, j] * c[j]
        m[i] = acc


@inline
def _safe(v):  # type: ignore[no-untyped-def]
    """``v`` pushed away from 0 to +-TINY, keeping its sign (``shapelib.extended._safe``)."""
    if abs(v) < TINY:
        return -TINY if v < 0 else TINY
    return v


@inline
def _eof_mix(code, e):  # type: ignore[no-untyped-def]
    """``(zf, rad, lin)`` of :func:`.eof_columns._outer` for an exponent ``e``."""
    zf = 1.0 if code == 0 else (-0.5 * e if code == 3 else e)
    rad = 1.0 if code == 3 else 0.0
    lin = 1.0 if code == 1 or code == 2 else 0.0
    return zf, rad, lin


@jit
def _ext3(xt, theta, r0, code, sme, smo, want, floor, r, jc):  # type: ignore[no-untyped-def]
    """Unweighted residuals (N,) and Jacobian columns (n, N) of a 3D extended model."""
    n_pts = xt.shape[1]
    pe = sme.shape[0]
    po = smo.shape[0]
    n = theta.shape[0]
    iv = 3 + pe + po
    ce = theta[3:3 + pe]
    co = theta[3 + pe:iv]
    me = np.empty(pe)
    mo = np.empty(po)
    knot_curvatures(sme, ce, me)
    knot_curvatures(smo, co, mo)
    rot = np.zeros((3, 3))
    jr = np.zeros((3, 3))
    pose3(theta, iv, r0, rot, jr)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = unroll3(rot)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = unroll3(jr)
    l0, l1, l2 = theta[0], theta[1], theta[2]
    a0, a1, a2 = math.exp(l0), math.exp(l1), math.exp(l2)
    t0, t1, t2 = theta[n - 3], theta[n - 2], theta[n - 1]
    s = math.exp((l0 + l1 + l2) / 4.0) if code == 2 else 1.0
    qs = 0.25 * s if code == 2 else 0.0  # EOF3's d r / d ln a_i term, per unit residual
    for i in range(n_pts):
        y0 = xt[0, i] - t0
        y1 = xt[1, i] - t1
        y2 = xt[2, i] - t2
        p0 = y0 * r00 + y1 * r10 + y2 * r20
        p1 = y0 * r01 + y1 * r11 + y2 * r21
        p2 = y0 * r02 + y1 * r12 + y2 * r22
        s0, s1, s2 = _safe(p0), _safe(p1), _safe(p2)
        u0, u1, u2 = s0 / a0, s1 / a1, s2 / a2
        rho2 = u0 * u0 + u1 * u1
        rho = math.sqrt(rho2)
        f, f_t, f_s, ei0, ei1, etau, eom, eh = spline_value(
            math.atan2(u2, rho), ce, me, False, floor)
        g, g_t, g_s, oi0, oi1, otau, oom, oh = spline_value(
            math.atan2(u1, u0), co, mo, True, floor)
        lx = 2.0 * math.log(abs(u0)) / g
        ly = 2.0 * math.log(abs(u1)) / g
        lz = 2.0 * math.log(abs(u2)) / f
        lxy, sx = logaddexp_libm(lx, ly)
        lt = lxy * (g / f)
        lf, qt = logaddexp_libm(lt, lz)
        zf, rad, lin = _eof_mix(code, f)
        rp = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        val, res, outer, add_e = _outer(zf, rad, lin, f, lf, rp)
        r[i] = res * s
        if not want:
            continue
        sy = 1.0 - sx
        qz = 1.0 - qt
        k = 2.0 / f
        l_f = -(qt * lt + qz * lz) / f
        l_g = (qt / f) * (lxy - (sx * lx + sy * ly))
        r2 = rho2 + u2 * u2
        xy = u0 * u1 / rho2
        zr = u2 / (rho * r2)
        # d e / d log|u_j| (e = f(eta)) and d log F / d log|u_j| through the angles
        de0 = f_t * (-zr * u0 * u0)
        de1 = f_t * (-zr * u1 * u1)
        de2 = f_t * (u2 * rho / r2)
        lgt = l_g * g_t
        dt0 = k * qt * sx + l_f * de0 - lgt * xy
        dt1 = k * qt * sy + l_f * de1 + lgt * xy
        dt2 = k * qz + l_f * de2
        # d r = s (outer d lf + add_e d e): sizes, object point, controls
        w0 = s * (outer * dt0 + add_e * de0)
        w1 = s * (outer * dt1 + add_e * de1)
        w2 = s * (outer * dt2 + add_e * de2)
        q = qs * res
        jc[0, i] = q - w0
        jc[1, i] = q - w1
        jc[2, i] = q - w2
        basis_into(jc, 3, sme, ei0, ei1, etau, eom, eh, s * (outer * l_f + add_e) * f_s, i)
        basis_into(jc, 3 + pe, smo, oi0, oi1, otau, oom, oh, s * outer * l_g * g_s, i)
        wr = rad * (1.0 - val) / max(rp, 1e-300)  # radial: the distance's own d|p|/dp
        g0 = w0 / s0 + p0 * wr
        g1 = w1 / s1 + p1 * wr
        g2 = w2 / s2 + p2 * wr
        c0 = g1 * p2 - g2 * p1
        c1 = g2 * p0 - g0 * p2
        c2 = g0 * p1 - g1 * p0
        jc[iv, i] = c0 * j00 + c1 * j10 + c2 * j20
        jc[iv + 1, i] = c0 * j01 + c1 * j11 + c2 * j21
        jc[iv + 2, i] = c0 * j02 + c1 * j12 + c2 * j22
        jc[n - 3, i] = -(g0 * r00 + g1 * r01 + g2 * r02)
        jc[n - 2, i] = -(g0 * r10 + g1 * r11 + g2 * r12)
        jc[n - 1, i] = -(g0 * r20 + g1 * r21 + g2 * r22)


@inline
def spline_frame2(theta, smap):  # type: ignore[no-untyped-def]
    """A 2D extended model's ``(p, n, c, m, rot, drot)``: control count, parameter count,
    control values, knot curvatures, rotation and its derivative (theta 2D layout)."""
    p = smap.shape[0]
    n = theta.shape[0]
    c = theta[2:2 + p]
    m = np.empty(p)
    knot_curvatures(smap, c, m)
    rot = np.zeros((2, 2))
    drot = np.zeros((2, 2))
    rot2(theta[2 + p], rot, drot)
    return p, n, c, m, rot, drot


@jit
def _ext2(xt, theta, code, smap, want, floor, r, jc):  # type: ignore[no-untyped-def]
    """:func:`_ext3` in 2D (one periodic spline over the polar angle)."""
    n_pts = xt.shape[1]
    p, n, c, m, rot, drot = spline_frame2(theta, smap)
    r00, r01, r10, r11 = rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1]
    d00, d01, d10, d11 = drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1]
    l0, l1 = theta[0], theta[1]
    a0, a1 = math.exp(l0), math.exp(l1)
    t0, t1 = theta[n - 2], theta[n - 1]
    s = math.exp((l0 + l1) / 4.0) if code == 2 else 1.0
    qs = 0.25 * s if code == 2 else 0.0
    for i in range(n_pts):
        y0 = xt[0, i] - t0
        y1 = xt[1, i] - t1
        p0 = y0 * r00 + y1 * r10
        p1 = y0 * r01 + y1 * r11
        s0, s1 = _safe(p0), _safe(p1)
        u0, u1 = s0 / a0, s1 / a1
        e, e_t, e_s, i0, i1, tau, om, h = spline_value(math.atan2(u1, u0), c, m, True, floor)
        lx = 2.0 * math.log(abs(u0)) / e
        ly = 2.0 * math.log(abs(u1)) / e
        lf, sx = logaddexp_libm(lx, ly)
        zf, rad, lin = _eof_mix(code, e)
        rp = math.sqrt(p0 * p0 + p1 * p1)
        val, res, outer, add_e = _outer(zf, rad, lin, e, lf, rp)
        r[i] = res * s
        if not want:
            continue
        sy = 1.0 - sx
        l_e = -(sx * lx + sy * ly) / e
        xy = u0 * u1 / (u0 * u0 + u1 * u1)
        de0 = -e_t * xy
        de1 = e_t * xy
        dt0 = (2.0 / e) * sx + l_e * de0
        dt1 = (2.0 / e) * sy + l_e * de1
        w0 = s * (outer * dt0 + add_e * de0)
        w1 = s * (outer * dt1 + add_e * de1)
        q = qs * res
        jc[0, i] = q - w0
        jc[1, i] = q - w1
        basis_into(jc, 2, smap, i0, i1, tau, om, h, s * (outer * l_e + add_e) * e_s, i)
        wr = rad * (1.0 - val) / max(rp, 1e-300)
        g0 = w0 / s0 + p0 * wr
        g1 = w1 / s1 + p1 * wr
        jc[2 + p, i] = (y0 * d00 + y1 * d10) * g0 + (y0 * d01 + y1 * d11) * g1
        jc[n - 2, i] = -(g0 * r00 + g1 * r01)
        jc[n - 1, i] = -(g0 * r10 + g1 * r11)
