"""The ``fine`` level: the residual profile of the data about the fitted model.

Log radial ratios of the points, their quantiles, and per direction region (in the model frame,
folded by the axis sign flips) the fraction of points, the mean and the RMS, blended smoothly
across the model's frame ambiguities.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..descriptors import cloud_descriptors, distance_moments
from ..errors import InvalidParameterError
from ..params import SuperquadricParams
from .constants import (
    _CAP_COS,
    _EDGE_MIN,
    _MODEL_RESOLUTION,
    _N_REGIONS_3D,
    _N_SECTORS,
    RESIDUAL_QUANTILES,
    _n_regions,
)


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
    from ..canonical import _log_section_area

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
    (len(RESIDUAL_QUANTILES) + 3 * R [+ n_descriptors() + 5],) float
        Quantiles of the log radial ratio ``lr = log(|p| / r_model)`` (``= (e/2) log F``,
        ``e = e1`` in 3D); then for each of the ``R`` direction regions (7 in 3D, 6 in 2D, see
        :func:`_regions`) the fraction of points, the mean of ``lr`` and its RMS (blended
        across frame ambiguities, see :func:`_blended_sums`).  In 3D the pose-invariant
        descriptors of the points themselves follow
        (:func:`shapelib.descriptors.cloud_descriptors`, the raw data level of
        ``superquadric-3d-v2``), then the moments of their pairwise distances
        (:func:`shapelib.descriptors.distance_moments`, used by ``combined-3d-v1`` only).
        Profiles stored before these existed end after the residual entries (they serve the
        ``-v1`` spaces) or after the cloud descriptors (they serve ``superquadric-3d-v2``
        too).
    """
    from ..superquadric import log_implicit, to_object

    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != params.dim or len(x) < 1:
        raise InvalidParameterError(
            f"points must be an (N, {params.dim}) array, got shape {x.shape}")
    bad = int(np.sum(~np.all(np.isfinite(x), axis=1)))
    if bad:
        raise InvalidParameterError(
            f"points has {bad} row{'s' if bad > 1 else ''} with NaN or infinite coordinates")
    p = to_object(params, x)
    lr = 0.5 * params.eps[0] * log_implicit(p, params.size, params.eps, derivatives=False).lf
    prof = _profile_from(params, p, lr, np.ones(len(x)))
    if params.dim == 3:
        prof = np.concatenate([prof, cloud_descriptors(x), distance_moments(x)])
    return prof


def _model_profile(params: SuperquadricParams) -> np.ndarray:
    """Residual profile of the model's own surface: zero residual, area fraction per region."""
    from ..superquadric import mesh, polyline

    canon = SuperquadricParams(size=params.size, eps=params.eps)
    if params.dim == 3:
        m = mesh(canon, _MODEL_RESOLUTION)
        pts, wts = m.triangles_center, m.area_faces
        coarse_mesh = mesh(canon, _MODEL_RESOLUTION // 2)  # all pairs: about 1.3 M
        if not (np.isfinite(coarse_mesh.triangles_center).all()
                and np.isfinite(coarse_mesh.area_faces).all()):
            raise InvalidParameterError("the model is degenerate: its surface has non-finite "
                                        "points or areas (sizes spanning 1e300, ...)")
        dist = distance_moments(coarse_mesh.triangles_center, coarse_mesh.area_faces,
                                all_pairs=True)
        return np.concatenate([_profile_from(canon, pts, np.zeros(len(pts)), wts),
                               cloud_descriptors(pts, wts), dist])
    line = polyline(canon, 8 * _MODEL_RESOLUTION)
    nxt = np.roll(line, -1, axis=0)
    pts, wts = 0.5 * (line + nxt), np.linalg.norm(nxt - line, axis=1)
    return _profile_from(canon, pts, np.zeros(len(pts)), wts)
