"""Pose-invariant, multi-resolution shape signatures: the vectors the index stores.

A signature is a 1-D float32 vector of fixed length per *signature space*; plain Euclidean
distance between two signatures of one space is the shape distance (every offset and weight is
built into the vector and fixed by the space's version).  Signatures are invariant to rotation,
translation, point order and sampling density, and to scale by default (the sizes are kept
apart in :func:`scale_features`).

Levels (coarse to fine)
-----------------------
Each space's vector is a sequence of levels, each a leading part of the next
(``signature_spaces()[name]["levels"]`` gives their end offsets):

``coarse``
    The plain superquadric *shape*: rotation invariants of the closed-form solid moments of
    the fitted model (orders 2 and 4).  Invariants of the surface itself, not of its
    parameters, so two parameter sets that draw (nearly) the same surface -- axis swaps,
    permutations at equal exponents, the square/diamond pi/4 pair (see
    :mod:`shapelib.canonical`) -- get (nearly) the same components, with no frame choice.
    The coarse block of every space of one dimension is the same function, so a coarse query
    matches fine entries on their leading components (for extended models it is computed from
    the representative superquadric: same sizes, exponents the mean of the exponent functions).
``model`` (extended spaces only)
    The exponent functions resampled at fixed angles in the canonical frame and symmetrised
    over the frame's flip group, so fits with different numbers of control points compare.
``fine``
    The residual profile: how the data deviate from the fitted model.  With
    ``lr = log(|p| / r_model(p/|p|))`` the log radial ratio of each point (``(e1/2) log F``):
    4 quantiles of ``lr`` (5, 25, 75, 95 %), then per direction region the fraction of points
    (3D only), the mean and the RMS of ``lr``.  Regions are taken in the model frame, folded
    by the axis sign flips (the model's own symmetry): 3D has 7 (caps within 30 degrees of
    each size-sorted axis, three edge bands, the corner), 2D 6 sectors of 15 degrees.  Region
    statistics are blended smoothly across frame ambiguities (near-equal sizes, the pi/4
    square/diamond pair) so they stay continuous.  It needs the data:
    :func:`attach_residuals` (or ``signature(..., points=...)``) computes it and stores it in
    ``result.metrics["residual_profile"]``; a bare parameter set has residual zero (the model
    *is* the surface) and the model's own area fractions.

Standardisation: every component is ``weight * (raw - offset) / spread`` with constants of the
space version: coarse offsets and spreads are the mean and standard deviation over random
shapes (semi-axes log-uniform over a 4:1 range, exponents uniform in [0.1, 1.9]); fine ones
over reference collections of fits (3D: the PSB training split; 2D: the Momocs outlines; no
labels used).  The fine block has weight 1 in 3D and 0.5 in 2D.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import gammaln

from .descriptors import cloud_descriptors, descriptor_names
from .errors import InvalidParameterError
from .params import SuperquadricParams

# ----------------------------------------------------------------------------- constants

#: Quantile levels of the log radial ratio in the residual block.
RESIDUAL_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)



@dataclass(frozen=True)
class SignatureSpace:
    """A named, versioned signature space.

    Attributes
    ----------
    name : str
        E.g. ``"superquadric-3d-v1"``.
    version : int
    model : str
        ``"superquadric"``, ``"superellipse"`` or ``"extended"``.
    spatial_dim : int
    components : tuple of str
        One name per vector component.
    description : str
    levels : dict of str -> int
        End offset of each level (``coarse``, [``model``,] ``fine``).
    offset, spread, weight : (dim,) float
        Standardisation ``weight * (raw - offset) / spread``.
    projection : str, optional
        Name of the fixed linear map that makes the raw ``data`` level from the cloud
        descriptors (``"superquadric-3d-v2"``: :mod:`shapelib._signature_v2`).
    """

    name: str
    version: int
    model: str
    spatial_dim: int
    components: tuple[str, ...]
    description: str
    levels: dict[str, int]
    offset: np.ndarray = field(repr=False)
    spread: np.ndarray = field(repr=False)
    weight: np.ndarray = field(repr=False)
    projection: str | None = None

    @property
    def dim(self) -> int:
        """Vector length."""
        return len(self.components)

    def public(self) -> dict[str, Any]:
        """The JSON-ready description listed by :func:`signature_spaces`."""
        return {"name": self.name, "dim": self.dim, "version": self.version,
                "model": self.model, "spatial_dim": self.spatial_dim,
                "components": list(self.components), "description": self.description,
                "levels": dict(self.levels)}


# ----------------------------------------------------------------------------- solid moments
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


# ----------------------------------------------------------------------------- residuals
#: Cosine of the cap half-angle around each model axis (30 degrees) and the smallest
#: normalised component below which a direction is on an edge band (3D octant regions).
_CAP_COS = float(np.cos(np.radians(30.0)))
_EDGE_MIN = 0.35
#: Number of equal angular sectors of the folded quadrant (2D).
_N_SECTORS = 6
_N_REGIONS_3D = 7


def _regions(u: np.ndarray) -> np.ndarray:
    """Region index (N,) of folded, size-normalised directions ``u`` (N, d), ``u >= 0``.

    3D (7 regions, axes sorted by size, largest first): 0-2 the caps within 30 degrees of axis
    k; 3-5 the edge bands whose smallest normalised component (axis k - 3) is below 0.35;
    6 the corner region.  2D: 6 sectors of 15 degrees of ``atan2(u_y, u_x)``.
    """
    nrm = np.linalg.norm(u, axis=1, keepdims=True)
    un = u / np.where(nrm > 0, nrm, 1.0)
    if u.shape[1] == 2:
        ang = np.arctan2(un[:, 1], un[:, 0])
        return np.minimum((ang / (np.pi / 2) * _N_SECTORS).astype(int), _N_SECTORS - 1)
    srt = np.sort(un, axis=1)
    reg = np.full(len(u), 6)
    edge = srt[:, 0] < _EDGE_MIN
    reg[edge] = 3 + np.argmin(un[edge], axis=1)
    cap = srt[:, 2] > _CAP_COS
    reg[cap] = np.argmax(un[cap], axis=1)
    return reg


def _n_regions(dim: int) -> int:
    return _N_REGIONS_3D if dim == 3 else _N_SECTORS


def _axis_order(size: np.ndarray) -> np.ndarray:
    return np.argsort(-np.asarray(size), kind="stable")


def _smoothstep(x: float, lo: float, hi: float) -> float:
    t = min(max((x - lo) / (hi - lo), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


#: Section ratios ``a_small / a_large`` over which the fine level blends a size-sorted axis
#: pair's two orders (0 below, half-half at equality), and over which -- for section
#: exponents above 1 -- it blends in the pi/4-turned (square) frame.
_SWAP_BLEND = (0.85, 1.0)
_PI4_RATIO = (0.85, 0.95)
_PI4_EPS = (1.0, 1.2)


def _region_sums(p: np.ndarray, lr: np.ndarray, size: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-region sums (3, R) of ``w``, ``w lr`` and ``w lr^2`` (object-frame points ``p``)."""
    order = _axis_order(size)
    reg = _regions(np.abs(p[:, order]) / size[order])
    nreg = _n_regions(p.shape[1])
    return np.stack([np.bincount(reg, weights=w, minlength=nreg),
                     np.bincount(reg, weights=w * lr, minlength=nreg),
                     np.bincount(reg, weights=w * lr * lr, minlength=nreg)])


def _swap_perm(dim: int, k: int) -> np.ndarray:
    """Region permutation exchanging size-sorted axes k and k + 1 (2D: mirror of sectors)."""
    if dim == 2:
        return np.arange(_N_SECTORS)[::-1].copy()
    perm = np.arange(_N_REGIONS_3D)
    perm[[k, k + 1]] = perm[[k + 1, k]]
    perm[[3 + k, 4 + k]] = perm[[4 + k, 3 + k]]
    return perm


def _blended_sums(params: SuperquadricParams, p: np.ndarray, lr: np.ndarray,
                  w: np.ndarray) -> np.ndarray:
    """Region sums made continuous across the model's frame ambiguities.

    Two things would make the region statistics jump between fits that draw nearly the same
    surface: (1) the size order of two near-equal semi-axes, and (2) the pi/4 pair (a square
    section with exponent ``e`` and the diamond with ``2 - e`` turned by pi/4, see
    :mod:`shapelib.canonical`).  (2) is met by blending in the statistics taken in the turned
    frame (with the square's sizes) as the section becomes square-symmetric and its exponent
    exceeds 1; (1) by mixing each adjacent size-sorted pair's two orders as the pair's ratio
    approaches 1 (half-half at equality).  Both weights are smooth in the parameters.
    """
    from .canonical import _log_section_area

    dim = params.dim
    size = params.size
    sums = _region_sums(p, lr, size, w)
    ratio = float(min(size[0], size[1]) / max(size[0], size[1]))
    e_sec = float(params.eps[-1])
    wt = _smoothstep(ratio, *_PI4_RATIO) * _smoothstep(e_sec, *_PI4_EPS)
    if wt > 0.0:
        e_alt = 2.0 - e_sec
        s = float(np.exp(0.5 * (_log_section_area(e_sec) - _log_section_area(e_alt))))
        c = np.sqrt(0.5)
        turn = np.array([[c, -c], [c, c]])
        p_alt = p.copy()
        p_alt[:, :2] = p[:, :2] @ turn
        size_alt = size.copy()
        size_alt[:2] = np.sqrt(size[0] * size[1]) * s
        sums = (1.0 - wt) * sums + wt * _region_sums(p_alt, lr, size_alt, w)
    srt = np.sort(size)[::-1]
    for k in range(dim - 1):
        m = 0.5 * _smoothstep(float(srt[k + 1] / srt[k]), *_SWAP_BLEND)
        if m > 0.0:
            sums = (1.0 - m) * sums + m * sums[:, _swap_perm(dim, k)]
    return sums


def _profile_from(params: SuperquadricParams, p: np.ndarray, lr: np.ndarray,
                  w: np.ndarray) -> np.ndarray:
    """Assemble the raw profile from object-frame points, log radial ratios and weights."""
    w = w / w.sum()
    sums = _blended_sums(params, p, lr, w)
    cnt = sums[0]
    safe = np.maximum(cnt, 1e-12)
    mean = np.where(cnt > 0, sums[1] / safe, 0.0)
    rms = np.where(cnt > 0, np.sqrt(np.maximum(sums[2], 0.0) / safe), 0.0)
    q = _weighted_quantiles(lr, w, RESIDUAL_QUANTILES)
    return np.concatenate([q, cnt, mean, rms])


def _weighted_quantiles(v: np.ndarray, w: np.ndarray, qs: tuple[float, ...]) -> np.ndarray:
    if np.all(v == 0):
        return np.zeros(len(qs))
    order = np.argsort(v, kind="stable")
    cw = np.cumsum(w[order])
    cw /= cw[-1]
    return np.interp(np.asarray(qs), cw - 0.5 * w[order] / w.sum(), v[order])


def residual_profile(params: SuperquadricParams, points: Any) -> np.ndarray:
    """Raw residual profile of data about a fitted plain model (the ``fine`` level, unscaled).

    Parameters
    ----------
    params : SuperquadricParams
        The fitted model (world frame).
    points : (N, d) array_like
        The data it was fitted to (world frame).

    Returns
    -------
    (len(RESIDUAL_QUANTILES) + 3 * R [+ n_descriptors()],) float
        Quantiles of the log radial ratio ``lr = log(|p| / r_model)`` (``= (e/2) log F``,
        ``e = e1`` in 3D); then for each of the ``R`` direction regions (7 in 3D, 6 in 2D, see
        :func:`_regions`) the fraction of points, the mean of ``lr`` and its RMS (blended
        across frame ambiguities, see :func:`_blended_sums`).  In 3D the pose-invariant
        descriptors of the points themselves follow
        (:func:`shapelib.descriptors.cloud_descriptors`, the raw data level of
        ``superquadric-3d-v2``); profiles stored before they existed end after the residual
        entries, and still serve the ``-v1`` spaces.
    """
    from .superquadric import log_implicit, to_object

    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != params.dim or len(x) < 1:
        raise InvalidParameterError(
            f"points must be an (N, {params.dim}) array, got shape {x.shape}")
    p = to_object(params, x)
    lr = 0.5 * params.eps[0] * log_implicit(p, params.size, params.eps, derivatives=False).lf
    prof = _profile_from(params, p, lr, np.ones(len(x)))
    if params.dim == 3:
        prof = np.concatenate([prof, cloud_descriptors(x)])
    return prof


def _model_profile(params: SuperquadricParams) -> np.ndarray:
    """Residual profile of the model's own surface: zero residual, area fraction per region."""
    from .superquadric import mesh, polyline

    canon = SuperquadricParams(size=params.size, eps=params.eps)
    if params.dim == 3:
        m = mesh(canon, _MODEL_RESOLUTION)
        pts, wts = m.triangles_center, m.area_faces
        return np.concatenate([_profile_from(canon, pts, np.zeros(len(pts)), wts),
                               cloud_descriptors(pts, wts)])
    line = polyline(canon, 8 * _MODEL_RESOLUTION)
    nxt = np.roll(line, -1, axis=0)
    pts, wts = 0.5 * (line + nxt), np.linalg.norm(nxt - line, axis=1)
    return _profile_from(canon, pts, np.zeros(len(pts)), wts)


#: Mesh resolution of the model-surface area fractions used for bare parameter sets.
_MODEL_RESOLUTION = 48


def _region_names(dim: int) -> list[str]:
    if dim == 3:
        return ["cap1", "cap2", "cap3", "edge1", "edge2", "edge3", "corner"]
    return [f"sector{k}" for k in range(_N_SECTORS)]


def _fine_names(dim: int) -> list[str]:
    """Names of every entry of :func:`residual_profile`, in order."""
    q = [f"lr_q{int(round(100 * t)):02d}" for t in RESIDUAL_QUANTILES]
    regs = _region_names(dim)
    names = q + [f"frac_{r}" for r in regs] + [f"lr_mean_{r}" for r in regs] + [
        f"lr_rms_{r}" for r in regs]
    return names + (descriptor_names() if dim == 3 else [])


def _n_residual(dim: int) -> int:
    """Entries of the profile before the cloud descriptors (all of it in 2D)."""
    return len(RESIDUAL_QUANTILES) + 3 * _n_regions(dim)


_COARSE_NAMES = {
    3: ["elong_21", "elong_31", "kurtosis", "kurtosis_axis_max", "kurtosis_axis_min",
        "squareness_x_elong", "kurtosis_x_elong"],
    2: ["elong", "radial_kurtosis", "fourfold", "fourfold_x_elong"],
}


# ----------------------------------------------------------------------------- constants v1
# Coarse block: mean and standard deviation of the raw invariants over 20,000 random shapes
# (semi-axes log-uniform in [0.25, 1], exponents uniform in [0.1, 1.9]; seed 12345).
_COARSE_OFFSET = {
    3: np.array([-0.35615, -0.70934, 10.91934, 0.33526, 0.3314, 0.16445, 0.00004]),
    2: np.array([0.39513, 1.49796, 0.54044, 0.17941]),
}
_COARSE_SPREAD = {
    3: np.array([0.27292, 0.32114, 0.13143, 0.00169, 0.0017, 0.1331, 0.01059]),
    2: np.array([0.24272, 0.14864, 0.40127, 0.27411]),
}
# Fine block: mean and standard deviation of each raw residual-profile entry over a reference
# collection of fits (3D: the 904 PSB training models; 2D: the 968 Momocs outlines), to 2
# significant digits.
# Only the scale of each component is taken from the data; no labels are used.
_FINE_OFFSET = {
    3: np.array([-0.41, -0.14, -0.022, 0.054, 0.16, 0.11, 0.086, 0.1, 0.13, 0.15, 0.16, 0.27,
                 -0.072, -0.065, -0.043, -0.064, -0.066, -0.08, -0.067, 0.2, 0.18, 0.17, 0.18,
                 0.19, 0.21, 0.2]),
    2: np.array([-0.2, -0.077, 0.0021, 0.04, 0.08, 0.13, 0.17, 0.22, 0.2, 0.15, 0.12, -0.02,
                 -0.023, -0.03, -0.021, -0.014, -0.021, 0.077, 0.086, 0.095, 0.079, 0.06,
                 0.062]),
}
_FINE_SPREAD = {
    3: np.array([0.26, 0.091, 0.031, 0.026, 0.099, 0.092, 0.072, 0.1, 0.081, 0.084, 0.093, 0.084,
                 0.2, 0.18, 0.13, 0.12, 0.11, 0.15, 0.1, 0.21, 0.2, 0.16, 0.15, 0.15, 0.17,
                 0.14]),
    2: np.array([0.22, 0.062, 0.026, 0.021, 0.043, 0.072, 0.052, 0.088, 0.087, 0.062, 0.083,
                 0.062, 0.054, 0.04, 0.039, 0.049, 0.064, 0.1, 0.098, 0.091, 0.078, 0.083,
                 0.11]),
}
#: Raw residual-profile entries kept in each plain space (indices into residual_profile).
_FINE_KEEP = {
    # 3D: every entry but the median quantile (which a least-squares fit holds near 0)
    3: [0, 1, 3, 4, *range(5, 5 + 3 * _N_REGIONS_3D)],
    # 2D: no sector fractions -- they follow the fitted angle, and at 1 % noise their jitter
    # cost 6 % of the invariance benchmark's nearest-neighbour hits for no retrieval gain
    2: [0, 1, 3, 4, *range(5 + _N_SECTORS, 5 + 3 * _N_SECTORS)],
}
#: Weight of the fine block relative to the coarse one.  2D: 0.5, because the 2D coarse block
#: has only 4 components (measured: at 1.0 the residual jitter of fits at 1 % noise starts to
#: compete with the coarse distances between distinct shapes; outline retrieval is unchanged).
_FINE_WEIGHT = {3: 1.0, 2: 0.5}

#: Fixed angles at which extended exponent functions are resampled (folded, radians).
_ETA_SAMPLES = np.radians([0.0, 22.5, 45.0, 67.5, 90.0])
_OMEGA_SAMPLES = np.radians([0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0])
_THETA_SAMPLES = _OMEGA_SAMPLES
#: One unit of the extended ``model`` level, in exponent units.
_EXPONENT_UNIT = 0.1


def _build_spaces() -> dict[str, SignatureSpace]:
    spaces: dict[str, SignatureSpace] = {}
    for dim, model in ((3, "superquadric"), (2, "superellipse")):
        cn = _COARSE_NAMES[dim]
        keep = _FINE_KEEP[dim]
        fn = [_fine_names(dim)[i] for i in keep]
        k0 = len(cn)
        off = np.concatenate([_COARSE_OFFSET[dim], _FINE_OFFSET[dim][keep]])
        spr = np.concatenate([_COARSE_SPREAD[dim], _FINE_SPREAD[dim][keep]])
        wt = np.concatenate([np.ones(k0), np.full(len(fn), _FINE_WEIGHT[dim])])
        plain = SignatureSpace(
            name=f"{model}-{dim}d-v1", version=1, model=model, spatial_dim=dim,
            components=tuple(cn + fn),
            description=(
                f"Plain {model} ({dim}D). coarse: {k0} rotation invariants of the fitted "
                "model's solid moments (scale-free); fine: the residual profile of the data "
                "about the model (quantiles of the log radial ratio, and "
                + ("the fraction of points, " if dim == 3 else "")
                + "the mean and RMS log radial ratio per direction region). Each component "
                "standardised; Euclidean distance is the shape distance."),
            levels={"coarse": k0, "fine": k0 + len(fn)}, offset=off, spread=spr, weight=wt)
        spaces[plain.name] = plain
        if dim == 3:
            mn = ([f"f_eta_{int(round(np.degrees(t)))}" for t in _ETA_SAMPLES]
                  + [f"g_omega_{int(round(np.degrees(t)))}" for t in _OMEGA_SAMPLES])
        else:
            mn = [f"g_theta_{int(round(np.degrees(t)))}" for t in _THETA_SAMPLES]
        km = len(mn)
        ext = SignatureSpace(
            name=f"extended-{dim}d-v1", version=1, model="extended", spatial_dim=dim,
            components=tuple(cn + mn + fn),
            description=(
                f"Extended superquadric ({dim}D). coarse: as {plain.name}, computed from the "
                "representative superquadric (the fit's sizes, exponents the mean of the "
                "exponent functions); model: the exponent functions minus their mean, "
                "resampled at fixed folded angles and averaged over the frame's flip group, "
                f"in units of {_EXPONENT_UNIT}; fine: as {plain.name}, about the "
                "representative superquadric."),
            levels={"coarse": k0, "model": k0 + km, "fine": k0 + km + len(fn)},
            offset=np.concatenate([_COARSE_OFFSET[dim], np.zeros(km), off[k0:]]),
            spread=np.concatenate([_COARSE_SPREAD[dim], np.full(km, _EXPONENT_UNIT),
                                   spr[k0:]]),
            weight=np.concatenate([np.ones(k0 + km), wt[k0:]]))
        spaces[ext.name] = ext
    v2 = _build_v2()
    spaces[v2.name] = v2
    for s in spaces.values():
        for arr in (s.offset, s.spread, s.weight):
            arr.setflags(write=False)
    return spaces


#: Weight of the ``superquadric-3d-v2`` data level against its coarse level (whose components
#: are the v1 coarse ones, unchanged).  The data components have unit within-shape variance
#: at the calibration's noise level; the coarse ones vary across PSB models with a standard
#: deviation of 1-2.4 and jump between fit basins on ill-fitting shapes.  3 was chosen by
#: looking at PSB retrieval, the invariance benchmark and the real scans (in sample): at 1.5
#: two molar scans stop finding themselves; at 6 the coarse level barely counts.
DATA_WEIGHT = 3.0
#: Length of the ``superquadric-3d-v2`` data level.
_N_DATA = 25


def _build_v2() -> SignatureSpace:
    """``superquadric-3d-v2``: the v1 coarse level, then the projected cloud descriptors."""
    cn = _COARSE_NAMES[3]
    k0 = len(cn)
    dn = [f"shape_{k:02d}" for k in range(_N_DATA)]
    return SignatureSpace(
        name="superquadric-3d-v2", version=2, model="superquadric", spatial_dim=3,
        components=tuple(cn + dn),
        description=(
            f"Plain superquadric (3D). coarse: the {k0} rotation invariants of the fitted "
            "model's solid moments, exactly as superquadric-3d-v1; data: "
            f"{_N_DATA} linear combinations of 41 pose-invariant descriptors of the points "
            "themselves (moment invariants of orders 2-4, spherical-harmonic energies of "
            "the directions from the centroid, radial moments; shapelib.descriptors), "
            "standardised and projected on the directions that best separate different "
            "shapes from resampled copies of one shape (no labels used), ordered by that "
            f"ratio and weighted {DATA_WEIGHT:g}. The residual profile is not used: on "
            "real collections the fit's basin, hence the profile, moves with the input's "
            "orientation and sampling."),
        levels={"coarse": k0, "data": k0 + _N_DATA},
        offset=np.concatenate([_COARSE_OFFSET[3], np.zeros(_N_DATA)]),
        spread=np.concatenate([_COARSE_SPREAD[3], np.ones(_N_DATA)]),
        weight=np.concatenate([np.ones(k0), np.full(_N_DATA, DATA_WEIGHT)]),
        projection="superquadric-3d-v2")


_SPACES: dict[str, SignatureSpace] | None = None


def _spaces() -> dict[str, SignatureSpace]:
    global _SPACES
    if _SPACES is None:
        _SPACES = _build_spaces()
    return _SPACES


def signature_spaces() -> dict[str, dict[str, Any]]:
    """Every signature space: name -> {"name", "dim", "version", "model", "spatial_dim",
    "components", "description", "levels"}."""
    return {name: s.public() for name, s in sorted(_spaces().items())}


def get_space(name: str) -> SignatureSpace:
    """The :class:`SignatureSpace` called ``name``."""
    try:
        return _spaces()[name]
    except KeyError:
        raise InvalidParameterError(
            f"space must be one of {', '.join(sorted(_spaces()))}; got {name!r}") from None


# ----------------------------------------------------------------------------- dispatch
def _unpack(obj: Any) -> tuple[Any, Any | None]:
    """(params, result-or-None) of a FitResult, SuperquadricParams or ExtendedParams."""
    if hasattr(obj, "params") and hasattr(obj, "model"):
        return obj.params, obj
    if isinstance(obj, SuperquadricParams) or _is_extended(obj):
        return obj, None
    raise InvalidParameterError(
        "expected a FitResult, SuperquadricParams or ExtendedParams, got "
        f"{type(obj).__name__}")


def _is_extended(params: Any) -> bool:
    if isinstance(params, SuperquadricParams):
        return False
    return callable(getattr(params, "eps_theta", None)) or callable(
        getattr(params, "eps_eta", None))


#: Default space of plain fits per dimension.  3D stays v1: v2 is better on PSB retrieval
#: and on the real scans, equal on the invariance benchmark, but worse on the index's
#: six-class synthetic library (precision@5 0.82 against 1.0: its cubes and octahedra
#: differ in proportions by +-7 %, and v2 weights proportions above the fourth-order
#: "squareness" that tells them apart), so it is not better everywhere.
DEFAULT_SPACES = {3: "superquadric-3d-v1", 2: "superellipse-2d-v1"}


def space_for(obj: Any) -> str:
    """Name of the default signature space of a fit result or parameter set."""
    params, res = _unpack(obj)
    extended = _is_extended(params) or (res is not None and res.model == "extended")
    dim = int(params.dim)
    if extended:
        return f"extended-{dim}d-v1"
    return DEFAULT_SPACES[dim]


def representative(params: Any) -> SuperquadricParams:
    """The plain superquadric standing for an extended model (itself for a plain one).

    Same sizes and pose; exponents the means of the exponent functions over their domains
    (65 equally spaced samples of ``eta`` in [-pi/2, pi/2], 128 of ``omega`` / ``theta``
    in [-pi, pi)), clipped to [0.1, 1.9].
    """
    if isinstance(params, SuperquadricParams):
        return params
    eta = np.linspace(-np.pi / 2, np.pi / 2, 65)
    om = np.linspace(-np.pi, np.pi, 128, endpoint=False)
    if params.dim == 3:
        eps = [float(np.mean(params.eps_eta(eta))), float(np.mean(params.eps_omega(om)))]
    else:
        eps = [float(np.mean(params.eps_theta(om)))]
    return SuperquadricParams(size=params.size, eps=np.clip(eps, 0.1, 1.9),
                              rotation=params.rotation, translation=params.translation)


def _model_level(params: Any) -> np.ndarray:
    """Exponent functions minus their mean at fixed folded angles, flip-group averaged.

    The canonical frame leaves the flips ``eta -> -eta``, ``omega -> -omega``,
    ``omega -> pi - omega`` (and their products) free, so each sample is the mean over that
    orbit; when ``a1 == a2`` the swap ``omega -> pi/2 - omega`` is free too and is averaged in.
    """
    rep = representative(params)
    size = np.asarray(params.size, float)
    swap = abs(size[0] - size[1]) <= 1e-6 * max(size[0], size[1])
    if params.dim == 3:
        fe = (params.eps_eta(_ETA_SAMPLES) + params.eps_eta(-_ETA_SAMPLES)) / 2 - rep.eps[0]
        g, om = params.eps_omega, _OMEGA_SAMPLES
        base = rep.eps[1]
    else:
        fe = np.zeros(0)
        g, om = params.eps_theta, _THETA_SAMPLES
        base = rep.eps[0]
    orbit = [om, -om, np.pi - om, om - np.pi]
    if swap:
        orbit += [np.pi / 2 - t for t in list(orbit)]
    wrapped = [np.mod(t + np.pi, 2 * np.pi) - np.pi for t in orbit]
    gs = np.mean([np.asarray(g(t), float) for t in wrapped], axis=0) - base
    return np.concatenate([np.asarray(fe, float), gs])


def _fine_raw(params: SuperquadricParams, res: Any | None, points: Any | None,
              need_data: bool = False) -> np.ndarray:
    """The raw profile (residual entries, then in 3D the cloud descriptors).

    A stored profile may end after the residual entries (fits stored before the descriptors
    existed): enough for the ``-v1`` spaces; ``need_data`` asks for the descriptors too.
    """
    if points is not None:
        return residual_profile(params, points)
    if res is not None:
        stored = res.metrics.get("residual_profile") if isinstance(res.metrics, dict) else None
        if stored is not None:
            prof = np.asarray(stored, float)
            full, short = len(_fine_names(params.dim)), _n_residual(params.dim)
            if prof.shape not in ((full,), (short,)) or (need_data and prof.size != full):
                raise InvalidParameterError(
                    f"metrics['residual_profile'] has {prof.size} entries; this space needs "
                    f"{full if need_data else short} (re-run attach_residuals with the points)")
            return prof
    return _model_profile(params)


def signature(obj: Any, space: str | None = None, *, points: Any = None) -> np.ndarray:
    """The signature vector of a fit (or of a parameter set) in a signature space.

    Parameters
    ----------
    obj : FitResult, SuperquadricParams or ExtendedParams
    space : str, optional
        Default :func:`space_for` ``(obj)``.  A plain space may be asked of an extended model
        (it then describes the representative superquadric), and an extended space of a
        plain one (constant exponent functions: the ``model`` level is zero).
    points : (N, d) array_like, optional
        The data the model was fitted to; the ``fine`` level (residual profile) is computed
        from them.  Without them a FitResult's stored ``metrics["residual_profile"]`` (see
        :func:`attach_residuals`) is used, and failing that the model's own surface (zero
        residual).

    Returns
    -------
    (space dim,) float32
    """
    params, res = _unpack(obj)
    name = space if space is not None else space_for(obj)
    spec = get_space(name)
    if spec.spatial_dim != params.dim:
        raise InvalidParameterError(
            f"space {name!r} is {spec.spatial_dim}D but the model is {params.dim}D")
    rep = representative(params)
    dim = rep.dim
    coarse = _coarse_raw_3d(rep.size, rep.eps) if dim == 3 else _coarse_raw_2d(rep.size, rep.eps)
    if spec.projection is not None:
        prof = _fine_raw(rep, res, points, need_data=True)
        raw = np.concatenate([coarse, _data_level(prof[_n_residual(dim):])])
        return _finish(spec, raw, obj)
    fine = _fine_raw(rep, res, points)[_FINE_KEEP[dim]]
    parts = [coarse]
    if spec.model == "extended":
        if _is_extended(params):
            parts.append(_model_level(params) + 0.0)
        else:
            parts.append(np.zeros(spec.levels["model"] - spec.levels["coarse"]))
    parts.append(fine)
    return _finish(spec, np.concatenate(parts), obj)


def _data_level(desc: np.ndarray) -> np.ndarray:
    """The ``superquadric-3d-v2`` data level (25,): projected standardised descriptors."""
    from . import _signature_v2 as c

    return ((desc - c.MEAN) / c.SPREAD) @ c.PROJECTION


def _finish(spec: SignatureSpace, raw: np.ndarray, obj: Any) -> np.ndarray:
    vec = spec.weight * (raw - spec.offset) / spec.spread
    if not np.all(np.isfinite(vec)):
        raise InvalidParameterError(f"signature of {type(obj).__name__} is not finite")
    return vec.astype(np.float32)


#: The public name of :func:`signature` at the package level (``shapelib.signature`` is this
#: module): ``shapelib.signature_vector(result, space="superquadric-3d-v1")``.
signature_vector = signature


def attach_residuals(result: Any, points: Any) -> Any:
    """A copy of a FitResult whose ``metrics["residual_profile"]`` holds the raw profile.

    ``result.signature`` then includes the data's residual level without the points.
    """
    from dataclasses import replace

    params, res = _unpack(result)
    if res is None:
        raise InvalidParameterError("attach_residuals needs a FitResult")
    prof = residual_profile(representative(params), points)
    return replace(res, metrics={**res.metrics, "residual_profile": prof.tolist(),
                                 "residual_profile_version": 1})


def scale_features(obj: Any) -> dict[str, Any]:
    """Size information left out of the scale-invariant signature.

    Returns
    -------
    dict
        ``log_size``: (d,) float, log semi-axes sorted in decreasing order (world units);
        ``log_volume_root``: ``log(V^(1/d))`` of the (representative) model, world units.
    """
    from .superquadric import volume

    params, _ = _unpack(obj)
    rep = representative(params)
    return {"log_size": np.sort(np.log(rep.size))[::-1].tolist(),
            "log_volume_root": float(np.log(volume(rep)) / rep.dim)}


def coarse(sig: np.ndarray, space: str) -> np.ndarray:
    """The coarse (plain superquadric shape) leading part of a signature of ``space``."""
    return np.asarray(sig)[: get_space(space).levels["coarse"]]


__all__ = [
    "DEFAULT_SPACES",
    "RESIDUAL_QUANTILES",
    "SignatureSpace",
    "attach_residuals",
    "coarse",
    "get_space",
    "representative",
    "residual_profile",
    "scale_features",
    "signature",
    "signature_spaces",
    "signature_vector",
    "space_for",
]
