"""Choices among fitted candidates: ties settled by volume, consensus, adequacy, partial views."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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


def squared_residuals(cands: list[SuperquadricParams], x: np.ndarray, eof: str) -> np.ndarray:
    """Squared EOF residuals ``(K, N)`` of each candidate on the points ``x`` (N, d)."""
    dim = x.shape[1]
    rows = []
    for c in cands:
        pr = Problem(x=x, eof=eof, r0=c.rotation if dim == 3 else np.eye(3))
        r = pr.residuals(pr.pack(c))
        rows.append(r * r)
    return np.asarray(rows)


def choose(cands: list[SuperquadricParams], x: np.ndarray, eof: str,
           incumbent: int | None = None, data: np.ndarray | None = None) -> int:
    """Index of the chosen candidate among fits of the same points ``x``.

    Candidates tie with the best (lowest EOF) unless the mean of their per-point excess of
    squared EOF residuals over it is more than ``TOL.tie_z`` standard errors above zero (a
    paired test: a resampling of the points could reorder the tied ones).  The
    ``incumbent``, if it ties, is kept; otherwise the minimum-volume tied candidate wins (the
    EOF's own volume factor's preference).

    In 3D ``TOL.choose_criterion`` can replace that rule (analysis settings, see
    :class:`~shapelib.defaults.Tolerances`): ``"ties"`` settles the ties by the lowest
    two-sided surface distance to ``data`` (:class:`~shapelib.fit_criterion.SurfaceDistance`;
    default ``x``), ``"surface"`` takes the lowest distance among all candidates; the first
    of exact ties wins and ``incumbent`` plays no part.

    Parameters
    ----------
    cands : list of SuperquadricParams
        Fits of the same points (normalised frame).
    x : (N, d) float
        The points they were fitted to.
    eof : str
        The EOF of the fits (the 2D rule).
    incumbent : int, optional
        Index of the candidate that keeps a tie (2D rule).
    data : (M, d) float, optional
        The cloud for the 3D distance (default ``x``).

    Returns
    -------
    int
        Index into ``cands``.
    """
    if len(cands) == 1:
        return 0
    dim = x.shape[1]
    mode = TOL.choose_criterion if dim == 3 else "eof"
    if mode == "surface":
        from .fit_criterion import SurfaceDistance

        crit = SurfaceDistance(x if data is None else data)
        return int(np.argmin([crit(c) for c in cands]))
    r2 = squared_residuals(cands, x, eof)
    best = int(np.argmin(r2.sum(axis=1)))
    excess = r2 - r2[best]
    se = excess.std(axis=1) / np.sqrt(r2.shape[1])
    tie = excess.mean(axis=1) <= TOL.tie_z * se + 1e-300
    tied = np.flatnonzero(tie).tolist()
    if mode == "ties":
        from .fit_criterion import SurfaceDistance

        crit = SurfaceDistance(x if data is None else data)
        return min(tied, key=lambda i: (crit(cands[i]), i))
    if incumbent is not None and tie[incumbent]:
        return incumbent
    return min(tied, key=lambda i: (volume(cands[i]), i))


def robust_or_plain(x: np.ndarray, robust: Any, plain: Callable[[], Any], eof: str,
                    seed: int) -> Any:
    """The robust (EM) fit ``robust`` of normalised points ``x`` or the unweighted one, by
    :func:`choose` (with ``TOL.choose_criterion`` ``"ties"`` or ``"surface"``).

    ``robust="auto"`` takes the robust path when the density test finds more than
    ``TOL.sparse_fraction`` of its subsample in sparse neighbourhoods; on clean samples of a
    real surface that verdict differs between resamplings of one shape.  Given the robust
    outcome (an :class:`~shapelib.fit_lsq.LsqOutcome`), this also runs ``plain()`` (the
    same fit with ``robust=False``) and lets :func:`choose` pick between the two on the
    points the density test (seed ``seed``, as in the fit) does not call strays, so the
    choice is made on one criterion whichever path produced each fit.  ``eof``: the fits'
    EOF.  The loser's evaluations are counted in ``nfev``; the message says which won.
    ``fit(points, **res.config)`` replays the winner: ``config["robust"]`` records it, and
    each path is the whole fit with ``robust`` forced, from the seed.
    """
    import dataclasses

    from .fit_lsq import detect_strays

    strays = detect_strays(x, True, True, np.random.default_rng(seed))  # as the fit did
    alt = plain()
    xd = x[strays.dense]
    win, lose = ((alt, robust) if choose([robust.params, alt.params], xd, eof, data=xd) == 1
                 else (robust, alt))
    which = "unweighted" if win is alt else "robust"
    return dataclasses.replace(
        win, nfev=win.nfev + lose.nfev,
        message=f"{win.message}; robust and unweighted fits compared on the points the "
                f"density test keeps (two-sided surface distance), the {which} one kept")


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
    rows = list(squared_residuals(cands, x, eof))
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
           "robust_or_plain", "significantly_worse", "tied"]
