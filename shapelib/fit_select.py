"""Choices among fitted candidates: ties settled by volume, consensus, adequacy, partial views."""

from __future__ import annotations

import numpy as np

from .defaults import TOL
from .eof import Problem
from .fit_noise import local_noise
from .params import SuperquadricParams
from .superquadric import radial_distance, volume


def eof_cost(params: SuperquadricParams, x: np.ndarray, eof: str) -> float:
    """Unweighted EOF of ``params`` on ``x``."""
    pr = Problem(x=x, eof=eof, r0=params.rotation if params.dim == 3 else np.eye(3))
    return pr.cost(pr.pack(params))


def consensus(params: SuperquadricParams, x: np.ndarray, tol: float) -> int:
    """Number of points within ``tol`` (radial distance) of the surface."""
    return int(np.count_nonzero(np.abs(radial_distance(params, x)) < tol))


def choose(cands: list[SuperquadricParams], x: np.ndarray, eof: str,
           incumbent: int | None = None) -> int:
    """Index of the chosen candidate among fits of the same points ``x``.

    Candidates tie with the best (lowest EOF) unless the mean of their per-point excess of
    squared EOF residuals over it is more than ``TOL.tie_z`` standard errors above zero (a
    paired test: a resampling of the points could reorder the tied ones).  The
    ``incumbent``, if it ties, is kept; otherwise the minimum-volume tied candidate wins (the
    EOF's own volume factor's preference).
    """
    if len(cands) == 1:
        return 0
    dim = x.shape[1]
    rows = []
    for c in cands:
        pr = Problem(x=x, eof=eof, r0=c.rotation if dim == 3 else np.eye(3))
        r = pr.residuals(pr.pack(c))
        rows.append(r * r)
    r2 = np.asarray(rows)
    best = int(np.argmin(r2.sum(axis=1)))
    excess = r2 - r2[best]
    se = excess.std(axis=1) / np.sqrt(r2.shape[1])
    tie = excess.mean(axis=1) <= TOL.tie_z * se + 1e-300
    if incumbent is not None and tie[incumbent]:
        return incumbent
    return min(np.flatnonzero(tie).tolist(), key=lambda i: (volume(cands[i]), i))


def significantly_worse(r2: np.ndarray, r2_ref: np.ndarray) -> bool:
    """True when squared residuals ``r2`` (N,) of one fit exceed ``r2_ref`` (N,) of another
    fit of the same points by more than ``TOL.tie_z`` standard errors (the paired test of
    :func:`choose`)."""
    excess = np.asarray(r2, float) - np.asarray(r2_ref, float)
    se = float(excess.std()) / np.sqrt(len(excess))
    return bool(excess.mean() > TOL.tie_z * se + 1e-300)


def tied(cands: list[SuperquadricParams], x: np.ndarray, eof: str) -> list[int]:
    """Indices (ascending) of the candidates that tie with the best of them (lowest EOF on
    ``x``): not :func:`significantly_worse` than it, the tie test of :func:`choose`, which
    settles such ties by convention (incumbent, minimum volume), not by the data."""
    dim = x.shape[1]
    rows = []
    for c in cands:
        pr = Problem(x=x, eof=eof, r0=c.rotation if dim == 3 else np.eye(3))
        r = pr.residuals(pr.pack(c))
        rows.append(r * r)
    best = int(np.argmin([r2.sum() for r2 in rows]))
    return [i for i, r2 in enumerate(rows) if not significantly_worse(r2, rows[best])]


def adequate(params: SuperquadricParams, x: np.ndarray, weights: np.ndarray,
             rng: np.random.Generator, noise: float | None = None) -> bool:
    """True when the model explains the inliers down to their measured surface noise.

    The RMS orthogonal (point-to-surface) distance is within ``TOL.escalate_factor`` of the
    local noise (plus the floor), as for a superquadric's own samples; a real shape that is
    no superquadric leaves a misfit many times its noise.  ``noise``: the inliers' local
    noise when already measured.
    """
    from .orthogonal import orthogonal_distance

    inl = weights >= TOL.robust_min_weight
    rms = float(np.sqrt(np.mean(orthogonal_distance(params, x[inl]) ** 2)))
    if noise is None:
        noise = local_noise(x[inl], rng)
    return rms <= TOL.escalate_factor * noise + TOL.escalate_floor


def partial_view(params: SuperquadricParams, x: np.ndarray, weights: np.ndarray) -> bool:
    """True when the fitted centre is far from the inliers' centroid: a partial view.

    The centroid of area-weighted samples of a whole surface is the centre of the shape (it
    is symmetric about it); a view of part of the surface has its centroid displaced towards
    the visible part.  Measured in object coordinates relative to each semi-axis, against
    ``TOL.partial_offset``.
    """
    inl = weights >= TOL.robust_min_weight
    if not inl.any():
        return False
    u = (x[inl].mean(axis=0) - params.translation) @ params.rotation / params.size
    return bool(np.max(np.abs(u)) > TOL.partial_offset)



__all__ = ["adequate", "choose", "consensus", "eof_cost", "partial_view",
           "significantly_worse", "tied"]
