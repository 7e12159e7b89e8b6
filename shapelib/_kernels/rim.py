"""Compiled angular-gap test of the rim (the kernel of :func:`shapelib.rim.boundary_points`)."""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def _normal3(c00, c01, c02, c11, c12, c22):  # type: ignore[no-untyped-def]
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix.

    The eigenvalue by the trigonometric solution of the characteristic cubic; the vector as
    the largest cross product of two rows of ``C - lambda I`` (they span its orthogonal
    complement).  ``(0, 0, 1)`` for a multiple of the identity.
    """
    q = (c00 + c11 + c22) / 3.0
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    a00 = c00 - q
    a11 = c11 - q
    a22 = c22 - q
    p2 = a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * p1
    if p2 <= 0.0:
        return 0.0, 0.0, 1.0
    pp = math.sqrt(p2 / 6.0)
    det = (a00 * (a11 * a22 - c12 * c12) - c01 * (c01 * a22 - c12 * c02)
           + c02 * (c01 * c12 - a11 * c02))
    r = min(max(0.5 * det / (pp * pp * pp), -1.0), 1.0)
    lam = q + 2.0 * pp * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)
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


@jit
def rim_gaps(x, nb, gap, outward):  # type: ignore[no-untyped-def]
    """Widest empty sector of each point's neighbours in its tangent plane.

    ``gap[i]``: the widest angle (radians) between consecutive neighbours ``x[nb[i, :]]``
    around ``x[i]``, projected onto the plane of their best fit (smallest-eigenvalue
    normal); ``outward[i]``: the unit in-plane direction bisecting it.
    x (N, 3), nb (M, k) int in [0, N) (the point itself excluded) for the first M <= N
    points, gap (M,), outward (M, 3).
    """
    k = nb.shape[1]
    ang = np.empty(k)
    for i in range(nb.shape[0]):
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
        n0, n1, n2 = _normal3(c00, c01, c02, c11, c12, c22)
        # an in-plane basis: e1 = n x (the axis least aligned with n), e2 = n x e1
        if abs(n0) <= abs(n1) and abs(n0) <= abs(n2):
            u0, u1, u2 = 0.0, n2, -n1
        elif abs(n1) <= abs(n2):
            u0, u1, u2 = -n2, 0.0, n0
        else:
            u0, u1, u2 = n1, -n0, 0.0
        s = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        u0 /= s
        u1 /= s
        u2 /= s
        v0 = n1 * u2 - n2 * u1
        v1 = n2 * u0 - n0 * u2
        v2 = n0 * u1 - n1 * u0
        for j in range(k):
            p = nb[i, j]
            a = x[p, 0] - x[i, 0]
            b = x[p, 1] - x[i, 1]
            c = x[p, 2] - x[i, 2]
            ang[j] = math.atan2(a * v0 + b * v1 + c * v2, a * u0 + b * u1 + c * u2)
        srt = np.sort(ang)
        widest = srt[0] + 2.0 * math.pi - srt[k - 1]
        start = srt[k - 1]
        for j in range(k - 1):
            g = srt[j + 1] - srt[j]
            if g > widest:
                widest = g
                start = srt[j]
        mid = start + 0.5 * widest
        cm = math.cos(mid)
        sm = math.sin(mid)
        gap[i] = widest
        outward[i, 0] = cm * u0 + sm * v0
        outward[i, 1] = cm * u1 + sm * v1
        outward[i, 2] = cm * u2 + sm * v2
