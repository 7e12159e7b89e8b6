"""The ``extended-3d-v2`` surface level: descriptors of the fitted model's own surface.

Computed from the fitted parameters alone (no statistic of the data points enters):

1. The model (an extended superquadric, or a plain one as the constant-exponent case) is put
   in its own object frame (rotation and translation dropped: every descriptor below is
   pose-invariant anyway, and the frame makes the quadrature independent of the data's pose).
2. Its surface is discretised deterministically: the faces of the watertight mesh
   ``mesh(SURFACE_RESOLUTION)`` (:meth:`shapelib.extended.ExtendedParams.mesh`), each face's
   centroid moved along its ray onto the surface and weighted by the face's area -- an
   area-uniform quadrature of the surface with no random draw, so the same parameters always
   give the same points and weights, and nearby parameters give nearby ones.
3. The raw vector (:func:`surface_raw`) is the 41 cloud descriptors of
   :func:`shapelib.descriptors.cloud_descriptors` of that weighted quadrature and the 5
   distance moments of :func:`shapelib.descriptors.distance_moments` of a coarser one (every
   pair of :data:`DISTANCE_RESOLUTION`'s faces), followed by the
   12 entries of the extended ``model`` level of ``extended-3d-v1`` (exponent functions minus
   their mean at fixed folded angles).
4. The level (:func:`surface_level`) is a fixed linear map of the raw vector, calibrated
   without labels by ``tests/bench/calibrate_extended3d.py`` (constants in
   :mod:`shapelib._signature_extended3d`): standardised, then projected on the directions that
   best separate different shapes from two extended fits of two disjoint, posed, noisy halves
   of one shape.  The exponent functions themselves wander between such fits (the level of
   ``extended-3d-v1`` built from them alone is noise); the projection keeps only what of the
   fitted surface is reproducible.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidParameterError

#: Mesh resolution of the surface quadrature (``2 * r * r`` faces; 64: 8,192 faces).
SURFACE_RESOLUTION = 64
#: Mesh resolution of the coarser quadrature behind the distance moments (16: 1,024 faces),
#: over which every pair is used: the radius-ordered subsets that
#: :func:`shapelib.descriptors.distance_moments` takes of larger sets change as the
#: parameters move (points swap places in the order), and made the level jump.
DISTANCE_RESOLUTION = 16


def _extended(params: Any) -> Any:
    """The model as :class:`~shapelib.extended.ExtendedParams` in its own object frame."""
    from ..extended import ExtendedParams
    from .model import _is_extended

    if not _is_extended(params):
        params = ExtendedParams.from_plain(params)
    if params.dim != 3:
        raise InvalidParameterError(f"the surface level needs a 3D model, got {params.dim}D")
    return params.replace(rotation=np.eye(3), translation=np.zeros(3))


def surface_quadrature(params: Any, resolution: int = SURFACE_RESOLUTION
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted points of a 3D model's surface, in its object frame.

    Parameters
    ----------
    params : ExtendedParams or SuperquadricParams
        3D.
    resolution : int
        Mesh resolution (see :meth:`shapelib.extended.ExtendedParams.mesh`).

    Returns
    -------
    points : (M, 3) float
        Face centroids of the model's mesh moved along their rays onto the surface (object
        frame, world units).
    weights : (M,) float
        The faces' areas (world units squared).
    """
    q = _extended(params)
    m = q.mesh(int(resolution))
    pts, w = q.project(m.triangles_center), np.asarray(m.area_faces, float)
    if not (np.isfinite(pts).all() and np.isfinite(w).all()):
        raise InvalidParameterError("the model is degenerate: its surface has non-finite "
                                    "points or areas (sizes spanning 1e300, ...)")
    return pts, w


def surface_raw(params: Any) -> np.ndarray:
    """The raw vector of the surface level (see the module docstring).

    Returns
    -------
    (41 + 5 + 12,) float
        Cloud descriptors and distance moments of :func:`surface_quadrature`, then the
        exponent-function samples of ``extended-3d-v1``'s ``model`` level.
    """
    from ..descriptors import cloud_descriptors, distance_moments
    from .model import _model_level

    q = _extended(params)
    pts, w = surface_quadrature(q)
    dpts, dw = surface_quadrature(q, DISTANCE_RESOLUTION)
    return np.concatenate([cloud_descriptors(pts, w), distance_moments(dpts, dw, all_pairs=True),
                           _model_level(q)])


def surface_level(raw: np.ndarray) -> np.ndarray:
    """The projected surface level of a raw vector (:func:`surface_raw`)."""
    from .. import _signature_extended3d as c

    return (((np.asarray(raw, float) - c.MEAN) / c.SPREAD) @ c.PROJECTION) * c.WEIGHT


__all__ = ["DISTANCE_RESOLUTION", "SURFACE_RESOLUTION", "surface_level", "surface_quadrature",
           "surface_raw"]
