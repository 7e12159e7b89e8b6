"""Orthogonal distances to a 2D extended superellipse and their Jacobian (compiled).

The mathematics of :func:`shapelib.contour.orthogonal_residuals` with the pose derivatives of
:meth:`shapelib.fit_extended.ExtendedProblem.evaluate_numpy`: the nearest of ``grid`` curve
vertices, ``steps`` Newton steps on the foot angle, then the signed distance along the normal
at the foot.  The nearest vertex is found exactly without visiting every vertex: walking the
closed polyline, the vertices within polyline length ``d - best`` of one at distance ``d`` are
no nearer than ``best`` (the chord is never longer than the path), so the walk skips them.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import TINY, inline, jit
from .spline_eof import basis_into, spline_frame2, spline_value
from .vecmath import logaddexp_libm

#: Angle step of the central difference giving ``d^2 s / dt^2`` (as :mod:`shapelib.contour`).
_DT = 1e-5


@inline
def _curve(t, a0, a1, c, m, floor):  # type: ignore[no-untyped-def]
    """Object-frame curve point ``s(t)``, tangent ``ds/dt``, ``d log G / d e`` and the spline
    data of ``t``: ``(s0, s1, ds0, ds1, dlng_de, de_ds, i0, i1, tau, om, h)``."""
    e, e_t, de_ds, i0, i1, tau, om, h = spline_value(t, c, m, True, floor)
    cs, sn = math.cos(t), math.sin(t)
    lc = math.log(max(abs(cs), TINY))
    ls = math.log(max(abs(sn), TINY))
    ca = 2.0 * lc / e
    cb = 2.0 * ls / e
    lg, sx = logaddexp_libm(ca, cb)
    sy = 1.0 - sx
    dlng_de = 0.5 * (sx * ca + sy * cb - lg)
    sgc = 1.0 if cs > 0 else (-1.0 if cs < 0 else 0.0)
    sgs = 1.0 if sn > 0 else (-1.0 if sn < 0 else 0.0)
    # sx tan t and sy cot t without dividing by a vanishing cosine or sine (2 / e > 1)
    sx_tan = math.exp(ca - lg - lc) * sgc * sn
    sy_cot = math.exp(cb - lg - ls) * sgs * cs
    dlng_dt = sx_tan - sy_cot + dlng_de * e_t
    g = math.exp(-0.5 * e * lg)
    s0 = a0 * cs * g
    s1 = a1 * sn * g
    ds0 = a0 * (-sn + cs * dlng_dt) * g
    ds1 = a1 * (cs + sn * dlng_dt) * g
    return s0, s1, ds0, ds1, dlng_de, de_ds, i0, i1, tau, om, h


@inline
def _nearest(px, py, vx, vy, seg_max, k0):  # type: ignore[no-untyped-def]
    """Index of the vertex nearest to ``(px, py)``: a walk once round the polyline from
    ``k0`` that jumps over vertices that cannot be nearer (see the module docstring).

    From a vertex at distance ``d`` with ``best`` the nearest so far, the next
    ``(d - best) / seg_max`` vertices lie within path length ``d - best`` (``seg_max`` the
    longest polyline segment), so they are skipped.
    """
    nv = vx.shape[0]
    best = math.inf
    kb = k0
    j = k0
    end = k0 + nv
    while j < end:
        jj = j - nv if j >= nv else j
        dj = math.sqrt((vx[jj] - px) ** 2 + (vy[jj] - py) ** 2)
        if dj < best or (dj == best and jj < kb):
            best = dj
            kb = jj
        j += max(1, int((dj - best) / seg_max))
    return kb


@jit
def orthogonal2(xt, theta, smap, grid, steps, want, floor, r, jc):  # type: ignore[no-untyped-def]
    """Unweighted signed orthogonal distances (N,) and Jacobian columns (5 + p, N)."""
    n_pts = xt.shape[1]
    p, n, c, m, rot, drot = spline_frame2(theta, smap)
    r00, r01, r10, r11 = rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1]
    d00, d01, d10, d11 = drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1]
    a0, a1 = math.exp(theta[0]), math.exp(theta[1])
    t0, t1 = theta[n - 2], theta[n - 1]
    hg = 2.0 * math.pi / grid
    vx = np.empty(grid)
    vy = np.empty(grid)
    for k in range(grid):
        cv = _curve(-math.pi + k * hg, a0, a1, c, m, floor)
        vx[k], vy[k] = cv[0], cv[1]
    seg_max = 1e-300
    for k in range(grid):
        k1 = k + 1 if k + 1 < grid else 0
        seg_max = max(seg_max, math.sqrt((vx[k1] - vx[k]) ** 2 + (vy[k1] - vy[k]) ** 2))
    # one pass per stage over all points: the foot updates of different points are
    # independent, so the CPU overlaps them (a point's own steps form one dependency chain)
    px = np.empty(n_pts)
    py = np.empty(n_pts)
    ft = np.empty(n_pts)
    for i in range(n_pts):
        y0 = xt[0, i] - t0
        y1 = xt[1, i] - t1
        p0 = y0 * r00 + y1 * r10
        p1 = y0 * r01 + y1 * r11
        px[i], py[i] = p0, p1
        # start the walk at the vertex on the point's own ray (usually the nearest)
        k0 = int(math.floor((math.atan2(p1 / a1, p0 / a0) + math.pi) / hg + 0.5)) % grid
        ft[i] = -math.pi + _nearest(p0, p1, vx, vy, seg_max, k0) * hg
    t_grid = ft.copy()
    for _ in range(steps):
        for i in range(n_pts):
            t = ft[i]
            s0, s1, ds0, ds1 = _curve(t, a0, a1, c, m, floor)[:4]
            dp0, dp1 = _curve(t + _DT, a0, a1, c, m, floor)[2:4]
            dm0, dm1 = _curve(t - _DT, a0, a1, c, m, floor)[2:4]
            e0, e1 = s0 - px[i], s1 - py[i]
            num = e0 * ds0 + e1 * ds1
            gn = ds0 * ds0 + ds1 * ds1
            den = gn + (e0 * (dp0 - dm0) + e1 * (dp1 - dm1)) / (2.0 * _DT)
            if not den > 0.1 * gn:  # Gauss-Newton where the curvature term goes uphill
                den = gn
            # each step stays within one grid spacing of the vertex
            ft[i] = min(max(t - num / max(den, 1e-300), t_grid[i] - hg), t_grid[i] + hg)
    for i in range(n_pts):
        p0, p1 = px[i], py[i]
        y0 = xt[0, i] - t0
        y1 = xt[1, i] - t1
        t = ft[i]
        s0, s1, ds0, ds1, dlng_de, de_ds, i0, i1, tau, om, h = _curve(t, a0, a1, c, m, floor)
        # outward normal of a counter-clockwise curve: the tangent turned clockwise
        nl = max(math.sqrt(ds0 * ds0 + ds1 * ds1), 1e-300)
        n0, n1 = ds1 / nl, -ds0 / nl
        r[i] = n0 * (p0 - s0) + n1 * (p1 - s1)
        if not want:
            continue
        jc[0, i] = -n0 * s0
        jc[1, i] = -n1 * s1
        basis_into(jc, 2, smap, i0, i1, tau, om, h, -(n0 * s0 + n1 * s1) * dlng_de * de_ds, i)
        jc[2 + p, i] = (y0 * d00 + y1 * d10) * n0 + (y0 * d01 + y1 * d11) * n1
        jc[n - 2, i] = -(n0 * r00 + n1 * r01)
        jc[n - 1, i] = -(n0 * r10 + n1 * r11)
