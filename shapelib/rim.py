"""The rim of an open surface sample, and the prior it gives on a partial view's centre.

A partial view of a closed surface ends at a *rim*: the boundary curve of the sampled patch.
Two kinds of partial view meet the same rule.  A cut by a plane through the centre (the
benchmark's half views) leaves a central section as rim; a single view of a convex, centrally
symmetric surface (every superquadric) from one direction ends at its occluding contour
``n . v = 0``, which is symmetric about the centre because ``n(-p) = -n(p)``.  Either way the
rim's centroid is the shape's centre, and the hidden part is the seen part's mirror image
through it: the unseen extent is bounded by what is seen.

Rim points are found by the angular-gap test: a point whose neighbours, projected onto its
tangent plane, leave an empty sector wider than ``TOL.rim_gap`` lies on the boundary.  A
point found this way lies up to about a third of its neighbourhood radius inside the true
rim, so each is moved outwards along the sector's bisector by ``r cos(gap / 2)`` (``r`` its
``TOL.rim_neighbours``-th neighbour distance), the distance to the chord that the gap subtends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import _kernels
from .defaults import TOL


@dataclass(frozen=True)
class Rim:
    """The rim of an open 3D surface sample.

    Attributes
    ----------
    points : (M, 3) float
        Rim point estimates (boundary samples moved out onto the boundary), input units.
    centroid : (3,) float
        Their mean: the centre of the shape under the rim prior.
    normal : (3,) float
        Unit normal of the rim's best-fit plane, pointing towards the sampled side.
    offset_se : float
        Standard error of the centroid along ``normal`` (input units): the rim points'
        spread along the normal over ``sqrt(M)``.
    """

    points: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    offset_se: float

    @property
    def n_points(self) -> int:
        """Number of rim points M."""
        return int(len(self.points))

    def offset(self, centre: np.ndarray) -> float:
        """Signed distance of ``centre`` (3,) from the rim's plane, along ``normal``."""
        return float((np.asarray(centre, float) - self.centroid) @ self.normal)


def boundary_points(x: np.ndarray, k: int | None = None, gap: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Boundary samples of a surface sample and their estimated places on the boundary.

    Parameters
    ----------
    x : (N, 3) float
        Surface samples.
    k : int, optional
        Neighbours per point (default ``TOL.rim_neighbours``).
    gap : float, optional
        Smallest empty tangent-plane sector (radians) of a boundary point (default
        ``TOL.rim_gap``).

    Returns
    -------
    mask : (N,) bool
        The boundary samples.
    rim : (M, 3) float
        Each boundary sample moved outwards onto the boundary (see the module docstring).
    """
    k = TOL.rim_neighbours if k is None else int(k)
    gap = TOL.rim_gap if gap is None else float(gap)
    n = len(x)
    if n <= k:
        return np.zeros(n, bool), np.empty((0, x.shape[1]))
    dist, nb = cKDTree(x).query(x, k + 1)
    if _kernels.enabled():
        g = np.empty(n)
        out = np.empty((n, 3))
        _kernels.rim_gaps(np.ascontiguousarray(x, dtype=float),
                          np.ascontiguousarray(nb[:, 1:], dtype=np.intp), g, out)
    else:
        g, out = _gaps_numpy(x, nb[:, 1:])
    mask = g > gap
    step = dist[:, -1] * np.cos(0.5 * g)
    return mask, x[mask] + (step[mask])[:, None] * out[mask]


def _gaps_numpy(x: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy reference of :func:`shapelib._kernels.rim_gaps`: widest empty tangent-plane
    sector (N,) of each point's neighbours ``x[nb[i]]`` (nb (N, k)) and its bisector (N, 3)."""
    n = len(x)
    rel = x[nb] - x[:, None, :]  # (N, k, 3) offsets of the neighbours
    cen = rel - rel.mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(cen.transpose(0, 2, 1) @ cen)  # tangent plane: the two largest
    e1, e2 = vec[:, :, 2], vec[:, :, 1]
    ang = np.sort(np.arctan2(np.einsum("nkd,nd->nk", rel, e2),
                             np.einsum("nkd,nd->nk", rel, e1)), axis=1)
    gaps = np.diff(np.concatenate([ang, ang[:, :1] + 2.0 * np.pi], axis=1), axis=1)
    widest = gaps.argmax(axis=1)
    g = gaps[np.arange(n), widest]
    mid = ang[np.arange(n), widest] + 0.5 * g
    return g, np.cos(mid)[:, None] * e1 + np.sin(mid)[:, None] * e2


def find_rim(x: np.ndarray, rng: np.random.Generator | None = None) -> Rim | None:
    """The rim of a 3D surface sample ``x`` (N, 3), or None when it has none.

    At most ``TOL.rim_points`` of the points (a subsample drawn from ``rng``, seed 0 if
    None) are tested: the test needs a uniform density, not every point.

    A sample with fewer than ``TOL.rim_min_points`` boundary points is taken to be of a
    closed surface (random sampling leaves no sector of ``TOL.rim_gap`` empty among
    ``TOL.rim_neighbours`` neighbours: measured none in 20,000 points of whole benchmark
    shapes at 1% noise).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        return None
    if len(x) > TOL.rim_points:
        rng = np.random.default_rng(0) if rng is None else rng
        x = x[rng.choice(len(x), TOL.rim_points, replace=False)]
    mask, pts = boundary_points(x)
    if len(pts) < TOL.rim_min_points:
        return None
    c = pts.mean(axis=0)
    val, vec = np.linalg.eigh(np.cov((pts - c).T))
    normal = vec[:, 0]
    if float(np.mean(x @ normal)) < float(c @ normal):  # towards the sampled side
        normal = -normal
    se = float(np.sqrt(max(val[0], 0.0) / len(pts)))
    return Rim(points=pts, centroid=c, normal=normal, offset_se=se)


__all__ = ["Rim", "boundary_points", "find_rim"]
