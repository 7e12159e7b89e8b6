"""Moment (inertia) initial estimates and the discrete starts they leave open."""

from __future__ import annotations

import numpy as np

from .defaults import TOL
from .params import SuperquadricParams
from .rotation import proper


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


def _extent(y: np.ndarray, axes: np.ndarray, pct: float) -> np.ndarray:
    proj = np.abs(y @ axes)
    return np.maximum(np.percentile(proj, pct, axis=0), TOL.size_min_rel)


def moment_starts(x: np.ndarray, weights: np.ndarray | None = None,
                  eps0: float = 1.0) -> list[SuperquadricParams]:
    """Starting models from the moment estimate, one per discrete ambiguity.

    The covariance gives the centre and three principal directions but not which of them is
    the model's z axis, and for a square-ish cross-section a superquadric aligned with the
    principal axes and one turned by pi/4 about z are equally plausible.  This returns, in 3D,
    the 3 choices of z axis times {0, pi/4} turns (6 starts); in 2D the 2 turns {0, pi/4}.
    Axis sign flips are not enumerated: the plain model is symmetric under them.
    Sizes are robust percentiles (TOL.percentile) of |projections| on the axes.

    Parameters
    ----------
    x : (N, d) float
    weights : (N,) float, optional
    eps0 : float
        Exponent(s) of every start.
    """
    c, axes, _ = principal_frame(x, weights)
    y = x - c
    d = x.shape[1]
    out: list[SuperquadricParams] = []
    c45 = np.sqrt(0.5)
    if d == 3:
        for k in (2, 0, 1):  # smallest-variance axis as z first: most shapes are flat-ish
            others = [i for i in range(3) if i != k]
            rot = proper(np.stack([axes[:, others[0]], axes[:, others[1]], axes[:, k]], axis=1))
            turn = np.array([[c45, -c45, 0.0], [c45, c45, 0.0], [0.0, 0.0, 1.0]])
            for r in (rot, rot @ turn):
                out.append(SuperquadricParams(size=_extent(y, r, TOL.percentile),
                                              eps=[eps0, eps0], rotation=r, translation=c))
    else:
        turn = np.array([[c45, -c45], [c45, c45]])
        for r in (axes, axes @ turn):
            out.append(SuperquadricParams(size=_extent(y, r, TOL.percentile), eps=[eps0],
                                          rotation=r, translation=c))
    return out
