"""Compiled angular-gap test of the rim (the kernel of :func:`shapelib.rim.boundary_points`)."""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .neighbourhood import scatter3, smallest_eigenvector3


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
        c00, c01, c02, c11, c12, c22 = scatter3(x, nb, i)
        n0, n1, n2 = smallest_eigenvector3(c00, c01, c02, c11, c12, c22)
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
