"""Moment (inertia) initial estimates and the discrete starts they leave open."""

from __future__ import annotations

import numpy as np

from .defaults import TOL
from .params import SuperquadricParams
from .rotation import proper, proper_batch


def principal_frame(x: np.ndarray, weights: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, principal axes and variances of points.

    Parameters
    ----------
    x : (N, d) float
    weights : (N,) float, optional

    Returns
    -------
    centre : (d,) float
    axes : (d, d) float
        Columns are the principal directions, largest variance first; a proper rotation.
    variances : (d,) float
        Descending.
    """
    w = np.ones(len(x)) if weights is None else np.asarray(weights, float)
    sw = w.sum()
    c = (w @ x) / sw
    y = x - c
    cov = (y * w[:, None]).T @ y / sw
    val, vec = np.linalg.eigh(cov)
    order = np.argsort(val)[::-1]
    return c, proper(vec[:, order]), val[order]


def canonical_axes(y: np.ndarray) -> np.ndarray:
    """Principal axes of centred points with signs that follow the data, not the solver.

    The columns are the covariance eigenvectors, largest variance first, each signed so the
    third moment of the points along it is positive. Rotating the points rotates the axes with
    them (where the variances and the third moments are distinct), so a fit done in these
    coordinates does not depend on the input's pose: the same cloud in any orientation gives
    the same numbers to the optimiser. The result may be a reflection (det = -1).

    Parameters
    ----------
    y : (N, d) float
        Centred points.

    Returns
    -------
    (d, d) float
        Orthonormal columns.
    """
    cov = y.T @ y / len(y)
    val, vec = np.linalg.eigh(cov)
    vec = vec[:, np.argsort(val)[::-1]]
    skew = np.mean((y @ vec) ** 3, axis=0)
    return vec * np.where(skew < 0, -1.0, 1.0)


def _extent(y: np.ndarray, axes: np.ndarray, pct: float) -> np.ndarray:
    """``pct``-th percentile (numpy's default linear interpolation) of ``|y @ axes|`` per axis."""
    proj = np.abs(axes.T @ y.T)  # (d, N): one contiguous row per axis for the partition
    n = proj.shape[1]
    pos = (n - 1) * pct / 100.0
    k = int(np.floor(pos))
    frac = pos - k
    kk = [k, k + 1] if k + 1 < n else [k]
    part = np.partition(proj, kk, axis=1)
    lo = part[:, k]
    val = lo + frac * (part[:, k + 1] - lo) if k + 1 < n else lo
    return np.maximum(val, TOL.size_min_rel)


def _turn(d: int, i: int, j: int) -> np.ndarray:
    """Rotation by pi/4 in the plane of axes ``i`` and ``j`` (d, d)."""
    t = np.eye(d)
    c = np.sqrt(0.5)
    t[i, i], t[i, j], t[j, i], t[j, j] = c, -c, c, c
    return t


def moment_starts(x: np.ndarray, weights: np.ndarray | None = None, eps0: float = 1.0,
                  all_turns: bool = False) -> list[SuperquadricParams]:
    """Starting models from the moment estimate, one per discrete ambiguity.

    The covariance gives the centre and the principal directions but not which of them is the
    model's z axis (3 choices in 3D).  When two principal variances are close (ratio below
    ``TOL.turn_ratio``) the directions in their plane are ill-determined: a square-ish section
    and the same section turned by pi/4 have the same variances, so a start turned by pi/4 in
    that plane is added (with its own 3 choices of z).  ``all_turns`` adds the turn for every
    plane.  Axis sign flips are not enumerated: the plain model is symmetric under them.
    Sizes are robust percentiles (TOL.percentile) of |projections| on the axes.

    Parameters
    ----------
    x : (N, d) float
    weights : (N,) float, optional
    eps0 : float
        Exponent(s) of every start.
    all_turns : bool
        Add the pi/4 turn for every pair of axes, not only near-degenerate ones.

    Returns
    -------
    list of SuperquadricParams
        Most plausible first: unturned frames, the smallest-variance axis as z first.
    """
    c, axes, var = principal_frame(x, weights)
    y = x - c
    d = x.shape[1]
    turned = [axes @ _turn(d, i, j) for i in range(d) for j in range(i + 1, d)
              if all_turns or var[i] <= TOL.turn_ratio * max(var[j], 1e-300)]
    # one batched orthonormalisation per level (each matrix's result is proper()'s)
    frames = [axes] + (list(proper_batch(np.stack(turned))) if turned else [])
    perms = [[i for i in range(3) if i != k] + [k] for k in (2, 0, 1)]
    rots = (proper_batch(np.stack([fr[:, perm] for fr in frames for perm in perms]))
            if d == 3 else None)
    out: list[SuperquadricParams] = []
    for f, fr in enumerate(frames):
        ext = _extent(y, fr, TOL.percentile)
        if d == 2:
            out.append(SuperquadricParams(size=ext, eps=[eps0], rotation=fr, translation=c))
            continue
        for p, perm in enumerate(perms):
            assert rots is not None
            out.append(SuperquadricParams(size=ext[perm], eps=[eps0, eps0],
                                          rotation=rots[3 * f + p], translation=c))
    return out
