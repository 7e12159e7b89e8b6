"""The ``coarse`` level: rotation invariants of the closed-form solid moments of the model."""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

from ..octant import octant_triangles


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
    return _invariants_3d(_moments_3d(a, eps, _O3))


def _invariants_3d(m: np.ndarray) -> np.ndarray:
    """The seven invariants of :func:`_coarse_raw_3d` from the moments ``m`` (10,) of a
    measure symmetric under the axis sign flips of its frame, in the order of ``_O3``."""
    m = m / m[0]
    var = m[1:4]
    w400, w040, w004 = m[4] / var[0] ** 2, m[5] / var[1] ** 2, m[6] / var[2] ** 2
    w220, w202, w022 = m[7] / (var[0] * var[1]), m[8] / (var[0] * var[2]), m[9] / (var[1] * var[2])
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


# Dunavant's symmetric 6-point rule on a triangle (barycentric points, weights summing to 1):
# exact for polynomials of degree 4, so the order-2 and order-4 moments of a flat triangle are
# exact and those of the surface are exact for its triangulation.
_TRI_A, _TRI_B = 0.445948490915965, 0.091576213509771
_TRI_BARY = np.array([[1 - 2 * _TRI_A, _TRI_A, _TRI_A], [_TRI_A, 1 - 2 * _TRI_A, _TRI_A],
                      [_TRI_A, _TRI_A, 1 - 2 * _TRI_A], [1 - 2 * _TRI_B, _TRI_B, _TRI_B],
                      [_TRI_B, 1 - 2 * _TRI_B, _TRI_B], [_TRI_B, _TRI_B, 1 - 2 * _TRI_B]])
_TRI_W = np.array([0.223381589678011] * 3 + [0.109951743655322] * 3)

#: Grid steps per octant of the triangulation whose area moments :func:`_surface_raw_3d`
#: integrates (its invariants are then within 1e-4 of a 400-step grid's, exponents 0.1-1.9).
SURFACE_RESOLUTION = 48


def cloud_invariants(x: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """The seven coarse invariants of :func:`_coarse_raw_3d`, of a weighted point set (7,).

    The same contractions as of a fitted solid, with the expectations taken over points ``x``
    (N, 3) with weights ``w`` (N,) (default equal): covariance ``L`` (eigenvalues
    ``l1 >= l2 >= l3``, eigenvectors ``V``), whitened ``z = (x - c) V diag(l)^(-1/2)``,
    ``W_ijkl = E[z_i z_j z_k z_l]``, ``N = W_ijkk``, ``D = diag(l) / sum(l) - I/3``:
    ``0.5 log(l2/l1)``, ``0.5 log(l3/l1)``, ``tr N``, ``eig_max(N) / tr N``,
    ``eig_min(N) / tr N``, ``W_iijj D_ii D_jj`` and ``N_ii D_ii``.  Scale free, invariant to
    rotation and translation.
    """
    x = np.asarray(x, float)
    w = np.full(len(x), 1.0 / len(x)) if w is None else np.asarray(w, float) / np.sum(w)
    y = x - w @ x
    cov = (y * w[:, None]).T @ y
    lam, vec = np.linalg.eigh(cov)
    lam, vec = lam[::-1], vec[:, ::-1]
    z = (y @ vec) / np.sqrt(lam)
    zz = z[:, :, None] * z[:, None, :]  # (N, 3, 3)
    sq = z * z
    w2 = (sq * w[:, None]).T @ sq  # W_iijj
    nmat = np.einsum("n,nij,n->ij", w, zz, sq.sum(axis=1))  # N_ij = W_ijkk
    k4 = float(np.trace(nmat))
    ev = np.linalg.eigvalsh(nmat)
    dev = lam / lam.sum() - 1.0 / 3.0
    return np.array([0.5 * np.log(lam[1] / lam[0]), 0.5 * np.log(lam[2] / lam[0]), k4,
                     ev[-1] / k4, ev[0] / k4, dev @ w2 @ dev, np.diag(nmat) @ dev])


def _surface_moments_3d(a: np.ndarray, e: np.ndarray, n: int) -> np.ndarray:
    """Area moments ``int x^p y^q z^r dA`` (orders ``_O3``) of a superellipsoid's surface.

    One octant (the surface is symmetric under the axis sign flips), triangulated on an
    ``n`` x ``n`` grid of ``eta``, ``omega`` in [0, pi/2], each flat triangle integrated
    exactly by the degree-4 rule (times 8 for the octants).
    """
    tri, area = octant_triangles(a, e, n)
    q = np.einsum("qk,fkd->fqd", _TRI_BARY, tri)  # (F, 6, 3) quadrature points
    wq = area[:, None] * _TRI_W[None, :]
    x2 = q * q
    out = np.empty(len(_O3))
    for k, (pp, qq, rr) in enumerate(_O3):
        out[k] = 8.0 * np.sum(wq * x2[..., 0] ** (pp // 2) * x2[..., 1] ** (qq // 2)
                              * x2[..., 2] ** (rr // 2))
    return out


def _surface_raw_3d(size: np.ndarray, eps: np.ndarray,
                    resolution: int = SURFACE_RESOLUTION) -> np.ndarray:
    """The seven coarse invariants (:func:`_invariants_3d`) of a superellipsoid's *surface*.

    The moments are those of the surface (area) measure instead of the solid
    (:func:`_surface_moments_3d`, a fixed triangulation integrated exactly): deterministic
    and a continuous function of the sizes and exponents.  Surface samples of the data have
    the same expectations (:func:`cloud_invariants`), so wherever a model fits the data its
    surface invariants are pinned by the data; those of its solid also depend on how the
    model fills the interior (its exponents), which the data of a shape that is no
    superquadric leave loose.
    """
    a = np.asarray(size, float) / np.prod(size) ** (1.0 / 3.0)
    return _invariants_3d(_surface_moments_3d(a, np.asarray(eps, float), int(resolution)))
