"""Orthogonal distances to a 2D extended superellipse and their Jacobian (compiled).

The mathematics of :func:`shapelib.contour.orthogonal_residuals` with the pose derivatives of
:meth:`shapelib.fit_extended.ExtendedProblem.evaluate_numpy`: the nearest of ``grid`` curve
vertices, at most ``steps`` safeguarded Newton steps on the foot angle, then the signed
distance to the foot.  The nearest vertex is found exactly without visiting every vertex: the
vertices come in runs of ``_BLOCK`` behind bounding circles, and only the runs whose circle
comes nearer than the best vertex so far are scanned (one or two besides the run on the
point's own ray, which sets the first bound).  The model-free part of the vertices (the grid
angles' ``cos``, ``sin`` and logs) is tabled once per problem.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import TINY, inline, jit
from .spline_eof import basis_into, spline_frame2, spline_value
from .vecmath import logaddexp_libm

#: Angle step of the forward difference giving ``d^2 s / dt^2`` (as :mod:`shapelib.contour`).
_DT = 1e-5
#: Consecutive curve vertices per bounding circle of the nearest-vertex search.
_BLOCK = 16
#: The foot search stops when its last step was at most this long (radians of the angle).
FOOT_TOL = 1e-12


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
    # sx tan t and sy cot t: sx = |cos|^(2/e) / (...) vanishes faster than the cosine
    # (2 / e > 1), so dividing by the cosine clamped like its log is exact and finite
    # (two divisions instead of the two exponentials of shapelib.contour)
    sx_tan = sx * sn / (cs if abs(cs) > TINY else math.copysign(TINY, cs))
    sy_cot = sy * cs / (sn if abs(sn) > TINY else math.copysign(TINY, sn))
    dlng_dt = sx_tan - sy_cot + dlng_de * e_t
    g = math.exp(-0.5 * e * lg)
    s0 = a0 * cs * g
    s1 = a1 * sn * g
    ds0 = a0 * (-sn + cs * dlng_dt) * g
    ds1 = a1 * (cs + sn * dlng_dt) * g
    return s0, s1, ds0, ds1, dlng_de, de_ds, i0, i1, tau, om, h


@inline
def _vertex(t, cs, sn, lc, ls, a0, a1, c, m, floor):  # type: ignore[no-untyped-def]
    """Object-frame curve point ``s(t)`` from the angle's tabled ``cos``, ``sin`` and their
    clamped logs (the first two outputs of :func:`_curve`)."""
    e = spline_value(t, c, m, True, floor)[0]
    lg = logaddexp_libm(2.0 * lc / e, 2.0 * ls / e)[0]
    g = math.exp(-0.5 * e * lg)
    return a0 * cs * g, a1 * sn * g


@inline
def _blocks(vx, vy, cx, cy, rad):  # type: ignore[no-untyped-def]
    """Bounding circles of runs of ``_BLOCK`` consecutive vertices: centres ``(cx, cy)`` (the
    middle of each run's bounding box) and radii ``rad`` (nb,)."""
    nv = vx.shape[0]
    for b in range(cx.shape[0]):
        lo = b * _BLOCK
        hi = min(lo + _BLOCK, nv)
        x0, x1, y0, y1 = vx[lo], vx[lo], vy[lo], vy[lo]
        for k in range(lo + 1, hi):
            x0, x1 = min(x0, vx[k]), max(x1, vx[k])
            y0, y1 = min(y0, vy[k]), max(y1, vy[k])
        cx[b], cy[b] = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        r2 = 0.0
        for k in range(lo, hi):
            r2 = max(r2, (vx[k] - cx[b]) ** 2 + (vy[k] - cy[b]) ** 2)
        rad[b] = math.sqrt(r2)


@inline
def _nearest(px, py, vx, vy, cx, cy, rad, lb, k0):  # type: ignore[no-untyped-def]
    """Index of the vertex nearest to ``(px, py)`` (the lowest on a tie): every run of
    vertices whose bounding circle comes closer than the best distance so far, in order.

    The bound starts at the nearest vertex of the run holding ``k0`` (the vertex on the
    point's own ray, usually next to the foot), so few other runs qualify.
    """
    nv = vx.shape[0]
    nb = cx.shape[0]
    for b in range(nb):  # lower bounds of the runs' distances (independent: vectorised)
        lb[b] = math.sqrt((cx[b] - px) ** 2 + (cy[b] - py) ** 2) - rad[b]
    b0 = k0 // _BLOCK
    best2 = math.inf
    for k in range(b0 * _BLOCK, min(b0 * _BLOCK + _BLOCK, nv)):
        best2 = min(best2, (vx[k] - px) ** 2 + (vy[k] - py) ** 2)
    # the scan below compares squared distances; a run is skipped only when its bound is
    # clearly above the best distance (rounding of the bound cannot hide a nearer vertex)
    best = math.sqrt(best2) * (1.0 + 1e-12)
    best2 = math.inf
    kb = k0
    for b in range(nb):
        if lb[b] > best:
            continue
        for k in range(b * _BLOCK, min(b * _BLOCK + _BLOCK, nv)):
            dk = (vx[k] - px) ** 2 + (vy[k] - py) ** 2
            if dk < best2:
                best2 = dk
                kb = k
        best = min(best, math.sqrt(best2) * (1.0 + 1e-12))
    return kb


@inline
def _step(t, lo, hi, last, px, py, a0, a1, c, m, floor):  # type: ignore[no-untyped-def]
    """One safeguarded Newton step of the foot search of ``(px, py)`` from angle ``t`` (see
    :func:`shapelib.contour.foot_angles`): ``(t_next, lo, hi, den, up)``, with the bracket
    ``[lo, hi]`` moved by the sign of ``g(t)`` (``up``: ``g >= 0``) and ``den = g'(t)``."""
    s0, s1, ds0, ds1 = _curve(t, a0, a1, c, m, floor)[:4]
    dp0, dp1 = _curve(t + _DT, a0, a1, c, m, floor)[2:4]
    e0, e1 = s0 - px, s1 - py
    num = e0 * ds0 + e1 * ds1
    den = ds0 * ds0 + ds1 * ds1 + (e0 * (dp0 - ds0) + e1 * (dp1 - ds1)) / _DT
    up = num >= 0.0
    if up:
        hi = t
    else:
        lo = t
    tn = t - num / den if den > 0.0 else lo - 1.0
    if not (lo <= tn <= hi and abs(tn - t) <= 0.5 * last):
        tn = 0.5 * (lo + hi)
    return tn, lo, hi, den, up


@inline
def _dist2(t, px, py, a0, a1, c, m, floor):  # type: ignore[no-untyped-def]
    """Squared distance from ``(px, py)`` to the curve point at angle ``t``."""
    s0, s1 = _curve(t, a0, a1, c, m, floor)[:2]
    return (s0 - px) ** 2 + (s1 - py) ** 2


@jit
def orthogonal2(xt, theta, smap, table, steps, want, floor, r, jc):  # type: ignore[no-untyped-def]
    """Unweighted signed orthogonal distances (N,) and Jacobian columns (5 + p, N).

    ``table`` (4, grid) holds ``cos``, ``sin``, ``log max(|cos|, TINY)`` and ``log max(|sin|,
    TINY)`` of the grid angles ``-pi + 2 pi k / grid`` (:func:`shapelib.contour.grid_table`).
    """
    n_pts = xt.shape[1]
    p, n, c, m, rot, drot = spline_frame2(theta, smap)
    r00, r01, r10, r11 = rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1]
    d00, d01, d10, d11 = drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1]
    a0, a1 = math.exp(theta[0]), math.exp(theta[1])
    t0, t1 = theta[n - 2], theta[n - 1]
    grid = table.shape[1]
    hg = 2.0 * math.pi / grid
    vx = np.empty(grid)
    vy = np.empty(grid)
    for k in range(grid):
        vx[k], vy[k] = _vertex(-math.pi + k * hg, table[0, k], table[1, k], table[2, k],
                               table[3, k], a0, a1, c, m, floor)
    nb = (grid + _BLOCK - 1) // _BLOCK
    cx = np.empty(nb)
    cy = np.empty(nb)
    rad = np.empty(nb)
    lb = np.empty(nb)
    _blocks(vx, vy, cx, cy, rad)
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
        ft[i] = -math.pi + _nearest(p0, p1, vx, vy, cx, cy, rad, lb, k0) * hg
    # safeguarded Newton on g(t) = (s - p) . s' (see shapelib.contour.foot_angles): the
    # nearest vertex brackets a local minimum within one grid spacing; every step moves the
    # bracket's end that the sign of g excludes, and a step is a bisection unless Newton's
    # (where the distance is convex) stays in the bracket and halves the last step
    t_grid = ft.copy()
    lo = ft - hg
    hi = ft + hg
    last = 2.0 * (hi - lo)
    live = np.ones(n_pts, dtype=np.bool_)
    both = np.zeros(n_pts, dtype=np.bool_)
    left = np.zeros(n_pts, dtype=np.bool_)
    for it in range(steps):
        n_live = 0
        for i in range(n_pts):
            if not live[i]:
                continue
            t = ft[i]
            tn, lo[i], hi[i], den, up = _step(t, lo[i], hi[i], last[i], px[i], py[i], a0, a1,
                                              c, m, floor)
            if it == 0:  # a concave start: a minimum may lie on either side
                both[i] = not den > 0.0
                left[i] = up
            last[i] = abs(tn - t)
            ft[i] = tn
            if last[i] <= FOOT_TOL:
                live[i] = False
            else:
                n_live += 1
        if n_live == 0:
            break
    for i in range(n_pts):  # the other side of a concave start; the nearer foot wins
        if not both[i]:
            continue
        g0 = t_grid[i]
        l2, h2 = (g0, g0 + hg) if left[i] else (g0 - hg, g0)
        t = 0.5 * (l2 + h2)
        step = 2.0 * (h2 - l2)
        for _ in range(steps):
            tn, l2, h2, den, up = _step(t, l2, h2, step, px[i], py[i], a0, a1, c, m, floor)
            step = abs(tn - t)
            t = tn
            if step <= FOOT_TOL:
                break
        if (_dist2(t, px[i], py[i], a0, a1, c, m, floor)
                < _dist2(ft[i], px[i], py[i], a0, a1, c, m, floor)):
            ft[i] = t
    for i in range(n_pts):
        p0, p1 = px[i], py[i]
        y0 = xt[0, i] - t0
        y1 = xt[1, i] - t1
        t = ft[i]
        s0, s1, ds0, ds1, dlng_de, de_ds, i0, i1, tau, om, h = _curve(t, a0, a1, c, m, floor)
        # outward normal of a counter-clockwise curve: the tangent turned clockwise
        nl = max(math.sqrt(ds0 * ds0 + ds1 * ds1), 1e-300)
        n0, n1 = ds1 / nl, -ds0 / nl
        # the signed distance |p - s|, and its direction as the normal: exact at a foot
        # next to an axis point, where the computed tangent is not (shapelib.contour)
        w0, w1 = p0 - s0, p1 - s1
        dw = math.sqrt(w0 * w0 + w1 * w1)
        sg = 1.0 if n0 * w0 + n1 * w1 >= 0.0 else -1.0
        if dw > 0.0:
            n0, n1 = sg * w0 / dw, sg * w1 / dw
        r[i] = sg * dw
        if not want:
            continue
        jc[0, i] = -n0 * s0
        jc[1, i] = -n1 * s1
        basis_into(jc, 2, smap, i0, i1, tau, om, h, -(n0 * s0 + n1 * s1) * dlng_de * de_ds, i)
        jc[2 + p, i] = (y0 * d00 + y1 * d10) * n0 + (y0 * d01 + y1 * d11) * n1
        jc[n - 2, i] = -(n0 * r00 + n1 * r01)
        jc[n - 1, i] = -(n0 * r10 + n1 * r11)
