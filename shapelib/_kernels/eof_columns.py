"""Residuals and Jacobian columns of the plain superquadric EOFs, one pass over the points.

The mathematics is exactly that of :meth:`shapelib.eof.Problem.evaluate` (the test suite checks
the two against each other and against finite differences).  Parameter vectors are laid out as
in :mod:`shapelib.eof`: 3D ``[ln a (3), e1, e2, v (3), t (3)]`` with rotation ``r0 @ exp(v)``;
2D ``[ln a (2), e, phi, t (2)]``.  ``sw`` holds the square roots of per-point weights, or is
empty for unit weights.  The point loops are compiled with fused multiply-add
(:func:`._jit.jit_fma`).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import TINY, inline, jit, jit_fma
from .pose import prepare, unroll3
from .vecmath import logaddexp, vexp, vlog

EOF_CODES = {"eof1": 0, "eof2": 1, "eof3": 2, "radial": 3}
EMPTY = np.empty(0)


@inline
def _eof_flags(code, e, s3):  # type: ignore[no-untyped-def]
    """Per-EOF constants of the column kernels: ``(zf, rad, lin, s, qs)``.

    ``zf`` is the exponent of the outer exp (eof1 ``exp(lf)``, eof2/3 ``exp(e lf)``, radial
    ``exp(-e lf / 2)``), ``rad``/``lin`` select the radial and the linear (eof2/3) forms, ``s``
    is EOF3's size factor and ``qs`` its ``d r / d ln a_i`` term per unit residual."""
    zf = 1.0 if code == 0 else (-0.5 * e if code == 3 else e)
    rad = 1.0 if code == 3 else 0.0
    lin = 1.0 if code == 1 or code == 2 else 0.0
    s = s3 if code == 2 else 1.0
    qs = 0.25 * s if code == 2 else 0.0
    return zf, rad, lin, s, qs


@inline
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


@jit_fma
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
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = unroll3(rot)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = unroll3(jr)
    zf, rad, lin, s, qs = _eof_flags(code, e1, s3)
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
        a0 = max(abs(p0), TINY)
        a1 = max(abs(p1), TINY)
        a2 = max(abs(p2), TINY)
        lx = k2 * (vlog(a0) - l0)
        ly = k2 * (vlog(a1) - l1)
        lz = k1 * (vlog(a2) - l2)
        la_xy, sx = logaddexp(lx, ly)
        lt = la_xy * ratio
        lf, qt = logaddexp(lt, lz)
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        val, res, outer, add_e = _outer(zf, rad, lin, e1, lf, rho)
        r[i] = res * s
        if want:
            sy = 1.0 - sx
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


@jit_fma
def _columns2(xt, lo, hi, theta, rot, drot, code, s3, want, r, jc):  # type: ignore[no-untyped-def]
    """:func:`_columns3` in 2D: ``xt`` (2, N), ``jc`` (6, m)."""
    t0, t1 = theta[4], theta[5]
    l0, l1 = theta[0], theta[1]
    e = theta[2]
    k = 2.0 / e
    inv_e = 1.0 / e
    r00, r01, r10, r11 = rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1]
    d00, d01, d10, d11 = drot[0, 0], drot[0, 1], drot[1, 0], drot[1, 1]
    zf, rad, lin, s, qs = _eof_flags(code, e, s3)
    x0 = xt[0]
    x1 = xt[1]
    for i in range(lo, hi):
        y0 = x0[i] - t0
        y1 = x1[i] - t1
        p0 = y0 * r00 + y1 * r10
        p1 = y0 * r01 + y1 * r11
        a0 = max(abs(p0), TINY)
        a1 = max(abs(p1), TINY)
        lx = k * (vlog(a0) - l0)
        ly = k * (vlog(a1) - l1)
        lf, sx = logaddexp(lx, ly)
        rho = math.sqrt(p0 * p0 + p1 * p1)
        val, res, outer, add_e = _outer(zf, rad, lin, e, lf, rho)
        r[i] = res * s
        if want:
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


@jit
def columns(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc):  # type: ignore[no-untyped-def]
    if xt.shape[0] == 3:
        _columns3(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc)
    else:
        _columns2(xt, lo, hi, theta, rot, aux, code, s3, want, r, jc)


@jit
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
    s3 = prepare(d, theta, r0, rot, aux)
    columns(xt, 0, n_pts, theta, rot, aux, code, s3, want, r_out, j_out)
    apply_weights(sw, want, r_out, j_out)


@inline
def apply_weights(sw, want, r_out, j_out):  # type: ignore[no-untyped-def]
    """Scale residuals (N,) and, when ``want``, Jacobian columns (n, N) by ``sw`` (if any)."""
    if sw.shape[0] > 0:
        for i in range(r_out.shape[0]):
            r_out[i] *= sw[i]
        if want:
            for m in range(j_out.shape[0]):
                for i in range(r_out.shape[0]):
                    j_out[m, i] *= sw[i]


# Plain Python over the compiled residuals_jacobian: numba re-optimises every compiled caller
# together with the point loops it links in (~10 s of first-run compilation each).
def costs(xt, thetas, r0, code, out):  # type: ignore[no-untyped-def]
    """``sum r^2`` (unit weights) of each of the K parameter vectors ``thetas`` into ``out``."""
    r = np.empty(xt.shape[1])
    jac = np.empty((thetas.shape[1], xt.shape[1]))  # see residuals_jacobian: never written
    for k in range(thetas.shape[0]):
        residuals_jacobian(xt, EMPTY, np.ascontiguousarray(thetas[k]), r0, code, False, r, jac)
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
    residuals_jacobian(xt, EMPTY, theta, r0, 3, False, out, np.empty((len(theta), xt.shape[1])))
