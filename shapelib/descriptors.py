"""Pose-invariant descriptors of a point set: the data level of the ``-v2`` signature spaces.

Every quantity here is a function of the points alone (no fit, no frame choice): centred on the
(weighted) centroid, scale-free, and invariant to rotation, translation and point order.  Each
is a full contraction of frame-covariant tensors or a function of distances from the centroid,
so none jumps when principal variances cross (the frame ambiguities of :mod:`shapelib.canonical`
never enter).  Sampling noise is the only thing that moves them: each is an average over the
points, with an error of order ``1 / sqrt(N)``.

Blocks of :func:`cloud_descriptors` (3D), in order
----------------------------------------------------
``moments`` (7)
    With ``L`` the covariance (eigenvalues ``l1 >= l2 >= l3``), ``z = L^(-1/2) x`` the whitened
    points and ``W = E[z z^T |z|^2]``: ``0.5 log(l2/l1)``, ``0.5 log(l3/l1)``, ``k4 = tr W``
    (Mardia's kurtosis), ``max`` and ``min`` of ``diag(V^T W V) / k4`` in the principal frame
    (as the coarse level of :mod:`shapelib.signature`, but of the data), ``D : W : D`` and
    ``tr(W D)`` with ``D`` the covariance deviator.
``tensors`` (6)
    ``sum_ijk T_ijk^2`` (Mardia's skewness, ``T = E[z z z]``), ``|E[z |z|^2]|^2``,
    ``sum_ijkl Q_ijkl^2`` (``Q = E[z z z z]``), ``tr W^2``, and with ``H`` the harmonic
    (fully traceless) part of ``Q`` read as a 9 x 9 matrix, ``tr H^2`` and ``tr H^3``.  The
    last is the only odd invariant: it tells a cube (negative) from an octahedron (positive),
    which every quadratic invariant here, the harmonic energies included, leaves nearly
    equal.
``harmonics`` (23)
    Rotation-invariant spherical-harmonic energies of the directions ``u = x / |x|``:
    for degree ``l = 1..8`` and radial weight ``g = (|x| / rms)^k``, ``k = 0, 1, 2``, less
    ``(l, k) = (1, 1)`` (``sum_i |x_i| Y_1m(u_i)`` is the centroid, 0 by construction: what
    would be left is the bias correction, a function of ``N`` alone),
    ``E_lk = 4 pi sum_m |sum_i g_i Y_lm(u_i)|^2 / (sum g)^2`` with the ``i == j`` terms left
    out (an unbiased estimate; 0 for isotropic directions whatever ``N``).  The harmonics come
    from the associated-Legendre recurrences in Cartesian form,
    ``P_l^m(cos t) e^(i m p) ~ Pbar_l^m(u_z) (u_x + i u_y)^m`` with ``Pbar`` a polynomial, so
    the poles need no special care and no special-function library is called.
``radial_moments`` (5)
    ``log E[r^k] / k`` for ``k = -1, 0.5, 1, 3, 4`` with ``r = |x| / rms|x|``.

Distance moments (3D, :func:`distance_moments`, the ``combined-3d-v1`` data level only)
----------------------------------------------------------------------------------------
Moments of the D2 shape distribution (Osada et al. 2002): the distances between points,
divided by their mean.  They are the only pairwise quantity here, so they are kept out of
:func:`cloud_descriptors` (whose 41 entries the ``superquadric-3d-v2`` constants pin).

2D clouds get no descriptors here (the 2D spaces have no data level).
"""

from __future__ import annotations

import functools
from math import factorial

import numpy as np

from .errors import InvalidPointsError

#: Spherical-harmonic degrees and radial powers of the ``harmonics`` block.
SH_DEGREES = tuple(range(1, 9))
SH_POWERS = (0, 1, 2)
#: Powers of the ``radial_moments`` block.
RADIAL_POWERS = (-1.0, 0.5, 1.0, 3.0, 4.0)

#: Powers ``k`` of the mean ``E[d^k]`` of the normalised pairwise distances, then
#: ``E[1 / (d + DISTANCE_SOFTENING)]`` (the short-distance end, softened so that near
#: duplicates do not dominate).
DISTANCE_POWERS = (2.0, 3.0, 4.0, 0.5)
DISTANCE_SOFTENING = 0.05
#: Largest number of points on each side of the pairwise distances: a radius-stratified
#: subset (every k-th point in order of distance from the centroid, so pose and point order
#: do not choose it) keeps the cost at about N x 512 distances.
DISTANCE_ROWS, DISTANCE_COLS = 4096, 512

#: (degree, power) pairs of the ``harmonics`` block, power-major.
_SH_PAIRS = [(deg, k) for k in SH_POWERS for deg in SH_DEGREES if (deg, k) != (1, 1)]
_BLOCK_SIZES = {"moments": 7, "tensors": 6, "harmonics": len(_SH_PAIRS),
                "radial_moments": len(RADIAL_POWERS)}


def descriptor_names() -> list[str]:
    """Names of the entries of :func:`cloud_descriptors`, in order."""
    names = ["m_elong_21", "m_elong_31", "m_kurtosis", "m_kurtosis_axis_max",
             "m_kurtosis_axis_min", "m_squareness_x_elong", "m_kurtosis_x_elong",
             "t_skewness", "t_skew_vector", "t_kurtosis_tensor", "t_trace_w2",
             "t_harmonic4_sq", "t_harmonic4_cubic"]
    names += [f"sh_l{deg}_k{k}" for deg, k in _SH_PAIRS]
    names += [f"rm_k{k:g}" for k in RADIAL_POWERS]
    return names


def n_descriptors() -> int:
    """Length of :func:`cloud_descriptors`."""
    return sum(_BLOCK_SIZES.values())


def harmonic_energies(u: np.ndarray, g: np.ndarray, lmax: int) -> np.ndarray:
    """Unbiased rotation-invariant energies (K, lmax) of weighted unit directions.

    ``E_lk = 4 pi (sum_m |sum_i g_ik Y_lm(u_i)|^2 - sum_i g_ik^2 (2l+1) / (4 pi)) /
    ((sum_i g_ik)^2 - sum_i g_ik^2)`` for ``l = 1..lmax``.

    Parameters
    ----------
    u : (N, 3) float
        Unit vectors.
    g : (N, K) float
        Non-negative weights, one column per energy family.
    """
    from . import _kernels

    g2 = np.sum(g * g, axis=0)
    norm = g.sum(axis=0) ** 2 - g2
    out = np.zeros((g.shape[1], lmax))
    if _kernels.enabled():  # one compiled pass over the points (2.3x the numpy loop below)
        _kernels.harmonic_power(np.ascontiguousarray(u, dtype=float),
                                np.ascontiguousarray(g, dtype=float), lmax, _sh_weights(lmax),
                                out)
    else:
        _harmonic_power_numpy(u, g, lmax, out)
    for deg in range(1, lmax + 1):
        out[:, deg - 1] = 4 * np.pi * (out[:, deg - 1] - g2 * (2 * deg + 1) / (4 * np.pi)) / norm
    return out


@functools.cache
def _sh_weights(lmax: int) -> np.ndarray:
    """``(1 if m == 0 else 2) (2l + 1) / (4 pi) (l - m)! / (l + m)!``, (lmax + 1, lmax + 1);
    built once per ``lmax`` (every fit computes the harmonics); callers must not write it."""
    w = np.zeros((lmax + 1, lmax + 1))
    for deg in range(1, lmax + 1):
        for m in range(deg + 1):
            w[deg, m] = ((1 if m == 0 else 2) * (2 * deg + 1) / (4 * np.pi)
                         * factorial(deg - m) / factorial(deg + m))
    return w  # writable on purpose: a read-only array would be another kernel signature


def _harmonic_power_numpy(u: np.ndarray, g: np.ndarray, lmax: int, out: np.ndarray) -> None:
    """The reference of :func:`shapelib._kernels.harmonic_power` (adds into ``out``)."""
    z = u[:, 2]
    xy = u[:, 0] + 1j * u[:, 1]
    pmm = np.ones_like(z)        # reduced Legendre Pbar_m^m (sign dropped: only |.|^2 counts)
    gc = g.astype(complex)       # g * (u_x + i u_y)^m, one column per energy family
    cols = np.empty((len(z), lmax + 1))
    for m in range(lmax + 1):
        if m > 0:
            pmm = pmm * (2 * m - 1)
            gc = gc * xy[:, None]
        prev, cur = np.zeros_like(z), pmm
        for deg in range(m, lmax + 1):
            if deg > m:  # Pbar_{m-1}^m = 0 makes the first step Pbar_{m+1}^m = (2m+1) z Pbar_m^m
                prev, cur = cur, ((2 * deg - 1) * z * cur - (deg + m - 1) * prev) / (deg - m)
            cols[:, deg] = cur
        lo = max(m, 1)
        f = gc.T @ cols[:, lo:]                   # (K, lmax + 1 - lo) complex, one matmul
        degs = np.arange(lo, lmax + 1)
        nlm2 = np.array([(2 * d + 1) / (4 * np.pi) * factorial(d - m) / factorial(d + m)
                         for d in degs])
        out[:, lo - 1:] += (1 if m == 0 else 2) * nlm2 * (f * f.conj()).real


_EYE = np.eye(3)


def _sym_delta(a: np.ndarray) -> np.ndarray:
    """Symmetrised ``delta (x) a`` of a symmetric (3, 3) ``a``: (3, 3, 3, 3)."""
    e = np.einsum
    return (e("ij,kl->ijkl", _EYE, a) + e("ik,jl->ijkl", _EYE, a) + e("il,jk->ijkl", _EYE, a)
            + e("jk,il->ijkl", _EYE, a) + e("jl,ik->ijkl", _EYE, a)
            + e("kl,ij->ijkl", _EYE, a)) / 6.0


def _harmonic_part(q: np.ndarray) -> np.ndarray:
    """Fully traceless part of a symmetric 4th-order tensor in 3D.

    ``H = Q - 6/7 sym(delta Q') + 3/35 Q'' sym(delta delta)`` with ``Q' = Q_ijkk`` and
    ``Q'' = Q_iikk``.
    """
    q2 = np.einsum("ijkk->ij", q)
    return q - 6.0 / 7.0 * _sym_delta(q2) + 3.0 / 35.0 * np.trace(q2) * _sym_delta(_EYE)


def cloud_descriptors(points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The pose-invariant descriptors (see the module doc) of a 3D point set.

    Parameters
    ----------
    points : (N, 3) float
        Any pose and scale; ``N >= 4`` and not coplanar (callers validate).
    weights : (N,) float, optional
        Non-negative weights (e.g. triangle areas of a mesh); default 1 each.

    Returns
    -------
    (:func:`n_descriptors`,) float
    """
    x = np.asarray(points, dtype=float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    x = x - w @ x
    cov = (x * w[:, None]).T @ x
    lam, vec = np.linalg.eigh(cov)
    lam, vec = np.maximum(lam[::-1], 1e-300), vec[:, ::-1]
    z = (x @ vec) / np.sqrt(lam)
    z2 = z * z
    wmat = (z2 * w[:, None]).T @ z2          # E[z_i^2 z_j^2] in the principal frame
    nvec = wmat.sum(axis=1)                   # diag of E[z z^T |z|^2]
    k4 = float(nvec.sum())
    dev = lam / lam.sum() - 1.0 / 3.0
    moments = [0.5 * np.log(lam[1] / lam[0]), 0.5 * np.log(lam[2] / lam[0]), k4,
               nvec.max() / k4, nvec.min() / k4, dev @ wmat @ dev, nvec @ dev]
    zz = (z[:, :, None] * z[:, None, :]).reshape(len(z), 9)   # z_i z_j per point
    zzw = zz * w[:, None]
    t3 = (zzw.T @ z).reshape(3, 3, 3)         # E[z z z] (matmuls: einsum's loops are slow)
    svec = np.einsum("ijj->i", t3)
    t4 = (zzw.T @ zz).reshape(3, 3, 3, 3)      # E[z z z z]
    wfull = np.einsum("ijkk->ij", t4)
    h = _harmonic_part(t4).reshape(9, 9)
    h2 = h @ h
    tensors = [float(np.sum(t3 * t3)), float(svec @ svec), float(np.sum(t4 * t4)),
               float(np.trace(wfull @ wfull)), float(np.trace(h2)), float(np.sum(h2 * h.T))]
    r = np.linalg.norm(x, axis=1)
    rn = r / np.sqrt(w @ (r * r))
    u = x / np.where(r > 0, r, 1.0)[:, None]
    g = np.stack([w * rn**k for k in SH_POWERS], axis=1)
    sh = harmonic_energies(u, g, max(SH_DEGREES))
    sh = np.array([sh[SH_POWERS.index(k), SH_DEGREES.index(deg)] for deg, k in _SH_PAIRS])
    rmom = [np.log(w @ rn**k) / k for k in RADIAL_POWERS]
    return np.concatenate([moments, tensors, sh, rmom])


def distance_names() -> list[str]:
    """Names of the entries of :func:`distance_moments`, in order."""
    return [f"d2_m{k:g}" for k in DISTANCE_POWERS] + ["d2_inv"]


def distance_moments(points: np.ndarray, weights: np.ndarray | None = None, *,
                     all_pairs: bool = False) -> np.ndarray:
    """Moments of the pairwise distances of a 3D point set, divided by their mean.

    Rows are every ``ceil(N / DISTANCE_ROWS)``-th point and columns every
    ``max(1, N // DISTANCE_COLS)``-th point in order of distance from the (weighted)
    centroid; pairs at distance 0 (a point with itself, duplicates) are left out and each
    pair counts with the product of its points' weights.

    Parameters
    ----------
    points : (N, 3) float
        Any pose and scale; at least two distinct points.
    weights : (N,) float, optional
        Non-negative weights (e.g. triangle areas of a mesh); default 1 each.
    all_pairs : bool
        Use every pair (no subsets): for a symmetric mesh, whose many equal radii would
        let rounding choose the subsets.

    Returns
    -------
    (5,) float
        ``E[d^k]`` for ``k`` in :data:`DISTANCE_POWERS`, then ``E[1 / (d + 0.05)]``, with
        ``d`` the distance over its weighted mean (scale-free).
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) < 2:
        raise InvalidPointsError(f"distance moments need an (N, 3) array of N >= 2 points, "
                                 f"got shape {x.shape}")
    if not np.isfinite(x).all():
        raise InvalidPointsError("distance moments need finite points (NaN or inf found)")
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(x),) or not (np.isfinite(w).all() and (w >= 0).all() and w.sum() > 0):
        raise InvalidPointsError(f"distance moments need {len(x)} finite non-negative "
                                 "weights, not all zero")
    x = x - (w / w.sum()) @ x
    # an exact power-of-two rescale (every distance keeps its bits, up to the same factor)
    # so that the squares and raw fourth powers below can neither overflow nor underflow
    # (taken from the largest coordinate: a radius of 1e-300 or 1e300 would itself)
    e = -int(np.frexp(float(np.abs(x).max()))[1])
    x = np.ldexp(x, e)
    r = np.linalg.norm(x, axis=1)
    order = np.argsort(r, kind="stable")
    rows = order if all_pairs else order[:: -(-len(x) // DISTANCE_ROWS)]
    cols = order if all_pairs else order[:: max(1, len(x) // DISTANCE_COLS)]
    # a point with itself by index (its computed distance is rounding noise), duplicates
    # below 1e-6 of the radius (far above that noise) are left out
    rows, cols = np.ascontiguousarray(rows), np.ascontiguousarray(cols)  # (vectorised loops)
    a, b, wr, wc = x[rows], x[cols], w[rows], w[cols]
    tiny = 1e-6 * float(r.max())
    from . import _kernels

    sums = np.empty((6, len(rows)))
    inv = np.empty(len(rows))
    compiled = _kernels.enabled()  # two compiled passes over the pairs, no matrix
    if compiled:
        _kernels.distance_power_rows(a, b, rows, cols, wc, tiny, sums)
    else:
        d = _distance_power_rows_numpy(a, b, rows, cols, wc, tiny, sums)
    s0, s1, *s = sums @ wr
    if not s0 > 0.0:
        raise InvalidPointsError("distance moments need at least two distinct points")
    if compiled:
        _kernels.distance_inverse_rows(a, b, rows, cols, wc, tiny,
                                       DISTANCE_SOFTENING * s1 / s0, inv)
    else:
        inv = np.where(d > 0.0, 1.0 / (d + DISTANCE_SOFTENING * s1 / s0), 0.0) @ wc
    m = s1 / s0  # the weighted mean distance: E[(d/m)^k] = sum p d^k / (s0 m^k)
    out = [sk / (s0 * m**k) for sk, k in zip(s, DISTANCE_POWERS, strict=True)]
    return np.array(out + [float(inv @ wr) * m / s0])


#: Rows of the pair matrix per block of :func:`_distance_power_rows_numpy` (its six power
#: planes, 6 x 128 x 512 float64, stay in cache).
_DISTANCE_BLOCK = 128


def _distance_power_rows_numpy(a: np.ndarray, b: np.ndarray, ri: np.ndarray, ci: np.ndarray,
                               wc: np.ndarray, tiny: float, out: np.ndarray) -> np.ndarray:
    """The reference of :func:`shapelib._kernels.distance_power_rows` (same sums, same
    ``d``); returns the distances (R, C), 0 where a pair is left out.

    Blocks of rows: the distances of a block, its power planes (products of ``d`` and
    ``d^2``, no ``power`` call) and their column-weighted sums (matrix-vector products).
    """
    nr, nc = len(a), len(b)
    a2, b2 = np.sum(a * a, axis=1), np.sum(b * b, axis=1)
    d = np.empty((nr, nc))
    blk = max(1, min(nr, _DISTANCE_BLOCK))
    planes = np.empty((6, blk, nc))
    for s in range(0, nr, blk):
        e = min(nr, s + blk)
        p = planes[:, : e - s]
        np.add(a2[s:e, None], b2[None, :], out=p[1])
        np.matmul(a[s:e], b.T, out=p[2])
        p[2] *= 2.0
        np.subtract(p[1], p[2], out=p[2])
        np.maximum(p[2], 0.0, out=p[2])
        dd = np.sqrt(p[2], out=d[s:e])
        np.greater(dd, tiny, out=p[0])                 # the kept pairs: 1.0, else 0.0
        p[0][ri[s:e, None] == ci[None, :]] = 0.0
        dd *= p[0]                                     # left-out pairs: d = 0, every power 0
        p[1] = dd
        np.multiply(dd, dd, out=p[2])
        np.multiply(p[2], dd, out=p[3])
        np.multiply(p[2], p[2], out=p[4])
        np.sqrt(dd, out=p[5])
        out[:, s:e] = p @ wc                           # six matrix-vector products
    return d


__all__ = ["cloud_descriptors", "descriptor_names", "distance_moments", "distance_names",
           "harmonic_energies", "n_descriptors"]
