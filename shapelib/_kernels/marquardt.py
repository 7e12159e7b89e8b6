"""Normal equations and the projected Marquardt loop of the plain fit, compiled.

Each evaluation writes the residuals and Jacobian columns into one reused buffer and returns
the cost; the loop folds them into ``J^T J`` and ``J^T r`` only for an accepted step that
another step follows (a rejected candidate, the last step and the converged one never need
them).  The arithmetic of every figure is unchanged (fits are bit for bit those of the eager
fold).  :func:`lm` is :func:`shapelib.lm.lm_probe` (and, in batch mode,
:func:`shapelib.lm.lm_probe_batch`) step for step.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import inline, jit, jit_fast
from .eof_columns import EMPTY, columns
from .extended import _ext_columns
from .pose import prepare

#: The non-batch Marquardt loop also stops when an accepted step moves no parameter by more
#: than this fraction of (1 + |value|) (MINPACK's xtol test, in the same spirit).
_XTOL = 1e-9
#: ``ext`` of a plain model (unused by its columns).
_NO_EXT = (np.zeros((1, 1)), np.zeros((1, 1)), 0.0, np.zeros((4, 1)), 0)
#: The extended loop divides the damping by this after an accepted step (the plain one by 10):
#: dividing by 10 there made every other step fail on the Momocs outlines.
_EXT_DOWN = 3.0


@jit_fast
def _weigh_cost(jc, r, lo, m, sw):  # type: ignore[no-untyped-def]
    """Weight residuals and Jacobian columns of points lo..lo+m-1 by ``sw`` in place (if
    any); returns their ``sum r^2``."""
    n = jc.shape[0]
    weighted = sw.shape[0] > 0
    if weighted:
        for i in range(m):
            w = sw[lo + i]
            r[lo + i] *= w
            for a in range(n):
                jc[a, i] *= w
    cost = 0.0
    for i in range(m):
        cost += r[lo + i] * r[lo + i]
    return cost


@jit_fast
def _accumulate(jc, r, lo, m, jtj, g):  # type: ignore[no-untyped-def]
    """Add ``J^T J`` (upper triangle) and ``J^T r`` of points lo..lo+m-1 (already weighted)."""
    n = jc.shape[0]
    for a in range(n):
        acc = 0.0
        for i in range(m):
            acc += jc[a, i] * r[lo + i]
        g[a] += acc
        for b in range(a, n):
            acc = 0.0
            for i in range(m):
                acc += jc[a, i] * jc[b, i]
            jtj[a, b] += acc


@jit
def _evaluate(kind, xt, sw, theta, r0, code, ext, r, jc):  # type: ignore[no-untyped-def]
    """Weighted residuals ``r`` (N,) and Jacobian columns ``jc`` (n, N) of a plain (``kind``
    0) or extended (1) model at ``theta``; returns ``sum r^2``.  The normal equations are
    folded from them apart (:func:`_fold`), so that a rejected step never pays for them."""
    if kind == 0:
        d = xt.shape[0]
        rot = np.zeros((d, d))
        aux = np.zeros((3, 3))
        s3 = prepare(d, theta, r0, rot, aux)
        columns(xt, 0, xt.shape[1], theta, rot, aux, code, s3, True, r, jc)
    else:
        _ext_columns(xt, theta, r0, code, ext, True, r, jc)
    return _weigh_cost(jc, r, 0, r.shape[0], sw)


@jit
def normal_equations(xt, sw, theta, r0, code, jtj, g):  # type: ignore[no-untyped-def]
    """``sum r^2``; fills ``jtj = J^T J`` (n, n) and ``g = J^T r`` (n,) of a plain model."""
    r = np.empty(xt.shape[1])
    jc = np.empty((theta.shape[0], xt.shape[1]))
    no_ext = (np.zeros((1, 1)), np.zeros((1, 1)), 0.0, np.zeros((4, 1)), 0)
    cost = _evaluate(0, xt, sw, theta, r0, code, no_ext, r, jc)
    _fold(jc, r, jtj, g)
    return cost


@jit
def ext_normal_equations(xt, sw, theta, r0, code, ext, jtj, g):  # type: ignore[no-untyped-def]
    """:func:`normal_equations` of an extended model (arguments of
    :func:`.extended.ext_residuals_jacobian`)."""
    r = np.empty(xt.shape[1])
    jc = np.empty((theta.shape[0], xt.shape[1]))
    cost = _evaluate(1, xt, sw, theta, r0, code, ext, r, jc)
    _fold(jc, r, jtj, g)
    return cost


@inline
def _fold(jc, r, jtj, g):  # type: ignore[no-untyped-def]
    """``J^T J`` (both triangles) and ``J^T r`` of weighted columns ``jc``, residuals ``r``."""
    n = jc.shape[0]
    jtj[:, :] = 0.0
    g[:] = 0.0
    _accumulate(jc, r, 0, r.shape[0], jtj, g)
    for a in range(n):
        for b in range(a):
            jtj[a, b] = jtj[b, a]


@jit
def _solve_damped(jtj, g, lam, step):  # type: ignore[no-untyped-def]
    """Solve ``(J^T J + lam diag(J^T J)) step = -g`` by Cholesky; False if not positive."""
    n = g.shape[0]
    a = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a[i, j] = jtj[i, j]
        a[i, i] += lam * max(jtj[i, i], 1e-12)
    low = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return False
        ljj = math.sqrt(s)
        low[j, j] = ljj
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= low[i, k] * low[j, k]
            low[i, j] = t / ljj
    z = np.empty(n)
    for i in range(n):
        t = -g[i]
        for k in range(i):
            t -= low[i, k] * z[k]
        z[i] = t / low[i, i]
    for i in range(n - 1, -1, -1):
        t = z[i]
        for k in range(i + 1, n):
            t -= low[k, i] * step[k]
        step[i] = t / low[i, i]
    return True


@inline
def _hold_active(theta, lower, upper, jtj, g, jtj_a, g_a):  # type: ignore[no-untyped-def]
    """``jtj_a``, ``g_a``: the normal equations with the parameters on a bound whose descent
    ``-g`` leaves the box decoupled (unit row and column, zero gradient: a zero step)."""
    n = g.shape[0]
    jtj_a[:, :] = jtj
    g_a[:] = g
    for m in range(n):
        if (theta[m] <= lower[m] and g[m] > 0.0) or (theta[m] >= upper[m] and g[m] < 0.0):
            jtj_a[m, :] = 0.0
            jtj_a[:, m] = 0.0
            jtj_a[m, m] = 1.0
            g_a[m] = 0.0


@inline
def _reject(lam, batch):  # type: ignore[no-untyped-def]
    """Damping after a rejected step: ``(lam, stop)``.  Batch mode caps it at 1e8 and goes
    on; otherwise it grows until it passes 1e8, which stops the loop."""
    lam = lam * 10.0
    if batch:
        return min(lam, 1e8), False
    return lam, lam > 1e8


@jit
def marquardt(kind, xt, sw, theta0, r0, code, ext, lower, upper, iters, lam0, rtol, batch):  # type: ignore[no-untyped-def]
    """Marquardt steps with box projection; see :func:`shapelib.lm.lm_probe`.

    ``kind`` 0 is a plain model (``ext`` unused), 1 an extended one (see
    :mod:`.extended`).  The loop holds every parameter that sits on a bound and whose
    descent direction points out of the box (an active set): clipping the full step instead
    left the fit crawling along the bound (exponents of real shapes often sit on theirs).
    ``batch`` selects the damping rule of :func:`shapelib.lm.lm_probe_batch` (a rejected step
    caps the damping at 1e8 and goes on, no early stop); otherwise that of ``lm_probe``
    (stop when the relative decrease falls below ``rtol`` or the damping passes 1e8).
    Returns ``(theta, cost, nfev, status)``: status 1 when the relative decrease fell below
    ``rtol`` or an accepted step moved every parameter by less than ``_XTOL`` of its size,
    2 when no step lowered the cost any more (damping past 1e8), 0 when the iteration budget
    ran out (always 0 in batch mode).
    """
    n = theta0.shape[0]
    theta = np.empty(n)
    for m in range(n):
        theta[m] = min(max(theta0[m], lower[m]), upper[m])
    jtj = np.empty((n, n))
    g = np.empty(n)
    step = np.empty(n)
    cand = np.empty(n)
    # one buffer of residuals and columns: a candidate's normal equations are folded only
    # when it is accepted and another step follows (the current ones live in jtj, g)
    r = np.empty(xt.shape[1])
    jc = np.empty((n, xt.shape[1]))
    cost = _evaluate(kind, xt, sw, theta, r0, code, ext, r, jc)
    _fold(jc, r, jtj, g)
    nfev = 1
    lam = lam0
    status = 0
    jtj_a = np.empty((n, n))
    g_a = np.empty(n)
    for it in range(iters):
        _hold_active(theta, lower, upper, jtj, g, jtj_a, g_a)
        ok = _solve_damped(jtj_a, g_a, lam, step)
        if not ok:
            lam, stop = _reject(lam, batch)
            if stop:
                status = 2
                break
            continue
        for m in range(n):
            cand[m] = min(max(theta[m] + step[m], lower[m]), upper[m])
        c_c = _evaluate(kind, xt, sw, cand, r0, code, ext, r, jc)
        nfev += 1
        if math.isfinite(c_c) and c_c < cost:
            rel = (cost - c_c) / max(cost, 1e-300)
            moved = 0.0  # largest accepted change relative to the parameter's size
            for m in range(n):
                moved = max(moved, abs(cand[m] - theta[m]) / (1.0 + abs(theta[m])))
            theta[:] = cand
            cost = c_c
            lam = max(lam / (10.0 if kind == 0 else _EXT_DOWN), 1e-9)
            # converged: the cost stopped falling, or (exact data, where the cost falls by
            # a constant factor down to rounding) the parameters stopped moving
            if not batch and (rel < rtol or moved < _XTOL):
                status = 1
                break
            if it + 1 < iters:
                _fold(jc, r, jtj, g)
        else:
            lam, stop = _reject(lam, batch)
            if stop:
                status = 2
                break
    return theta, cost, nfev, status


# Plain Python over the compiled loop: one compiled loop serves every model.
def lm(xt, sw, theta0, r0, code, lower, upper, iters, lam0, rtol, batch):  # type: ignore[no-untyped-def]
    """:func:`marquardt` on a plain model (arguments of :func:`.eof_columns.residuals_jacobian`);
    ``(theta, cost, nfev, status)``."""
    return marquardt(0, xt, sw, theta0, r0, code, _NO_EXT, lower, upper, iters, lam0, rtol,
                     batch)


def lm_ext(xt, sw, theta0, r0, code, ext, lower, upper, iters, lam0, rtol):  # type: ignore[no-untyped-def]
    """:func:`marquardt` (non-batch) on an extended model (see :mod:`.extended`)."""
    return marquardt(1, xt, sw, theta0, r0, code, ext, lower, upper, iters, lam0, rtol, False)


def lm_many(xt, thetas0, r0s, code, lower, upper, iters, lam0):  # type: ignore[no-untyped-def]
    """:func:`lm` in batch mode for K starts on the same points; ``(thetas, costs, nfev)``."""
    kk, n = thetas0.shape
    out = np.empty((kk, n))
    costs_out = np.empty(kk)
    nfev = 0
    for k in range(kk):
        th, c, nf, _ = lm(xt, EMPTY, thetas0[k], r0s[k], code, lower, upper, iters, lam0, -1.0,
                          True)
        out[k] = th
        costs_out[k] = c
        nfev = max(nfev, nf)
    return out, costs_out, nfev
