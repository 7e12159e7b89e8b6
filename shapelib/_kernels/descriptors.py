"""Compiled helpers of the descriptors and the noise estimate (no EOF involved)."""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit, jit_fast
from .neighbourhood import scatter3, smallest_eigenvalue3


@jit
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


@jit
def plane_variance(x, nb, out):  # type: ignore[no-untyped-def]
    """Smallest covariance eigenvalue of each neighbourhood (the kernel of
    :func:`shapelib.fit_noise.local_noise`).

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
        if d == 3:
            c00, c01, c02, c11, c12, c22 = scatter3(x, nb, i)
            out[i] = smallest_eigenvalue3(c00 / k, c01 / k, c02 / k, c11 / k, c12 / k, c22 / k)
            continue
        m0 = 0.0
        m1 = 0.0
        for j in range(k):
            p = nb[i, j]
            m0 += x[p, 0]
            m1 += x[p, 1]
        m0 /= k
        m1 /= k
        c00 = 0.0
        c01 = 0.0
        c11 = 0.0
        for j in range(k):
            p = nb[i, j]
            a = x[p, 0] - m0
            b = x[p, 1] - m1
            c00 += a * a
            c01 += a * b
            c11 += b * b
        c00 /= k
        c01 /= k
        c11 /= k
        h = 0.5 * (c00 - c11)
        out[i] = 0.5 * (c00 + c11) - math.sqrt(h * h + c01 * c01)


@jit_fast
def distance_power_rows(a, b, ri, ci, wc, tiny, out):  # type: ignore[no-untyped-def]
    """Column-weighted power sums of each row's pairwise distances (the first pass of
    :func:`shapelib.descriptors.distance_moments`; no distance matrix is formed).

    With ``d_ij = sqrt(max(|a_i|^2 + |b_j|^2 - 2 a_i . b_j, 0))`` (the numpy reference's
    formula) and a pair kept when ``d_ij > tiny`` and ``ri[i] != ci[j]``:
    ``out[k, i] = sum_j wc[j] d_ij^p`` over the kept pairs for ``p = 0, 1, 2, 3, 4, 0.5``
    (powers as products, one square root for ``d^0.5``).  Reassociated within a row so that
    the loop vectorises (several partial sums, as a BLAS matrix-vector product).
    a (R, 3), b (C, 3), ri (R,) int, ci (C,) int, wc (C,), out (6, R).
    """
    b0 = np.ascontiguousarray(b[:, 0])
    b1 = np.ascontiguousarray(b[:, 1])
    b2 = np.ascontiguousarray(b[:, 2])
    bb = (b0 * b0 + b1 * b1) + b2 * b2
    for i in range(a.shape[0]):
        x0 = a[i, 0]
        x1 = a[i, 1]
        x2 = a[i, 2]
        aa = (x0 * x0 + x1 * x1) + x2 * x2
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        s5 = 0.0
        for j in range(b.shape[0]):
            d = math.sqrt(max((aa + bb[j]) - 2.0 * ((x0 * b0[j] + x1 * b1[j]) + x2 * b2[j]),
                              0.0))
            w = wc[j] if (d > tiny) & (ri[i] != ci[j]) else 0.0
            dd = d * d
            s0 += w
            s1 += w * d
            s2 += w * dd
            s3 += w * (dd * d)
            s4 += w * (dd * dd)
            s5 += w * math.sqrt(d)
        out[0, i] = s0
        out[1, i] = s1
        out[2, i] = s2
        out[3, i] = s3
        out[4, i] = s4
        out[5, i] = s5


@jit_fast
def distance_inverse_rows(a, b, ri, ci, wc, tiny, c, out):  # type: ignore[no-untyped-def]
    """``out[i] = sum_j wc[j] / (d_ij + c)`` over the kept pairs of
    :func:`distance_power_rows` (its second pass: ``c`` needs the mean distance).
    a (R, 3), b (C, 3), ri (R,) int, ci (C,) int, wc (C,), out (R,).
    """
    b0 = np.ascontiguousarray(b[:, 0])
    b1 = np.ascontiguousarray(b[:, 1])
    b2 = np.ascontiguousarray(b[:, 2])
    bb = (b0 * b0 + b1 * b1) + b2 * b2
    for i in range(a.shape[0]):
        x0 = a[i, 0]
        x1 = a[i, 1]
        x2 = a[i, 2]
        aa = (x0 * x0 + x1 * x1) + x2 * x2
        s = 0.0
        for j in range(b.shape[0]):
            d = math.sqrt(max((aa + bb[j]) - 2.0 * ((x0 * b0[j] + x1 * b1[j]) + x2 * b2[j]),
                              0.0))
            w = wc[j] if (d > tiny) & (ri[i] != ci[j]) else 0.0
            s += w / (d + c)
        out[i] = s
