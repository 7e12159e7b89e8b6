"""The ``coarse`` level: rotation invariants of the closed-form solid moments of the model."""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln


def _moments_3d(a: np.ndarray, e: np.ndarray, orders: list[tuple[int, int, int]]
                ) -> np.ndarray:
    """``int x^p y^q z^r dV`` over a superellipsoid in its own frame (even p, q, r).

    Nested Dirichlet integrals: with ``al2 = 2/e2`` the x-y section of L^al2-radius ``s`` gives
    ``s^(p+q+2) G2``; the profile ``s^al1 + z^al1 <= 1`` (``al1 = 2/e1``) then gives a Beta
    integral.  ``V = M_000`` agrees with :func:`shapelib.superquadric.volume`.
    """
    al1, al2 = 2.0 / e[0], 2.0 / e[1]
    out = np.empty(len(orders))
    for k, (p, q, r) in enumerate(orders):
        lc2 = (gammaln((p + 1) / al2) + gammaln((q + 1) / al2) - 2 * np.log(al2)
               - gammaln(1 + (p + q + 2) / al2))
        lz = (gammaln((p + q + 2) / al1) + gammaln((r + 1) / al1) - 2 * np.log(al1)
              - gammaln(1 + (p + q + r + 3) / al1))
        out[k] = (8.0 * (p + q + 2) * np.exp(lc2 + lz)
                  * a[0] ** (p + 1) * a[1] ** (q + 1) * a[2] ** (r + 1))
    return out


def _moments_2d(a: np.ndarray, e: np.ndarray, orders: list[tuple[int, int]]) -> np.ndarray:
    """``int x^p y^q dA`` over a superellipse in its own frame (even p, q)."""
    al = 2.0 / e[0]
    out = np.empty(len(orders))
    for k, (p, q) in enumerate(orders):
        out[k] = 4.0 * np.exp(gammaln((p + 1) / al) + gammaln((q + 1) / al) - 2 * np.log(al)
                              - gammaln(1 + (p + q + 2) / al)) * a[0] ** (p + 1) * a[1] ** (q + 1)
    return out


_O3 = [(0, 0, 0), (2, 0, 0), (0, 2, 0), (0, 0, 2), (4, 0, 0), (0, 4, 0), (0, 0, 4),
       (2, 2, 0), (2, 0, 2), (0, 2, 2)]
_O2 = [(0, 0), (2, 0), (0, 2), (4, 0), (0, 4), (2, 2)]


def _coarse_raw_3d(size: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Rotation invariants (7,) of the solid moments of a superellipsoid.

    With ``L`` the covariance (eigenvalues ``l1 >= l2 >= l3``), ``D = L / tr L - I/3`` its
    deviator, ``W`` the 4th-moment tensor of the whitened solid (``z = L^(-1/2) x``) and
    ``N = W_ijkk`` its contraction: ``0.5 log(l2/l1)``, ``0.5 log(l3/l1)``, ``k4 = tr N``
    (Mardia's kurtosis), the largest and smallest eigenvalue of ``N`` over ``k4``,
    ``W : D : D`` and ``N : D`` (these two couple squareness to elongation: a rectangular and
    a rhombic section of equal proportions differ only there).  All are full contractions of
    frame-covariant tensors, hence continuous across every frame ambiguity.
    """
    a = size / np.prod(size) ** (1.0 / 3.0)
    m = _moments_3d(a, eps, _O3)
    m = m / m[0]
    var = m[1:4]
    sd = np.sqrt(var)
    w400, w040, w004 = m[4] / var[0] ** 2, m[5] / var[1] ** 2, m[6] / var[2] ** 2
    w220, w202, w022 = m[7] / (var[0] * var[1]), m[8] / (var[0] * var[2]), m[9] / (var[1] * var[2])
    del sd
    w = np.array([[w400, w220, w202], [w220, w040, w022], [w202, w022, w004]])
    n = w.sum(axis=1)
    k4 = float(n.sum())
    lam = np.sort(var)[::-1]
    dev = var / var.sum() - 1.0 / 3.0
    return np.array([0.5 * np.log(lam[1] / lam[0]), 0.5 * np.log(lam[2] / lam[0]), k4,
                     n.max() / k4, n.min() / k4, dev @ w @ dev, n @ dev])


def _coarse_raw_2d(size: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Rotation invariants (4,) of the solid moments of a superellipse (complex moments).

    With ``z = x + iy`` and ``c_pq = E[z^p conj(z)^q]`` over the solid: ``|c20| / c11``
    (elongation), ``c22 / c11^2`` (radial kurtosis), ``|c40| / c11^2`` (four-fold
    squareness, equal for a square and the same square turned) and ``c40 conj(c20)^2 / c11^4``
    (the sign of squareness relative to the long axis: rectangle against rhombus; it fades to 0
    as the section becomes square-symmetric, where the two are one shape).
    """
    a = size / np.sqrt(np.prod(size))
    m = _moments_2d(a, eps, _O2)
    m = m / m[0]
    x2, y2, x4, y4, x2y2 = m[1], m[2], m[3], m[4], m[5]
    c11 = x2 + y2
    c20 = x2 - y2
    c22 = x4 + 2 * x2y2 + y4
    c40 = x4 - 6 * x2y2 + y4
    return np.array([abs(c20) / c11, c22 / c11**2, abs(c40) / c11**2, c40 * c20**2 / c11**4])
