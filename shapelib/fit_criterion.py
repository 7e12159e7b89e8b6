"""A two-sided surface distance between a fitted superellipsoid and its data points.

The EOFs (:mod:`shapelib.eof`) only look from the data to the model: a model whose surface
hangs in empty space, away from every point (half of a shape that no superquadric explains,
or a cylinder three times longer than the data), costs nothing there.  On shapes that are
no superquadrics the EOF then has near-tied optima that differ a lot in shape, and which one
a fit keeps flips with a resampling.  The symmetric (chamfer-like) distance

``D = mean_i d(x_i, S)^2 + sum_k w_k min_i |s_k - x_i|^2 / sum_k w_k``

adds the other side: ``d(x_i, S)`` is the signed orthogonal distance of data point ``x_i`` to
the model's surface ``S`` (:func:`shapelib.orthogonal.orthogonal_distance`), and ``s_k``,
``w_k`` a fixed, deterministic area-weighted sample of ``S`` (:func:`surface_sample`: the
centroids and areas of the triangles of a regular ``eta``-``omega`` grid of each octant),
whose nearest data points come from one KD-tree of the data (:class:`SurfaceDistance`).
``D`` is zero only when the model's surface and the data coincide, and it grows with the
model's surface away from the data, so a model that covers only part of its own surface
loses to one that the data cover.  Both terms are squared lengths in the data's units.

:func:`shapelib.fit_select.choose` uses it under ``TOL.choose_criterion`` ``"ties"`` or
``"surface"``, not by default: on a partial view the true model's unseen half hangs in empty
space too, and the measured stability gain did not pay for that and for the CPU (figures in
:class:`~shapelib.defaults.Tolerances` and ``tests/bench/analyze_stability_search.py``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .octant import octant_triangles
from .params import SuperquadricParams

#: Grid steps per octant of :func:`surface_sample` (``8 * 2 * n * n`` triangles; 8: 1,024).
SAMPLE_RESOLUTION = 8

_SIGNS = np.array([[sx, sy, sz] for sx in (1.0, -1.0) for sy in (1.0, -1.0)
                   for sz in (1.0, -1.0)])


def surface_sample(params: SuperquadricParams, resolution: int = SAMPLE_RESOLUTION
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted points of a superellipsoid's surface, in world coordinates.

    Parameters
    ----------
    params : SuperquadricParams
        A 3D model.
    resolution : int
        Grid steps per octant along ``eta`` and ``omega`` in [0, pi/2].

    Returns
    -------
    points : (8 * 2 * resolution**2, 3) float
        Centroids of the flat triangles of the grid, all eight octants, world units.
    weights : (8 * 2 * resolution**2,) float
        Their areas (world units squared).
    """
    tri, area = octant_triangles(params.size, params.eps, int(resolution))
    cen = tri.mean(axis=1)
    obj = (cen[None, :, :] * _SIGNS[:, None, :]).reshape(-1, 3)
    world = obj @ np.asarray(params.rotation, float).T + np.asarray(params.translation, float)
    return world, np.tile(area, len(_SIGNS))


class SurfaceDistance:
    """The two-sided surface distance (see the module) of models to fixed data points.

    Parameters
    ----------
    x : (N, 3) float
        The data (the KD-tree of the model-to-data side is built once, here).
    """

    def __init__(self, x: np.ndarray) -> None:
        self.x = np.ascontiguousarray(x, dtype=float)
        self.tree = cKDTree(self.x)

    def terms(self, params: SuperquadricParams) -> tuple[float, float]:
        """``(data -> model, model -> data)``: the two mean squared distances (units^2)."""
        from .orthogonal import orthogonal_distance

        d = orthogonal_distance(params, self.x)
        s, w = surface_sample(params)
        nn, _ = self.tree.query(s)
        return float(np.mean(d * d)), float((w @ (nn * nn)) / np.sum(w))

    def __call__(self, params: SuperquadricParams) -> float:
        """``D`` (units^2): the sum of :meth:`terms`."""
        a, b = self.terms(params)
        return a + b


__all__ = ["SAMPLE_RESOLUTION", "SurfaceDistance", "surface_sample"]
