"""Sliced contours: a 3D cloud as a stack of extended superellipses, lofted into a mesh.

The cloud is cut into layers of equal thickness along an axis (the principal axis by
default).  Each layer's points, projected onto the layer plane, get an extended superellipse
(:func:`shapelib.fit` with ``model="extended"`` on (N, 2) points).  Consecutive contours are
joined by a loft: every contour is sampled along the same world directions from its own centre
(the model is star-shaped, so each ray meets it once), and the rings are stitched with
triangles; two cones close the ends.  The mesh is watertight by construction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidParameterError


@dataclass(frozen=True)
class SliceDefaults:
    """Defaults of :func:`slice_fit`.

    Attributes
    ----------
    n_slices : int
        Layers when no ``thickness`` is given.
    min_points : int
        Layers with fewer points are skipped.
    control_points : (int, int)
        Control points of each layer's extended superellipse.
    ring : int
        Points per contour in the loft.
    """

    n_slices: int = 12
    min_points: int = 30
    control_points: tuple[int, int] = (1, 6)
    ring: int = 96


SLICE = SliceDefaults()


@dataclass(frozen=True)
class SliceResult:
    """Outcome of :func:`slice_fit`.

    Attributes
    ----------
    axis : (3,) float
        Unit slicing direction.
    basis : (3, 2) float
        Orthonormal in-plane axes ``u, v`` (columns); layer coordinates are
        ``(x - origin) @ basis``.
    origin : (3,) float
        Reference point (the cloud's centroid).
    heights : (L,) float
        Height of each fitted layer's mid-plane along ``axis``, relative to ``origin``.
    thickness : float
    layers : tuple of FitResult
        2D extended fits, in layer coordinates.
    n_params : int
        Total parameters over the layers (``5 + p`` each).
    rms_in_plane : float
        RMS radial distance of the points to their own layer's contour (world units).
    n_points : int
        Points in fitted layers.
    runtime_s : float
    config : dict
        The arguments, and ``skipped_layers`` (as :attr:`skipped`).
    skipped : tuple of dict
        Every layer not fitted: ``{"layer", "height", "n_points", "reason"}`` (reason
        ``"fewer than min_points"``, ``"degenerate"`` or ``"implausible contour"``).
    """

    axis: np.ndarray
    basis: np.ndarray
    origin: np.ndarray
    heights: np.ndarray
    thickness: float
    layers: tuple[Any, ...] = field(repr=False)
    n_params: int
    rms_in_plane: float
    n_points: int
    runtime_s: float
    config: dict[str, Any]
    skipped: tuple[dict[str, Any], ...] = ()

    model = "sliced"
    dim = 3

    def contours(self, ring: int = SLICE.ring) -> np.ndarray:
        """World points (L, ring, 3) of every contour along common directions."""
        phi = np.linspace(-np.pi, np.pi, int(ring), endpoint=False)
        dirs = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        out = []
        for h, lay in zip(self.heights, self.layers, strict=True):
            p = lay.params
            q = (dirs @ p.rotation) / p.size  # world directions -> scaled object directions
            uv = p._on_rays(q / np.linalg.norm(q, axis=1, keepdims=True))
            out.append(self._lift(uv, h))
        return np.asarray(out)

    def _lift(self, uv: np.ndarray, h: float) -> np.ndarray:
        return self.origin + h * self.axis + uv @ self.basis.T

    def mesh(self, ring: int = SLICE.ring):
        """Closed, watertight ``trimesh.Trimesh`` lofted through the contours."""
        import trimesh

        rings = self.contours(ring)
        n_l, m = rings.shape[0], rings.shape[1]
        verts = [rings.reshape(-1, 3)]
        idx = np.arange(n_l * m).reshape(n_l, m)
        nxt = np.roll(idx, -1, axis=1)
        faces = [np.stack([idx[:-1], nxt[:-1], nxt[1:]], axis=-1).reshape(-1, 3),
                 np.stack([idx[:-1], nxt[1:], idx[1:]], axis=-1).reshape(-1, 3)]
        half = 0.5 * self.thickness
        ends = []
        for k, sign in ((0, -1.0), (n_l - 1, 1.0)):
            c = self._lift(self.layers[k].params.translation, self.heights[k] + sign * half)
            ends.append(c)
        verts.append(np.asarray(ends))
        south, north = n_l * m, n_l * m + 1
        faces.append(np.stack([np.full(m, south), nxt[0], idx[0]], axis=-1))
        faces.append(np.stack([np.full(m, north), idx[-1], nxt[-1]], axis=-1))
        mesh = trimesh.Trimesh(vertices=np.vstack(verts), faces=np.vstack(faces), process=False)
        if mesh.volume < 0:
            mesh.invert()
        return mesh

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` area-weighted points (n, 3) on the lofted mesh."""
        m = self.mesh()
        rng = np.random.default_rng(seed)
        area = m.area_faces
        face = rng.choice(len(area), size=int(n), p=area / area.sum())
        u, v = rng.random(int(n)), rng.random(int(n))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = m.triangles[face]
        return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Normals (N, 3) of the mesh face nearest (by centroid) to each point."""
        from scipy.spatial import cKDTree

        m = self.mesh()
        _, i = cKDTree(m.triangles_center).query(np.atleast_2d(x))
        return np.asarray(m.face_normals[i])

    def to_dict(self) -> dict[str, Any]:
        from .result import _jsonable

        return {"model": "sliced", "axis": self.axis.tolist(), "basis": self.basis.tolist(),
                "origin": self.origin.tolist(), "heights": self.heights.tolist(),
                "thickness": self.thickness, "n_params": self.n_params,
                "rms_in_plane": self.rms_in_plane, "n_points": self.n_points,
                "runtime_s": self.runtime_s,
                "layers": [lay.to_dict() for lay in self.layers],
                "skipped_layers": _jsonable(list(self.skipped)),
                "config": _jsonable(self.config)}


def _axis(x: np.ndarray, axis: Any) -> np.ndarray:
    if axis is None:
        from .moments import principal_frame

        return principal_frame(x)[1][:, 0]
    if isinstance(axis, int | np.integer) and not isinstance(axis, bool):
        if not 0 <= int(axis) <= 2:
            raise InvalidParameterError(f"axis must be 0, 1, 2, a 3-vector or None; got {axis}")
        return np.eye(3)[int(axis)]
    a = np.asarray(axis, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        raise InvalidParameterError(f"axis must be 0, 1, 2, a non-zero 3-vector or None; "
                                    f"got {axis!r}")
    return a / np.linalg.norm(a)


def slice_fit(points: Any, *, axis: Any = None, thickness: float | None = None,
              n_slices: int | None = None, control_points: Any = SLICE.control_points,
              min_points: int = SLICE.min_points, seed: int = 0,
              **fit_options: Any) -> SliceResult:
    """Fit an extended superellipse to every layer of a 3D cloud and loft them.

    Parameters
    ----------
    points : (N, 3) array_like
    axis : None, {0, 1, 2} or (3,) float
        Slicing direction: the principal (largest-variance) axis, a world axis, or a vector.
    thickness : float > 0, optional
        Layer thickness (world units); default: the extent along the axis / ``n_slices``.
    n_slices : int, optional
        Number of layers when ``thickness`` is not given (default 12).
    control_points : int or (int, int)
        Control points of each layer's exponent spline.
    min_points : int
        Layers with fewer points are skipped.
    seed : int
    **fit_options
        Passed to each layer's :func:`shapelib.fit`.
    """
    from .fit import fit
    from .validate import check_points

    t0 = time.perf_counter()
    x = check_points(points, dim=3)
    a = _axis(x, axis)
    if thickness is not None and not (isinstance(thickness, int | float) and thickness > 0):
        raise InvalidParameterError(f"thickness must be a number > 0, got {thickness!r}")
    if n_slices is not None and (isinstance(n_slices, bool) or not isinstance(n_slices, int)
                                 or n_slices < 2):
        raise InvalidParameterError(f"n_slices must be an integer >= 2, got {n_slices!r}")
    if isinstance(min_points, bool) or not isinstance(min_points, int) or min_points < 10:
        raise InvalidParameterError(f"min_points must be an integer >= 10, got {min_points!r}")
    origin = x.mean(axis=0)
    h = (x - origin) @ a
    lo, hi = float(h.min()), float(h.max())
    t = float(thickness) if thickness is not None else (hi - lo) / (n_slices or SLICE.n_slices)
    n_layers = max(1, int(np.ceil((hi - lo) / t - 1e-9)))
    if n_layers > 500:
        raise InvalidParameterError(f"thickness {t:g} gives {n_layers} layers; at most 500")
    # in-plane basis: any orthonormal pair perpendicular to the axis, fixed for all layers
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    basis = np.stack([u, np.cross(a, u)], axis=1)
    k = np.minimum(((h - lo) / t).astype(int), n_layers - 1)
    layers: list[Any] = []
    heights, sq, n_used = [], 0.0, 0
    skipped: list[dict[str, Any]] = []
    opts = dict(fit_options, model="extended", control_points=control_points, seed=seed)
    for j in range(n_layers):
        sel = k == j
        where = {"layer": j, "height": lo + (j + 0.5) * t, "n_points": int(sel.sum())}
        if sel.sum() < min_points:
            skipped.append({**where, "reason": "fewer than min_points"})
            continue
        uv = (x[sel] - origin) @ basis
        try:
            res = fit(uv, **opts)
        except ValueError:  # InvalidPointsError: a degenerate (collinear) layer
            skipped.append({**where, "reason": "degenerate"})
            continue
        # an end layer that cuts a cap projects to a filled disc, not a contour; its fit can
        # run away.  Keep only contours no larger than the points they came from (+ 25%).
        reach = float(np.max(np.linalg.norm(uv - uv.mean(axis=0), axis=1)))
        line = res.mesh(32)
        if np.max(np.linalg.norm(line - uv.mean(axis=0), axis=1)) > 1.25 * reach:
            skipped.append({**where, "reason": "implausible contour"})
            continue
        layers.append(res)
        heights.append(lo + (j + 0.5) * t)
        r = res.radial_distance(uv)
        sq += float(r @ r)
        n_used += int(sel.sum())
    if len(layers) < 2:
        raise InvalidParameterError(f"only {len(layers)} layer(s) had >= {min_points} points; "
                                    "use a larger thickness")
    return SliceResult(
        axis=a, basis=basis, origin=origin, heights=np.asarray(heights), thickness=t,
        layers=tuple(layers), n_params=int(sum(5 + lay.params.controls.size for lay in layers)),
        rms_in_plane=float(np.sqrt(sq / max(n_used, 1))), n_points=n_used,
        runtime_s=time.perf_counter() - t0, skipped=tuple(skipped),
        config={"axis": a.tolist(), "thickness": t, "control_points": control_points,
                "min_points": min_points, "seed": seed, "skipped_layers": skipped,
                **fit_options},
    )


__all__ = ["SLICE", "SliceDefaults", "SliceResult", "slice_fit"]
