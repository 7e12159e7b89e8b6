"""Comparing fitted models with the truth: surface-to-surface distances."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree


class Surface(Protocol):
    """Anything that can sample its surface and give normals there."""

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray: ...


def _dense(model, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    from . import superquadric as sq

    pts = model_sample(model, n, seed)
    if hasattr(model, "normals"):
        nrm = model.normals(pts)
    else:
        nrm = sq.normals(model, pts)
    return pts, nrm


def model_sample(model, n: int, seed: int) -> np.ndarray:
    """``n`` area-weighted surface samples of a params object or a fit result."""
    from . import superquadric as sq
    from .params import SuperquadricParams

    if isinstance(model, SuperquadricParams):
        return sq.sample_surface(model, n, seed=seed)
    return model.sample_surface(n, seed=seed)


def point_to_surface(points: np.ndarray, model, n_ref: int = 60000, seed: int = 0) -> np.ndarray:
    """Unsigned distances (N,) from points to a model surface.

    The surface is sampled densely (``n_ref`` points); each point's distance is measured to
    the tangent plane at its nearest sample, which is accurate to second order in the sample
    spacing (a plain nearest-sample distance would floor at about half the spacing).
    """
    ref, nrm = _dense(model, n_ref, seed)
    _, idx = cKDTree(ref).query(points)
    return np.abs(np.einsum("ij,ij->i", points - ref[idx], nrm[idx]))


def surface_distance(a, b, n: int = 4000, seed: int = 0) -> float:
    """Mean symmetric surface-to-surface distance between two models (world units).

    ``0.5 * (mean_{p on a} d(p, b) + mean_{q on b} d(q, a))`` with ``n`` area-weighted samples
    on each surface and point-to-surface distances from :func:`point_to_surface`.
    """
    pa = model_sample(a, n, seed)
    pb = model_sample(b, n, seed + 1)
    return 0.5 * float(point_to_surface(pa, b, seed=seed + 2).mean()
                       + point_to_surface(pb, a, seed=seed + 3).mean())
