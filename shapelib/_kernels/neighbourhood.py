"""Neighbourhood covariance and its smallest eigenpair (shared by the noise and rim kernels).

A point's k neighbours ``x[nb[i, :]]`` give a 3x3 covariance whose smallest eigenvalue is the
mean squared distance to their best-fit plane (:func:`shapelib.fit_noise.local_noise`) and
whose smallest eigenvector is that plane's normal (:func:`shapelib.rim.boundary_points`).
Both kernels inline these helpers, so each keeps one loop over its points.
"""

from __future__ import annotations

import math

from ._jit import inline


@inline
def scatter3(x, nb, i):  # type: ignore[no-untyped-def]
    """Scatter matrix (sum, not divided by k) of the neighbours of point ``i`` about their mean.

    x (N, 3), nb (M, k) int; returns ``(c00, c01, c02, c11, c12, c22)``.
    """
    k = nb.shape[1]
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    for j in range(k):
        p = nb[i, j]
        m0 += x[p, 0]
        m1 += x[p, 1]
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
        c = x[p, 2] - m2
        c00 += a * a
        c01 += a * b
        c02 += a * c
        c11 += b * b
        c12 += b * c
        c22 += c * c
    return c00, c01, c02, c11, c12, c22


@inline
def smallest_eigenvalue3(c00, c01, c02, c11, c12, c22):  # type: ignore[no-untyped-def]
    """Smallest eigenvalue of a symmetric 3x3 matrix: the trigonometric solution of its
    characteristic cubic.

    Accurate to rounding (~1e-15 of the largest eigenvalue) except where the two smallest
    eigenvalues coincide, where the double root costs half the digits (~1e-8).  The common
    value for a multiple of the identity.
    """
    q = (c00 + c11 + c22) / 3.0
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    a00 = c00 - q
    a11 = c11 - q
    a22 = c22 - q
    p2 = a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * p1
    if p2 <= 0.0:
        return q
    pp = math.sqrt(p2 / 6.0)
    det = (a00 * (a11 * a22 - c12 * c12) - c01 * (c01 * a22 - c12 * c02)
           + c02 * (c01 * c12 - a11 * c02))
    r = min(max(0.5 * det / (pp * pp * pp), -1.0), 1.0)
    return q + 2.0 * pp * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)


@inline
def smallest_eigenvector3(c00, c01, c02, c11, c12, c22):  # type: ignore[no-untyped-def]
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix.

    The largest cross product of two rows of ``C - lambda I`` (they span the eigenvector's
    orthogonal complement); ``(0, 0, 1)`` when every such product vanishes (a multiple of the
    identity).
    """
    lam = smallest_eigenvalue3(c00, c01, c02, c11, c12, c22)
    r0 = (c00 - lam, c01, c02)
    r1 = (c01, c11 - lam, c12)
    r2 = (c02, c12, c22 - lam)
    best = -1.0
    n0 = 0.0
    n1 = 0.0
    n2 = 1.0
    for a, b in ((r0, r1), (r0, r2), (r1, r2)):
        x = a[1] * b[2] - a[2] * b[1]
        y = a[2] * b[0] - a[0] * b[2]
        z = a[0] * b[1] - a[1] * b[0]
        s = x * x + y * y + z * z
        if s > best:
            best, n0, n1, n2 = s, x, y, z
    s = math.sqrt(best)
    if s <= 0.0:
        return 0.0, 0.0, 1.0
    return n0 / s, n1 / s, n2 / s
