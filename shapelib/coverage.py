"""How much of a fitted surface the data actually see: the visible fraction of a partial view."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .errors import InvalidParameterError
from .params import SuperquadricParams
from .superquadric import radial_distance, surface_points


def _cells(params: SuperquadricParams, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres (M, d) and areas (M,) (3D; lengths in 2D) of a parametric grid on the surface."""
    if params.dim == 3:
        eta = np.linspace(-np.pi / 2, np.pi / 2, resolution + 1)
        omega = np.linspace(-np.pi, np.pi, 2 * resolution + 1)
        e, o = np.meshgrid(eta, omega, indexing="ij")
        p = surface_points(params, e, o)  # (R+1, 2R+1, 3) cell corners
        p00, p01, p10, p11 = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
        area = 0.5 * np.linalg.norm(np.cross(p11 - p00, p10 - p01), axis=-1)
        centre = 0.25 * (p00 + p01 + p10 + p11)
        return centre.reshape(-1, 3), area.ravel()
    theta = np.linspace(-np.pi, np.pi, 4 * resolution + 1)
    p = surface_points(params, theta)
    return 0.5 * (p[1:] + p[:-1]), np.linalg.norm(p[1:] - p[:-1], axis=-1)


def visible_fraction(params: SuperquadricParams, points: Any, tol: float | None = None,
                     resolution: int = 48) -> float:
    """Fraction of the model's surface area (length in 2D) that lies near the data, in [0, 1].

    Parameters
    ----------
    params : SuperquadricParams
        A fitted model (world units).
    points : (N, d) array_like
        The points it was fitted to.
    tol : float, optional
        A surface element counts as seen when a data point lies within ``tol`` of it (world
        units).  Default: three times the data's nearest-neighbour spacing (90th percentile:
        uneven sampling leaves gaps of a few median spacings) plus twice
        their RMS radial residual (both over a seeded subsample of at most 500 points), so
        that sampling gaps and the fit's own misfit do not count as unseen surface.
    resolution : int
        Grid cells per quarter turn of the parametric angles.

    Returns
    -------
    float
        About 1 for a whole sampled surface, about 0.5 for a half view; the rest of the model
        is extrapolated from what was seen.
    """
    x = np.asarray(points, dtype=float)
    if x.ndim != 2 or x.shape[1] != params.dim or len(x) < 2:
        raise InvalidParameterError(
            f"points must be (N, {params.dim}) with N >= 2, got shape {x.shape}")
    tree = cKDTree(x)
    if tol is None:  # both from at most 500 points (seeded): percentiles, not every point
        q = x if len(x) <= 500 else x[np.random.default_rng(0).choice(len(x), 500,
                                                                       replace=False)]
        spacing = float(np.percentile(tree.query(q, k=2)[0][:, 1], 90))
        rms = float(np.sqrt(np.mean(radial_distance(params, q) ** 2)))
        tol = 3.0 * spacing + 2.0 * rms
    elif not tol > 0:
        raise InvalidParameterError(f"tol must be > 0, got {tol}")
    centres, area = _cells(params, int(resolution))
    seen = tree.query(centres, distance_upper_bound=tol)[0] <= tol
    total = float(area.sum())
    return float(area[seen].sum() / total) if total > 0 else 0.0


__all__ = ["visible_fraction"]
