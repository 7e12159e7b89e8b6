"""Compiled (numba) kernels for the plain superquadric EOFs and a small Marquardt loop.

The numpy implementation in :mod:`shapelib.eof` builds a dozen (N,)-sized temporaries per
evaluation and, in the multi-start probes, spends most of its time in numpy's per-call
overhead.  These kernels make one pass over the points, compute each point's residual and
Jacobian row in registers and either store them (for MINPACK) or fold them straight into the
normal equations ``J^T J`` and ``J^T r`` (for the Marquardt loops, which never need ``J``).
The whole loop of :func:`lm_probe` runs compiled as well.

The mathematics is exactly that of :meth:`shapelib.eof.Problem.evaluate` (the test suite checks
the two against each other and against finite differences); the numpy path remains the
reference and the fallback, chosen with ``SHAPELIB_KERNELS=numpy`` or when numba is missing.

Parameter vectors are laid out as in :mod:`shapelib.eof`: 3D ``[ln a (3), e1, e2, v (3),
t (3)]`` with rotation ``r0 @ exp(v)``; 2D ``[ln a (2), e, phi, t (2)]``.  ``sw`` holds the
square roots of per-point weights, or is empty for unit weights.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .defaults import TOL

try:  # numba is a core dependency; the numpy path covers platforms without wheels
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False

EOF_CODES = {"eof1": 0, "eof2": 1, "eof3": 2, "radial": 3}
_TINY = TOL.tiny


def enabled() -> bool:
    """True when the compiled kernels are in use (numba present, not switched off)."""
    return HAVE_NUMBA and os.environ.get("SHAPELIB_KERNELS", "numba").lower() != "numpy"


def _jit(f):  # type: ignore[no-untyped-def]
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy")(f)


def _inline(f):  # type: ignore[no-untyped-def]
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(f)


@_jit
def _pose3(theta, r0, rot, jr):  # type: ignore[no-untyped-def]
    """Fill ``rot = r0 @ exp(v)`` and ``jr = J_r(v)`` (3, 3) from ``theta[5:8]``."""
    v0, v1, v2 = theta[5], theta[6], theta[7]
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


# --------------------------------------------------------------------------- vector math
# exp and log written out so that LLVM vectorises the point loops (numba calls libm's scalar
# exp/log, which blocks vectorisation): Cody-Waite reduction plus a degree-13 Taylor
# polynomial for exp, and the atanh series on [sqrt(1/2), sqrt(2)) for log.  Both are within
# a few ulp of libm (tests/shapelib/test_kernels.py checks them over their whole range).
_LN2 = 0.6931471805599453
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.4426950408889634
_SQRT2 = 1.4142135623730951
_MANT = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000

if HAVE_NUMBA:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _i64_as_f64(typingctx, v):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.DoubleType())
        return types.float64(types.int64), codegen

    @intrinsic
    def _f64_as_i64(typingctx, v):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.IntType(64))
        return types.int64(types.float64), codegen
else:  # pragma: no cover
    def _i64_as_f64(v):  # type: ignore[no-untyped-def,misc]
        return float(np.array([v], np.int64).view(np.float64)[0])

    def _f64_as_i64(v):  # type: ignore[no-untyped-def,misc]
        return int(np.array([v], np.float64).view(np.int64)[0])


@_inline
def vexp(v):  # type: ignore[no-untyped-def]
    """``exp(v)`` for ``v`` clamped to [-708, 709] (so never 0 or inf)."""
    v = min(max(v, -708.0), 709.0)
    k = math.floor(v * _INV_LN2 + 0.5)
    r = (v - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6 + r * (1.0 / 24 + r * (
        1.0 / 120 + r * (1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320 + r * (
            1.0 / 362880 + r * (1.0 / 3628800 + r * (1.0 / 39916800 + r * (
                1.0 / 479001600 + r * (1.0 / 6227020800)))))))))))))
    return p * _i64_as_f64((np.int64(k) + 1023) << 52)


@_inline
def vlog(v):  # type: ignore[no-untyped-def]
    """``log(v)`` for finite ``v > 0`` in the normal range."""
    b = _f64_as_i64(v)
    e = (b >> 52) - 1023
    m = _i64_as_f64((b & _MANT) | _ONE_BITS)  # mantissa in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    f = (m - 1.0) / (m + 1.0)
    f2 = f * f
    s = f2 * (2.0 / 3 + f2 * (2.0 / 5 + f2 * (2.0 / 7 + f2 * (2.0 / 9 + f2 * (
        2.0 / 11 + f2 * (2.0 / 13 + f2 * (2.0 / 15 + f2 * (2.0 / 17 + f2 * (
            2.0 / 19 + f2 * (2.0 / 21 + f2 * (2.0 / 23)))))))))))
    return e * _LN2_HI + (2.0 * f + f * s + e * _LN2_LO)


@_jit
def vexp_array(v, out):  # type: ignore[no-untyped-def]
    """:func:`vexp` over an array (for the tests)."""
    for i in range(v.shape[0]):
        out[i] = vexp(v[i])


@_jit
def vlog_array(v, out):  # type: ignore[no-untyped-def]
    """:func:`vlog` over an array (for the tests)."""
    for i in range(v.shape[0]):
        out[i] = vlog(v[i])


# --------------------------------------------------------------------------- point loops
@_inline
def _outer(zf, rad, lin, e, lf, rho):  # type: ignore[no-untyped-def]
    """The EOF's outer map of ``lf = log F`` at one point (``e`` the correction exponent).

    Branch-free, so that LLVM keeps one vectorised loop body for every EOF: ``zf`` is 1 for
    eof1, ``e`` for eof2/eof3, ``-e/2`` for radial; ``rad`` is 1.0 for radial, else 0.0;
    ``lin`` is 1.0 for eof2/eof3 (their exponent term), else 0.0.  Returns ``(val, r, outer,
    add_e)``: ``val = exp(zf lf)``, the residual, the factor turning ``d lf`` into ``d r``, and
    the extra term of ``d r / d e``.
    """
    val = vexp(min(zf * lf, 700.0))
    hr = 0.5 * rho * val
    res = (1.0 - val) * (rad * rho + (1.0 - rad))
    outer = rad * (hr * e) - (1.0 - rad) * (val * zf)
    add_e = rad * (hr * lf) - lin * (val * lf)
    return val, res, outer, add_e


@_jit
def _columns3(xt, lo, hi, theta, rot, jr, code, s3, want, r, jc):  # type: ignore[no-untyped-def]
    """Residuals ``r[i]`` and Jacobian columns ``jc[:, i - lo]`` (11, m) of points lo..hi-1.

    ``xt`` is (3, N) (one contiguous row per coordinate, so the loop vectorises).  EOF codes:
    0 eof1, 1 eof2, 2 eof3 (``s3`` the size factor), 3 radial; see :mod:`shapelib.eof`.
    """
    t0, t1, t2 = theta[8], theta[9], theta[10]
    l0, l1, l2 = theta[0], theta[1], theta[2]
    e1 = theta[3]
    e2 = theta[4]
    k1 = 2.0 / e1
    k2 = 2.0 / e2
    ratio = e2 / e1
    inv_e1 = 1.0 / e1
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    j00, j01, j02 = jr[0, 0], jr[0, 1], jr[0, 2]
    j10, j11, j12 = jr[1, 0], jr[1, 1], jr[1, 2]
    j20, j21, j22 = jr[2, 0], jr[2, 1], jr[2, 2]
    # exponent of the outer exp: eof1 exp(lf); eof2/3 exp(e lf); radial exp(-e lf / 2)
    zf = 1.0 if code == 0 else (-0.5 * e1 if code == 3 else e1)
    rad = 1.0 if code == 3 else 0.0
    lin = 1.0 if code == 1 or code == 2 else 0.0
    s = s3 if code == 2 else 1.0
    qs = 0.25 * s if code == 2 else 0.0  # EOF3's d r / d ln a_i term, per unit residual
    x0 = xt[0]
    x1 = xt[1]
    x2 = xt[2]
    for i in range(lo, hi):
        y0 = x0[i] - t0
        y1 = x1[i] - t1
        y2 = x2[i] - t2
        p0 = y0 * r00 + y1 * r10 + y2 * r20
        p1 = y0 * r01 + y1 * r11 + y2 * r21
        p2 = y0 * r02 + y1 * r12 + y2 * r22
        a0 = max(abs(p0), _TINY)
        a1 = max(abs(p1), _TINY)
        a2 = max(abs(p2), _TINY)
        lx = k2 * (vlog(a0) - l0)
        ly = k2 * (vlog(a1) - l1)
        lz = k1 * (vlog(a2) - l2)
        dxy = lx - ly
        exy = vexp(-abs(dxy))
        la_xy = max(lx, ly) + vlog(1.0 + exy)
        lt = la_xy * ratio
        dtz = lt - lz
        etz = vexp(-abs(dtz))
        lf = max(lt, lz) + vlog(1.0 + etz)
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        val, res, outer, add_e = _outer(zf, rad, lin, e1, lf, rho)
        r[i] = res * s
        if want:
            ixy = 1.0 / (1.0 + exy)
            sx = ixy if dxy >= 0.0 else exy * ixy
            sy = 1.0 - sx
            itz = 1.0 / (1.0 + etz)
            qt = itz if dtz >= 0.0 else etz * itz
            qz = 1.0 - qt
            pd0 = k1 * qt * sx
            pd1 = k1 * qt * sy
            pd2 = k1 * qz
            de0 = -(qt * lt + qz * lz) * inv_e1
            de1 = (qt * inv_e1) * (la_xy - (sx * lx + sy * ly))
            g0 = pd0 / math.copysign(a0, p0)
            g1 = pd1 / math.copysign(a1, p1)
            g2 = pd2 / math.copysign(a2, p2)
            c0 = g1 * p2 - g2 * p1
            c1 = g2 * p0 - g0 * p2
            c2 = g0 * p1 - g1 * p0
            so = s * outer
            q = qs * res
            m = i - lo
            jc[0, m] = q - pd0 * so
            jc[1, m] = q - pd1 * so
            jc[2, m] = q - pd2 * so
            jc[3, m] = de0 * so + add_e * s
            jc[4, m] = de1 * so
            jc[5, m] = (c0 * j00 + c1 * j10 + c2 * j20) * so
            jc[6, m] = (c0 * j01 + c1 * j11 + c2 * j21) * so
            jc[7, m] = (c0 * j02 + c1 * j12 + c2 * j22) * so
            u0 = g0 * so
            u1 = g1 * so
            u2 = g2 * so
            # radial: the distance's own pose term d|p|/dt (its rotation term is zero)
            w = rad * (1.0 - val) / max(rho, 1e-300)
            u0 += p0 * w
            u1 += p1 * w
            u2 += p2 * w
            jc[8, m] = -(u0 * r00 + u1 * r01 + u2 * r02)
            jc[9, m] = -(u0 * r10 + u1 * r11 + u2 * r12)
            jc[10, m] = -(u0 * r20 + u1 * r21 + u2 * r22)


@_jit
def _columns2(xt, lo, hi, theta, rot, drot, code, s3, want, r, jc):  # type: ignore[no-untyped-def]
    """:func:`_columns3` in 2D: ``xt`` (2, N), ``jc`` (6, m)."""
    t0, t1 = theta[4], theta[5]
    l0, l1 = theta[0], theta[1]
    e = theta[2]
    k = 2.0 / e
    inv_e = 1.0 / e
    r00, r01, r10, r11 = rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1]
    d00, d01, d10, d11 = drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1]
    zf = 1.0 if code == 0 else (-0.5 * e if code == 3 else e)
    rad = 1.0 if code == 3 else 0.0
    lin = 1.0 if code == 1 or code == 2 else 0.0
    s = s3 if code == 2 else 1.0
    qs = 0.25 * s if code == 2 else 0.0  # EOF3's d r / d ln a_i term, per unit residual
    x0 = xt[0]
    x1 = xt[1]
    for i in range(lo, hi):
        y0 = x0[i] - t0
        y1 = x1[i] - t1
        p0 = y0 * r00 + y1 * r10
        p1 = y0 * r01 + y1 * r11
        a0 = max(abs(p0), _TINY)
        a1 = max(abs(p1), _TINY)
        lx = k * (vlog(a0) - l0)
        ly = k * (vlog(a1) - l1)
        dxy = lx - ly
        exy = vexp(-abs(dxy))
        lf = max(lx, ly) + vlog(1.0 + exy)
        rho = math.sqrt(p0 * p0 + p1 * p1)
        val, res, outer, add_e = _outer(zf, rad, lin, e, lf, rho)
        r[i] = res * s
        if want:
            ixy = 1.0 / (1.0 + exy)
            sx = ixy if dxy >= 0.0 else exy * ixy
            sy = 1.0 - sx
            pd0 = k * sx
            pd1 = k * sy
            de = -(sx * lx + sy * ly) * inv_e
            g0 = pd0 / math.copysign(a0, p0)
            g1 = pd1 / math.copysign(a1, p1)
            so = s * outer
            q = qs * res
            m = i - lo
            jc[0, m] = q - pd0 * so
            jc[1, m] = q - pd1 * so
            jc[2, m] = de * so + add_e * s
            q0 = y0 * d00 + y1 * d10  # d p / d phi = y @ drot
            q1 = y0 * d01 + y1 * d11
            jc[3, m] = (q0 * g0 + q1 * g1) * so
            u0 = g0 * so
            u1 = g1 * so
            w = rad * (1.0 - val) / max(rho, 1e-300)
            u0 += p0 * w
            u1 += p1 * w
            jc[4, m] = -(u0 * r00 + u1 * r01)
            jc[5, m] = -(u0 * r10 + u1 * r11)


@_jit
def _prepare(d, theta, r0, rot, aux):  # type: ignore[no-untyped-def]
    """Rotation (and its derivative matrix) of ``theta``; returns the EOF3 size factor."""
    if d == 3:
        _pose3(theta, r0, rot, aux)
        return math.exp((theta[0] + theta[1] + theta[2]) / 4.0)
    c, s = math.cos(theta[3]), math.sin(theta[3])
    rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1] = c, -s, s, c
    aux[0, 0], aux[0, 1], aux[1, 0], aux[1, 1] = -s, -c, c, -s
    return math.exp((theta[0] + theta[1]) / 4.0)


@_jit
def _columns(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc):  # type: ignore[no-untyped-def]
    if xt.shape[0] == 3:
        _columns3(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc)
    else:
        _columns2(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc)


_CHUNK = 512
#: The non-batch Marquardt loop also stops when an accepted step moves no parameter by more
#: than this fraction of (1 + |value|) (MINPACK's xtol test, in the same spirit).
_XTOL = 1e-9


@_jit
def residuals_jacobian(xt, sw, theta, r0, code, want, r_out, j_out):  # type: ignore[no-untyped-def]
    """Residuals (N,) into ``r_out`` and, when ``want``, the Jacobian (n, N) into ``j_out``.

    ``xt`` (d, N) holds the points one coordinate per row; ``j_out`` is the transposed
    Jacobian, so ``j_out.T`` is the (N, n) matrix.  Pass an (n, N) array even when ``want``
    is False (it is then not written): with an empty one, whose rows alias, LLVM's run-time
    overlap checks send the loop down its scalar path (measured 3x slower).
    """
    d, n_pts = xt.shape
    n = theta.shape[0]
    if j_out.shape[0] != n or j_out.shape[1] != n_pts or r_out.shape[0] != n_pts:
        raise ValueError("residuals_jacobian: r_out must be (N,) and j_out (n, N)")
    rot = np.zeros((d, d))
    aux = np.zeros((3, 3))
    s3 = _prepare(d, theta, r0, rot, aux)
    _columns(xt, 0, n_pts, theta, rot, aux, code, s3, want, r_out, j_out)
    if sw.shape[0] > 0:
        for i in range(n_pts):
            r_out[i] *= sw[i]
        if want:
            for m in range(n):
                for i in range(n_pts):
                    j_out[m, i] *= sw[i]


@numba.njit(cache=True, nogil=True, error_model="numpy",
            fastmath={"reassoc", "contract", "nsz"}) if HAVE_NUMBA else (lambda f: f)
def _accumulate(jc, r, lo, m, sw, jtj, g):  # type: ignore[no-untyped-def]
    """Add the chunk's ``J^T J`` (upper triangle) and ``J^T r`` (weights ``sw`` if any)."""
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
    return cost


@_jit
def normal_equations(xt, sw, theta, r0, code, jtj, g):  # type: ignore[no-untyped-def]
    """``sum r^2``; fills ``jtj = J^T J`` (n, n) and ``g = J^T r`` (n,), J never stored whole.

    The points go through in chunks whose Jacobian columns stay in cache.
    """
    d, n_pts = xt.shape
    n = theta.shape[0]
    rot = np.zeros((d, d))
    aux = np.zeros((3, 3))
    s3 = _prepare(d, theta, r0, rot, aux)
    jtj[:, :] = 0.0
    g[:] = 0.0
    r = np.empty(n_pts)
    jc = np.empty((n, n_pts))
    _columns(xt, 0, n_pts, theta, rot, aux, code, s3, True, r, jc)
    cost = _accumulate(jc, r, 0, n_pts, sw, jtj, g)
    for a in range(n):
        for b in range(a):
            jtj[a, b] = jtj[b, a]
    return cost


@_jit
def _solve_damped(jtj, g, lam, step, theta, lower, upper):  # type: ignore[no-untyped-def]
    """Solve ``(J^T J + lam diag(J^T J)) step = -g`` by Cholesky; False if not positive.

    Parameters on a bound whose descent direction ``-g`` points out of the box are held
    there (their row and column drop out, their step is 0): the active set of a projected
    Gauss-Newton method.  Without it the clipped step of such a parameter leaves the others'
    steps computed for a move that cannot happen, and the fit crawls along the bound.
    """
    n = g.shape[0]
    held = np.empty(n, dtype=np.bool_)
    for i in range(n):
        held[i] = ((theta[i] <= lower[i] and g[i] > 0.0)
                   or (theta[i] >= upper[i] and g[i] < 0.0))
    a = np.empty((n, n))
    gg = np.empty(n)
    for i in range(n):
        gg[i] = 0.0 if held[i] else g[i]
        for j in range(n):
            a[i, j] = 0.0 if (held[i] or held[j]) else jtj[i, j]
        a[i, i] = 1.0 if held[i] else jtj[i, i] + lam * max(jtj[i, i], 1e-12)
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
        t = -gg[i]
        for k in range(i):
            t -= low[i, k] * z[k]
        z[i] = t / low[i, i]
    for i in range(n - 1, -1, -1):
        t = z[i]
        for k in range(i + 1, n):
            t -= low[k, i] * step[k]
        step[i] = t / low[i, i]
    return True


@_jit
def lm(xt, sw, theta0, r0, code, lower, upper, iters, lam0, rtol, batch):  # type: ignore[no-untyped-def]
    """Marquardt steps with box projection; see :func:`shapelib.lm.lm_probe`.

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
    jtj_c = np.empty((n, n))
    g_c = np.empty(n)
    step = np.empty(n)
    cand = np.empty(n)
    cost = normal_equations(xt, sw, theta, r0, code, jtj, g)
    nfev = 1
    lam = lam0
    status = 0
    for _ in range(iters):
        ok = _solve_damped(jtj, g, lam, step, theta, lower, upper)
        if not ok:
            lam = min(lam * 10.0, 1e8) if batch else lam * 10.0
            if not batch and lam > 1e8:
                status = 2
                break
            continue
        for m in range(n):
            cand[m] = min(max(theta[m] + step[m], lower[m]), upper[m])
        c_c = normal_equations(xt, sw, cand, r0, code, jtj_c, g_c)
        nfev += 1
        if math.isfinite(c_c) and c_c < cost:
            rel = (cost - c_c) / max(cost, 1e-300)
            moved = 0.0  # largest accepted change relative to the parameter's size
            for m in range(n):
                moved = max(moved, abs(cand[m] - theta[m]) / (1.0 + abs(theta[m])))
            theta[:] = cand
            jtj[:, :] = jtj_c
            g[:] = g_c
            cost = c_c
            lam = max(lam / 10.0, 1e-9)
            # converged: the cost stopped falling, or (exact data, where the cost falls by
            # a constant factor down to rounding) the parameters stopped moving
            if not batch and (rel < rtol or moved < _XTOL):
                status = 1
                break
        else:
            if batch:
                lam = min(lam * 10.0, 1e8)
            else:
                lam *= 10.0
                if lam > 1e8:
                    status = 2
                    break
    return theta, cost, nfev, status


@_inline
def _lf3(a0, a1, a2, l0, l1, l2, k1, k2, ratio):  # type: ignore[no-untyped-def]
    """``log F`` at a first-octant object point and ``a_i d log F / d a_i`` (i = 0, 1, 2)."""
    lx = k2 * (math.log(a0) - l0)
    ly = k2 * (math.log(a1) - l1)
    lz = k1 * (math.log(a2) - l2)
    la_xy = max(lx, ly) + math.log(1.0 + math.exp(-abs(lx - ly)))
    lt = la_xy * ratio
    lf = max(lt, lz) + math.log(1.0 + math.exp(-abs(lt - lz)))
    sx = math.exp(lx - la_xy)
    qt = math.exp(lt - lf)
    return lf, k1 * qt * sx, k1 * qt * (1.0 - sx), k1 * (1.0 - qt), lx, ly, lz, la_xy, lt


@_jit
def orthogonal3(xt, sw, theta, r0, want, r_out, j_out):  # type: ignore[no-untyped-def]
    """Signed orthogonal distances (N,) and, when ``want``, their Jacobian (11, N), in 3D.

    The mathematics of :func:`shapelib.orthogonal.evaluate_numpy` (foot point: radial
    projection, one tangent-plane step, one Newton step; keep the two in step).
    """
    n_pts = xt.shape[1]
    rot = np.zeros((3, 3))
    jr = np.zeros((3, 3))
    _pose3(theta, r0, rot, jr)
    t0, t1, t2 = theta[8], theta[9], theta[10]
    l0, l1, l2 = theta[0], theta[1], theta[2]
    e1 = theta[3]
    e2 = theta[4]
    k1 = 2.0 / e1
    k2 = 2.0 / e2
    ratio = e2 / e1
    inv_e1 = 1.0 / e1
    weighted = sw.shape[0] > 0
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    j00, j01, j02 = jr[0, 0], jr[0, 1], jr[0, 2]
    j10, j11, j12 = jr[1, 0], jr[1, 1], jr[1, 2]
    j20, j21, j22 = jr[2, 0], jr[2, 1], jr[2, 2]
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
        a0 = max(abs(p0), _TINY)
        a1 = max(abs(p1), _TINY)
        a2 = max(abs(p2), _TINY)
        lf = _lf3(a0, a1, a2, l0, l1, l2, k1, k2, ratio)[0]
        h = math.exp(-0.5 * e1 * lf)
        q0 = max(a0 * h, 1e-12)
        q1 = max(a1 * h, 1e-12)
        q2 = max(a2 * h, 1e-12)
        for _ in range(1):
            lf, d0, d1, d2, _lx, _ly, _lz, _lxy, _lt = _lf3(q0, q1, q2, l0, l1, l2, k1, k2,
                                                           ratio)
            g0, g1, g2 = d0 / q0, d1 / q1, d2 / q2
            dq0, dq1, dq2 = a0 - q0, a1 - q1, a2 - q2
            c = (dq0 * g0 + dq1 * g1 + dq2 * g2) / (g0 * g0 + g1 * g1 + g2 * g2)
            q0 = max(q0 + dq0 - c * g0, 1e-12)
            q1 = max(q1 + dq1 - c * g1, 1e-12)
            q2 = max(q2 + dq2 - c * g2, 1e-12)
            for _ in range(1):
                lf, d0, d1, d2, _lx, _ly, _lz, _lxy, _lt = _lf3(q0, q1, q2, l0, l1, l2, k1, k2,
                                                               ratio)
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


# Entry points below are plain Python over the two compiled ones (residuals_jacobian, lm):
# numba re-optimises every compiled caller together with the point loops it links in, so
# each extra compiled entry point cost another ~10 s of first-run compilation.
_EMPTY = np.empty(0)


def lm_many(xt, thetas0, r0s, code, lower, upper, iters, lam0):  # type: ignore[no-untyped-def]
    """:func:`lm` in batch mode for K starts on the same points; ``(thetas, costs, nfev)``."""
    kk, n = thetas0.shape
    out = np.empty((kk, n))
    costs_out = np.empty(kk)
    nfev = 0
    for k in range(kk):
        th, c, nf, _ = lm(xt, _EMPTY, thetas0[k], r0s[k], code, lower, upper, iters, lam0, -1.0,
                          True)
        out[k] = th
        costs_out[k] = c
        nfev = max(nfev, nf)
    return out, costs_out, nfev


def costs(xt, thetas, r0, code, out):  # type: ignore[no-untyped-def]
    """``sum r^2`` (unit weights) of each of the K parameter vectors ``thetas`` into ``out``."""
    r = np.empty(xt.shape[1])
    jac = np.empty((thetas.shape[1], xt.shape[1]))  # see residuals_jacobian: never written
    for k in range(thetas.shape[0]):
        residuals_jacobian(xt, _EMPTY, np.ascontiguousarray(thetas[k]), r0, code, False, r, jac)
        out[k] = r @ r


def radial_distance(xt, size, eps, rot, t, out):  # type: ignore[no-untyped-def]
    """Signed radial distances (N,) of points ``xt`` (d, N) to a model in world pose."""
    d = xt.shape[0]
    if d == 3:
        theta = np.concatenate([np.log(size), eps, np.zeros(3), t])  # rotation = rot @ exp(0)
        r0 = np.array(rot, dtype=float, order="C")
    else:
        theta = np.concatenate([np.log(size), eps, [math.atan2(rot[1, 0], rot[0, 0])], t])
        r0 = np.eye(3)
    residuals_jacobian(xt, _EMPTY, theta, r0, 3, False, out, np.empty((len(theta), xt.shape[1])))


@_jit
def harmonic_power(u, g, lmax, weight, out):  # type: ignore[no-untyped-def]
    """Spherical-harmonic power of weighted directions (the kernel of
    :func:`shapelib.descriptors.harmonic_energies`).

    ``out[k, l - 1] += sum_m weight[l, m] |sum_i g[i, k] Pbar_l^m(u_iz) (u_ix + i u_iy)^m|^2``
    for ``l = 1..lmax``, ``m = 0..l``, with ``Pbar`` the sign-free associated-Legendre
    polynomials of the numpy implementation (same recurrences), one pass over the points.
    u (N, 3), g (N, K), weight (lmax + 1, lmax + 1), out (K, lmax).
    """
    n = u.shape[0]
    nk = g.shape[1]
    sre = np.zeros((nk, lmax + 1, lmax + 1))
    sim = np.zeros((nk, lmax + 1, lmax + 1))
    for i in range(n):
        z = u[i, 2]
        cx = u[i, 0]
        cy = u[i, 1]
        pmm = 1.0
        cre = 1.0
        cim = 0.0
        for m in range(lmax + 1):
            if m > 0:
                pmm *= 2 * m - 1
                cre, cim = cre * cx - cim * cy, cre * cy + cim * cx
            prev = 0.0
            cur = pmm
            for deg in range(m, lmax + 1):
                if deg > m:
                    prev, cur = cur, ((2 * deg - 1) * z * cur - (deg + m - 1) * prev) / (deg - m)
                if deg == 0:
                    continue
                vr = cur * cre
                vi = cur * cim
                for k in range(nk):
                    sre[k, deg, m] += g[i, k] * vr
                    sim[k, deg, m] += g[i, k] * vi
    for k in range(nk):
        for deg in range(1, lmax + 1):
            acc = 0.0
            for m in range(deg + 1):
                acc += weight[deg, m] * (sre[k, deg, m] ** 2 + sim[k, deg, m] ** 2)
            out[k, deg - 1] += acc


@_jit
def plane_variance(x, nb, out):  # type: ignore[no-untyped-def]
    """Smallest covariance eigenvalue of each neighbourhood (the kernel of
    :func:`shapelib.fit_lsq.local_noise`).

    ``out[i]`` = smallest eigenvalue of the covariance (divided by k) of the points
    ``x[nb[i, :]]``: the mean squared distance of the k neighbours to their best-fit plane
    (line in 2D).  Closed form: the quadratic's root in 2D, the trigonometric solution of the
    characteristic cubic in 3D, accurate to rounding (~1e-15 of the largest eigenvalue) except
    where the two smallest eigenvalues coincide (neighbours on a line), where the cubic's
    double root costs half the digits (~1e-8 of the largest): a noise estimate of 1e-4 of the
    neighbourhood's size at worst, far below any noise the estimate is compared with.
    x (N, d) with d in {2, 3}, nb (M, k) int, out (M,).
    """
    d = x.shape[1]
    k = nb.shape[1]
    for i in range(nb.shape[0]):
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        for j in range(k):
            p = nb[i, j]
            m0 += x[p, 0]
            m1 += x[p, 1]
            if d == 3:
                m2 += x[p, 2]
        m0 /= k
        m1 /= k
        m2 /= k
        c00 = 0.0
        c01 = 0.0
        c02 = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        for j in range(k):
            p = nb[i, j]
            a = x[p, 0] - m0
            b = x[p, 1] - m1
            c00 += a * a
            c01 += a * b
            c11 += b * b
            if d == 3:
                c = x[p, 2] - m2
                c02 += a * c
                c12 += b * c
                c22 += c * c
        c00 /= k
        c01 /= k
        c02 /= k
        c11 /= k
        c12 /= k
        c22 /= k
        if d == 2:
            h = 0.5 * (c00 - c11)
            out[i] = 0.5 * (c00 + c11) - math.sqrt(h * h + c01 * c01)
            continue
        q = (c00 + c11 + c22) / 3.0
        p1 = c01 * c01 + c02 * c02 + c12 * c12
        a00 = c00 - q
        a11 = c11 - q
        a22 = c22 - q
        p2 = a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * p1
        if p2 <= 0.0:  # a multiple of the identity
            out[i] = q
            continue
        pp = math.sqrt(p2 / 6.0)
        det = (a00 * (a11 * a22 - c12 * c12) - c01 * (c01 * a22 - c12 * c02)
               + c02 * (c01 * c12 - a11 * c02))
        r = 0.5 * det / (pp * pp * pp)
        r = min(max(r, -1.0), 1.0)
        phi = math.acos(r) / 3.0
        out[i] = q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)


def warmup() -> float:
    """Compile (or load from numba's cache) every kernel now; returns the seconds it took.

    The first call in a fresh environment compiles for a while (tens of seconds on a busy
    2-core machine); later processes load the cached machine code in a fraction of a second.
    Test suites and servers call this once at start so that no timed request pays for it.
    """
    import time

    t0 = time.perf_counter()
    if not HAVE_NUMBA:
        return 0.0
    rng = np.random.default_rng(0)
    for d, n in ((3, 11), (2, 6)):
        xt = np.ascontiguousarray(rng.normal(size=(d, 16)))
        theta = np.zeros(n)
        theta[d:d + (2 if d == 3 else 1)] = 1.0
        r0 = np.eye(3)
        lo, hi = np.full(n, -1e6), np.full(n, 1e6)
        sw = np.empty(0)
        r = np.empty(16)
        jac = np.empty((n, 16))
        residuals_jacobian(xt, sw, theta, r0, 2, True, r, jac)
        residuals_jacobian(xt, np.ones(16), theta, r0, 2, False, r, jac)
        lm(xt, sw, theta, r0, 2, lo, hi, 1, 1e-3, 1e-6, False)
        lm(xt, np.ones(16), theta, r0, 2, lo, hi, 1, 1e-3, 1e-6, False)
    xt = np.ascontiguousarray(rng.normal(size=(3, 16)))
    theta = np.zeros(11)
    theta[3:5] = 1.0
    for sw in (np.empty(0), np.ones(16)):  # the partial-view polish (shapelib.orthogonal)
        orthogonal3(xt, sw, theta, np.eye(3), True, np.empty(16), np.empty((11, 16)))
    u = rng.normal(size=(16, 3))
    harmonic_power(u / np.linalg.norm(u, axis=1)[:, None], np.ones((16, 3)), 8,
                   np.ones((9, 9)), np.zeros((3, 8)))
    nb = np.arange(24).reshape(2, 12) % 16
    for d in (3, 2):  # a KD-tree's neighbour indices are intp (int64 here)
        plane_variance(np.ascontiguousarray(u[:, :d]), nb.astype(np.intp), np.empty(2))
    return time.perf_counter() - t0
