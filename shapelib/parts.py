"""The frozen result of :func:`shapelib.decompose`: a shape as a set of superquadric parts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from .errors import InvalidParameterError
from .result import FitResult, _jsonable


def _ro(a: Any, dtype: Any = None) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Part:
    """One part of a decomposition.

    Attributes
    ----------
    fit : FitResult
        The part's fit (plain :class:`~shapelib.result.FitResult` or
        :class:`~shapelib.extended_result.ExtendedFitResult`) on exactly its points.
    indices : (k,) int
        Indices of the part's points in the decomposed cloud, ascending, read-only.
    point_share : float in (0, 1]
        ``k / N``: the fraction of the cloud the part explains.
    volume_share : float in (0, 1]
        The part's model volume (area in 2D) over the sum of every part's (overlaps counted in
        each part).
    """

    fit: FitResult
    indices: np.ndarray = field(repr=False)
    point_share: float
    volume_share: float

    @property
    def params(self) -> Any:
        """The part's model: :class:`~shapelib.params.SuperquadricParams` or
        :class:`~shapelib.extended.ExtendedParams`, world units."""
        return self.fit.params

    @property
    def eof(self) -> float:
        """The part fit's weighted EOF on its own points (see :attr:`FitResult.eof`)."""
        return float(self.fit.eof)

    @property
    def volume(self) -> float:
        return float(self.fit.volume)

    def to_dict(self) -> dict[str, Any]:
        """``params`` (the params dict), ``point_share``, ``volume_share``, ``eof``,
        ``indices``, ``weights`` (None when every weight is 1) and ``fit`` (its to_dict)."""
        w = np.asarray(self.fit.weights, float)
        return {
            "params": self.params.to_dict(),
            "point_share": float(self.point_share),
            "volume_share": float(self.volume_share),
            "eof": self.eof,
            "indices": np.asarray(self.indices).tolist(),
            "weights": None if bool(np.all(w == 1.0)) else w.tolist(),
            "fit": self.fit.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Part:
        """Inverse of :meth:`to_dict`."""
        return cls(fit=fit_result_from_dict(d["fit"], weights=d.get("weights")),
                   indices=_ro(d["indices"], int), point_share=float(d["point_share"]),
                   volume_share=float(d["volume_share"]))


def fit_result_from_dict(d: dict[str, Any], weights: Any = None) -> FitResult:
    """A :class:`FitResult` (or ``ExtendedFitResult``) from its :meth:`~FitResult.to_dict`.

    ``to_dict`` keeps no points; the rebuilt result has ``points=None`` (its stored
    ``metrics["residual_profile"]`` stands in for them) and the given per-point ``weights``
    (ones when None; inliers are the weights >= ``TOL.robust_min_weight``).
    """
    from .defaults import TOL
    from .extended_result import ExtendedFitResult, result_from_dict

    params = result_from_dict(d)
    n = int(d["n_points"])
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    if w.shape != (n,):
        raise InvalidParameterError(f"weights must have {n} entries, got {w.shape}")
    cls = ExtendedFitResult if d.get("model") == "extended" else FitResult
    return cls(model=d["model"], params=params, eof=float(d["eof"]), eof_name=d["eof_name"],
               success=bool(d["success"]), message=d["message"], nfev=int(d["nfev"]),
               runtime_s=float(d["runtime_s"]), inliers=_ro(w >= TOL.robust_min_weight),
               weights=_ro(w), n_points=n, config=dict(d.get("config", {})),
               metrics=dict(d.get("metrics", {})),
               history=tuple(d.get("history", ())),
               requested=dict(d.get("fit_kwargs") or {}),
               provenance=dict(d.get("provenance") or {}))


@dataclass(frozen=True)
class PartsResult:
    """Outcome of :func:`shapelib.decompose`: the shape as a union of superquadric parts.

    Attributes
    ----------
    parts : tuple of Part
        The parts, in the order the decomposition found them (:meth:`canonical` orders them).
    eof : float
        Sum of the parts' EOFs (each a weighted sum over its own points).
    eof_name : str
    success : bool
        True when every part's fit converged.
    message : str
        The number of parts and why the decomposition stopped (and any part that did not
        converge).
    nfev : int
        Residual evaluations over every fit tried, rejected splits included.
    runtime_s : float
        Wall-clock time, seconds.
    n_points : int
    config : dict
        The call's resolved arguments: ``decompose(points, **config)`` reproduces the result.
    metrics : dict
        ``criterion`` (``"bic"``), ``bic`` (final value), ``history`` (one record per split
        tried: ``part``, ``n_parts``, ``bic``, ``accepted``, ``how``), ``rms_radial`` (every
        point to its own part, world units), ``single_rms_radial`` (the same for the single
        fit), ``frame`` (``centre`` (d,), ``rotation`` (d, d) columns = the whole cloud's
        canonical axes; see :meth:`canonical`), ``n_fits``, ``versions``.
    model : str
        Always ``"parts"`` (a class attribute).
    """

    parts: tuple[Part, ...]
    eof: float
    eof_name: str
    success: bool
    message: str
    nfev: int
    runtime_s: float
    n_points: int
    config: dict[str, Any]
    metrics: dict[str, Any]

    model: ClassVar[str] = "parts"

    # -------------------------------------------------------------- structure
    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return int(self.parts[0].params.dim)

    @property
    def n_parts(self) -> int:
        return len(self.parts)

    @property
    def part_model(self) -> str:
        """Model of every part: ``"superquadric"`` or ``"extended"``."""
        return str(self.config["model"])

    @property
    def labels(self) -> np.ndarray:
        """(N,) int: the index in :attr:`parts` of each point's part."""
        out = np.empty(self.n_points, dtype=int)
        for k, p in enumerate(self.parts):
            out[p.indices] = k
        out.setflags(write=False)
        return out

    @property
    def volume(self) -> float:
        """Sum of the parts' volumes (areas in 2D); overlaps count in each part."""
        return float(sum(p.volume for p in self.parts))

    # -------------------------------------------------------------- geometry
    @property
    def surface(self) -> Any:
        """The union of the parts as a :class:`~shapelib.segment.UnionSurface`."""
        from .segment import UnionSurface

        return UnionSurface([p.fit for p in self.parts])

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` points (n, d) spread evenly over the union's boundary, world coordinates."""
        return self.surface.sample_surface(int(n), seed=seed)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        """``min_k F_k(x)`` (N,): below 1 inside the union."""
        return self.surface.inside_outside(x)

    def radial_distance(self, x: np.ndarray) -> np.ndarray:
        """Signed radial distance (N,) of world points to the nearest part's surface."""
        return self.surface.radial_distance(x)

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Unit normals (N, d) of the nearest part's surface."""
        return self.surface.normals(x)

    def mesh(self, resolution: int = 48) -> Any:
        """3D: one ``trimesh.Trimesh`` holding every part's closed mesh (overlaps are kept),
        with ``mesh.metadata["part_index"]`` (F,) int giving each face's part.  2D: a list
        of closed polylines (n, 2), one per part."""
        meshes = [p.fit.mesh(resolution) for p in self.parts]
        if self.dim == 2:
            return meshes
        import trimesh

        out = trimesh.util.concatenate(meshes)
        out.metadata["part_index"] = np.concatenate(
            [np.full(len(m.faces), k, dtype=int) for k, m in enumerate(meshes)])
        return out

    # -------------------------------------------------------------- canonical form
    def canonical(self) -> PartsResult:
        """The parts in a canonical order, expressed in the whole's canonical frame.

        The frame is ``metrics["frame"]``: the centroid of the decomposed cloud and its
        principal axes (largest variance first, each signed so the third moment of the points
        along it is positive, the last one flipped if needed to make a proper rotation).  Each
        part's params are moved into it (``x' = R^T (x - c)``) and replaced by their canonical
        representative (:func:`shapelib.canonical.canonical` at the part's noise level).
        Parts are ordered by volume share, then point share (both descending), then the
        canonical centre's coordinates.  The result's frame is the identity, so
        ``canonical()`` of it returns the same parts.
        """
        from .canonical import canonical

        frame = self.metrics["frame"]
        c = np.asarray(frame["centre"], float)
        rot = np.asarray(frame["rotation"], float)
        moved = []
        for p in self.parts:
            q = p.params.replace(rotation=rot.T @ p.params.rotation,
                                 translation=rot.T @ (p.params.translation - c))
            q = canonical(q, noise=p.fit.noise_level)
            pts = None if p.fit.points is None else _ro((p.fit.points - c) @ rot)
            moved.append(dataclasses.replace(p, fit=dataclasses.replace(p.fit, params=q,
                                                                         points=pts)))

        def key(p: Part) -> tuple[float, ...]:
            t = np.round(np.asarray(p.params.translation), 12)
            return (-round(p.volume_share, 12), -round(p.point_share, 12), *t.tolist())

        moved.sort(key=key)
        d = len(c)
        metrics = {**self.metrics, "frame": {"centre": [0.0] * d,
                                             "rotation": np.eye(d).tolist()},
                   "canonical_from": {"centre": c.tolist(), "rotation": rot.tolist()}}
        return dataclasses.replace(self, parts=tuple(moved), metrics=metrics)

    # -------------------------------------------------------------- signatures
    @cached_property
    def signature(self) -> np.ndarray:
        """Pose-invariant signature of the part set (see :mod:`shapelib.signature`)."""
        from .signature import signature

        return signature(self)

    @property
    def signature_space(self) -> str:
        """Name of the signature space of :attr:`signature`."""
        from .signature import space_for

        return space_for(self)

    # -------------------------------------------------------------- export
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``model`` (``"parts"``), ``dim``, ``part_model``, ``n_parts``, ``parts``
        (each :meth:`Part.to_dict`), ``eof``, ``eof_name``, ``volume``, ``success``,
        ``message``, ``nfev``, ``runtime_s``, ``n_points``, ``metrics``, ``config``."""
        return {
            "model": self.model,
            "dim": self.dim,
            "part_model": self.part_model,
            "n_parts": self.n_parts,
            "parts": [p.to_dict() for p in self.parts],
            "eof": float(self.eof),
            "eof_name": self.eof_name,
            "volume": self.volume,
            "success": bool(self.success),
            "message": self.message,
            "nfev": int(self.nfev),
            "runtime_s": float(self.runtime_s),
            "n_points": int(self.n_points),
            "metrics": _jsonable(self.metrics),
            "config": _jsonable(self.config),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PartsResult:
        """Inverse of :meth:`to_dict` (parts' fits keep no points, see
        :func:`fit_result_from_dict`)."""
        if d.get("model") != "parts":
            raise InvalidParameterError(
                f"not a parts result: model is {d.get('model')!r}, expected 'parts'")
        parts = tuple(Part.from_dict(p) for p in d["parts"])
        if not parts:
            raise InvalidParameterError("a parts result needs at least one part")
        return cls(parts=parts, eof=float(d["eof"]), eof_name=d["eof_name"],
                   success=bool(d["success"]), message=d["message"], nfev=int(d["nfev"]),
                   runtime_s=float(d["runtime_s"]), n_points=int(d["n_points"]),
                   config=dict(d["config"]), metrics=dict(d["metrics"]))


def parts_from_dict(d: dict[str, Any]) -> PartsResult:
    """:meth:`PartsResult.from_dict` as a function (for storage code)."""
    return PartsResult.from_dict(d)


__all__ = ["Part", "PartsResult", "fit_result_from_dict", "parts_from_dict"]
