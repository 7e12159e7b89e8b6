"""Segmentation and recovery: split a cloud where one model does not fit, fit each part.

After a fit, the worst misfit inside a concavity marks where a part ends (the neck of a
snowman, the gap between two bones).  The method's recipe, as implemented here:

1. Errors: signed radial distances of the points to the fitted surface (+ outside).
2. Concavity: points deeper than ``concavity`` (fraction of the RMS radius) inside the convex
   hull of the cloud.  The split point ``x0`` is the concave point of largest ``|error|``.
3. Splitting line (2D) / plane (3D) through ``x0``: the unit normal ``n`` and the band
   half-width ``d`` minimising the standard deviation of the errors of the points in the band
   ``|n . (x - x0)| < d`` (a grid of orientations and widths, then a Nelder-Mead polish of the
   orientation on a Gaussian-weighted band).  Along a neck the band holds points with one
   common error; across it, points of every error.
4. Split the points by the side of the plane, fit each part, and keep the split when the
   parts' summed squared radial errors fall below ``1 - min_gain`` times the parent's.
   Recurse while it pays: ``max_depth``, ``min_points`` per part.

:func:`segment_fit` returns a :class:`SegmentResult`: the tree, the leaves, a combined EOF, and
the union surface (``sample_surface``, ``mesh``, ``normals``, ``inside_outside``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from .errors import InvalidParameterError


@dataclass(frozen=True)
class SegmentDefaults:
    """Defaults of :func:`segment_fit`.

    Attributes
    ----------
    max_depth : int
        Deepest split level (the root is depth 0).
    min_points : int
        Fewest points a part may have.
    min_gain : float
        A split is kept when the children's summed squared radial errors are below
        ``(1 - min_gain)`` times the parent's.
    concavity : float
        Depth inside the convex hull (fraction of the RMS radius) that makes a point concave.
    bands : tuple of float
        Band half-widths ``d`` tried, fractions of the RMS radius.
    min_band_points : int
        Fewest points a band must hold for its standard deviation to count.
    n_orientations : int
        Normals on the half-sphere (3D) or half-circle (2D) of the orientation grid.
    control_points : (int, int)
        Control points of each part's extended fit.
    """

    max_depth: int = 3
    min_points: int = 150
    min_gain: float = 0.25
    concavity: float = 0.03
    bands: tuple[float, ...] = (0.03, 0.06, 0.1)
    min_band_points: int = 12
    n_orientations: int = 200
    control_points: tuple[int, int] = (1, 6)


SEG = SegmentDefaults()


@dataclass(frozen=True)
class SplitPlane:
    """A splitting plane (line in 2D): ``n . (x - point) = 0``, band half-width ``d``."""

    point: np.ndarray
    normal: np.ndarray
    d: float
    band_std: float

    def to_dict(self) -> dict[str, Any]:
        return {"point": self.point.tolist(), "normal": self.normal.tolist(), "d": self.d,
                "band_std": self.band_std}


@dataclass(frozen=True)
class SegmentNode:
    """One node of the segmentation tree.

    Attributes
    ----------
    indices : (k,) int
        Indices of this node's points in the input.
    fit : FitResult
        The model fitted to them.
    sse : float
        Sum of squared radial errors of the fit (world units^2).
    plane : SplitPlane or None
        How the node was split (None for a leaf).
    children : tuple of SegmentNode
    depth : int
    """

    indices: np.ndarray = field(repr=False)
    fit: Any
    sse: float
    plane: SplitPlane | None = None
    children: tuple[SegmentNode, ...] = ()
    depth: int = 0
    note: str = ""

    @property
    def leaves(self) -> list[SegmentNode]:
        if not self.children:
            return [self]
        return [leaf for c in self.children for leaf in c.leaves]

    def to_dict(self) -> dict[str, Any]:
        return {"n_points": int(len(self.indices)), "depth": self.depth, "sse": self.sse,
                "fit": self.fit.to_dict(), "note": self.note,
                "plane": None if self.plane is None else self.plane.to_dict(),
                "children": [c.to_dict() for c in self.children]}


class UnionSurface:
    """The boundary of a union of closed models (each with ``sample_surface``,
    ``inside_outside``, ``normals``, ``mesh``): what a segmented fit describes."""

    def __init__(self, parts: list[Any]) -> None:
        if not parts:
            raise InvalidParameterError("a union needs at least one part")
        self.parts = list(parts)
        self.dim = int(self.parts[0].sample_surface(1).shape[1])

    def _sizes(self) -> np.ndarray:
        out = []
        for p in self.parts:
            m = p.mesh(32)
            if self.dim == 3:
                out.append(float(m.area))
            else:
                out.append(float(np.sum(np.linalg.norm(np.roll(m, -1, axis=0) - m, axis=1))))
        return np.asarray(out)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        """``min_k F_k(x)`` (N,): < 1 inside the union."""
        return np.min([p.inside_outside(x) for p in self.parts], axis=0)

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` points (n, d) spread evenly over the union's boundary (parts' surfaces minus
        what lies inside another part)."""
        rng = np.random.default_rng(seed)
        n = int(n)
        area = self._sizes()
        pools = []
        for k, p in enumerate(self.parts):
            m = int(np.ceil(2.0 * n * area[k] / area.sum())) + 8
            s = p.sample_surface(m, seed=int(rng.integers(2**31)))
            keep = np.ones(len(s), bool)
            for j, q in enumerate(self.parts):
                if j != k:
                    keep &= q.inside_outside(s) >= 1.0
            pools.append(s[keep])
        pool = np.vstack(pools)
        if len(pool) == 0:  # pragma: no cover - one part swallowing every other
            pool = self.parts[0].sample_surface(n, seed=seed)
        return pool[rng.choice(len(pool), n, replace=len(pool) < n)]

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Normals (N, d) of the part whose surface is nearest to each point."""
        x = np.atleast_2d(x)
        dist = np.stack([np.abs(p.radial_distance(x)) for p in self.parts])
        owner = np.argmin(dist, axis=0)
        out = np.empty_like(x, dtype=float)
        for k, p in enumerate(self.parts):
            sel = owner == k
            if sel.any():
                out[sel] = p.normals(x[sel])
        return out

    def radial_distance(self, x: np.ndarray) -> np.ndarray:
        """Signed radial distance (N,) to the nearest part."""
        dist = np.stack([p.radial_distance(np.atleast_2d(x)) for p in self.parts])
        return dist[np.argmin(np.abs(dist), axis=0), np.arange(dist.shape[1])]

    def mesh(self, resolution: int = 48):
        """3D: the parts' meshes concatenated (each closed; overlaps are not removed).
        2D: a list of closed polylines."""
        if self.dim == 2:
            return [p.mesh(resolution) for p in self.parts]
        import trimesh

        return trimesh.util.concatenate([p.mesh(resolution) for p in self.parts])


@dataclass(frozen=True)
class SegmentResult:
    """Outcome of :func:`segment_fit`.

    Attributes
    ----------
    root : SegmentNode
        The tree (root fit on every point).
    parts : tuple of FitResult
        Leaf fits.
    labels : (N,) int
        Leaf index of each input point.
    eof : float
        Combined EOF: the sum of the leaves' EOFs (each a sum over its own points).
    eof_name : str
    rms_radial : float
        RMS radial distance of every point to its own part (world units).
    single_rms_radial : float
        The same for the root's single model.
    n_params : int
        Total parameters of the leaves.
    n_points : int
    runtime_s : float
    config : dict
    """

    root: SegmentNode
    parts: tuple[Any, ...]
    labels: np.ndarray = field(repr=False)
    eof: float
    eof_name: str
    rms_radial: float
    single_rms_radial: float
    n_params: int
    n_points: int
    runtime_s: float
    config: dict[str, Any]

    model = "segmented"

    @property
    def surface(self) -> UnionSurface:
        return UnionSurface(list(self.parts))

    @property
    def dim(self) -> int:
        return self.parts[0].dim

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        return self.surface.sample_surface(n, seed)

    def mesh(self, resolution: int = 48):
        return self.surface.mesh(resolution)

    def normals(self, x: np.ndarray) -> np.ndarray:
        return self.surface.normals(x)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        return self.surface.inside_outside(x)

    def to_dict(self) -> dict[str, Any]:
        from .result import _jsonable

        return {"model": "segmented", "dim": self.dim, "n_parts": len(self.parts),
                "eof": self.eof, "eof_name": self.eof_name, "rms_radial": self.rms_radial,
                "single_rms_radial": self.single_rms_radial, "n_params": self.n_params,
                "n_points": self.n_points, "runtime_s": self.runtime_s,
                "parts": [p.to_dict() for p in self.parts], "tree": self.root.to_dict(),
                "config": _jsonable(self.config)}


# ------------------------------------------------------------------------------ splitting
def _directions(dim: int, m: int) -> np.ndarray:
    """``m`` unit normals spread over the half-sphere (3D, Fibonacci) or half-circle (2D)."""
    if dim == 2:
        a = np.pi * (np.arange(m) + 0.5) / m
        return np.stack([np.cos(a), np.sin(a)], axis=1)
    k = np.arange(m) + 0.5
    z = k / m  # z in (0, 1): the upper half-sphere
    r = np.sqrt(1 - z * z)
    phi = np.pi * (1 + 5**0.5) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _angles_to_normal(a: np.ndarray, dim: int) -> np.ndarray:
    if dim == 2:
        return np.array([np.cos(a[0]), np.sin(a[0])])
    return np.array([np.cos(a[1]) * np.cos(a[0]), np.cos(a[1]) * np.sin(a[0]), np.sin(a[1])])


def _normal_to_angles(n: np.ndarray) -> np.ndarray:
    if n.size == 2:
        return np.array([np.arctan2(n[1], n[0])])
    return np.array([np.arctan2(n[1], n[0]), np.arcsin(np.clip(n[2], -1, 1))])


def hull_depth(x: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point to the boundary of the cloud's convex hull (>= 0)."""
    try:
        eq = ConvexHull(x).equations
    except QhullError:  # pragma: no cover - degenerate part
        return np.zeros(len(x))
    return np.maximum(-(x @ eq[:, :-1].T + eq[:, -1]).max(axis=1), 0.0)


def find_split(x: np.ndarray, err: np.ndarray, *, concavity: float = SEG.concavity,
               bands: tuple[float, ...] = SEG.bands, min_band_points: int = SEG.min_band_points,
               min_points: int = SEG.min_points, n_orientations: int = SEG.n_orientations
               ) -> SplitPlane | None:
    """The splitting plane of :mod:`shapelib.segment` step 2-3, or None when no concave point
    allows a split with at least ``min_points`` on each side.

    Parameters
    ----------
    x : (N, d) float
        Points.
    err : (N,) float
        Signed errors of the current fit at the points.
    """
    dim = x.shape[1]
    rms = float(np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1))))
    depth = hull_depth(x)
    concave = np.flatnonzero(depth > concavity * rms)
    if concave.size == 0:
        return None
    dirs = _directions(dim, n_orientations)
    order = concave[np.argsort(-np.abs(err[concave]))]
    for i0 in order[:5]:  # the worst concave point first; a few fall-backs if it cannot split
        x0 = x[i0]
        proj = (x - x0) @ dirs.T  # (N, M)
        n_pos = (proj > 0).sum(axis=0)
        ok_side = (n_pos >= min_points) & (len(x) - n_pos >= min_points)
        if not ok_side.any():
            continue
        best: tuple[float, int, float] | None = None
        for dfrac in bands:
            d = dfrac * rms
            inb = np.abs(proj) < d
            cnt = inb.sum(axis=0)
            s1 = (inb * err[:, None]).sum(axis=0)
            s2 = (inb * (err**2)[:, None]).sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                std = np.sqrt(np.maximum(s2 / cnt - (s1 / cnt) ** 2, 0.0))
            std[(cnt < min_band_points) | ~ok_side] = np.inf
            j = int(np.argmin(std))
            if np.isfinite(std[j]) and (best is None or std[j] < best[0]):
                best = (float(std[j]), j, d)
        if best is None:
            continue
        std0, j, d = best
        normal = _polish_normal(x, err, x0, dirs[j], d)
        side = (x - x0) @ normal > 0
        if min(side.sum(), (~side).sum()) < min_points:
            normal = dirs[j]
        return SplitPlane(point=x0.copy(), normal=normal, d=float(d), band_std=std0)
    return None


def _polish_normal(x: np.ndarray, err: np.ndarray, x0: np.ndarray, n0: np.ndarray,
                   d: float) -> np.ndarray:
    """Nelder-Mead on the orientation, with a Gaussian-weighted band (a smooth objective)."""
    dim = x.shape[1]
    y = x - x0

    def weighted_std(a: np.ndarray) -> float:
        w = np.exp(-0.5 * ((y @ _angles_to_normal(a, dim)) / d) ** 2)
        sw = w.sum()
        if sw < 3.0:
            return np.inf
        m = (w @ err) / sw
        return float(np.sqrt(max((w @ (err - m) ** 2) / sw, 0.0)))

    a0 = _normal_to_angles(n0)
    res = minimize(weighted_std, a0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 80 * dim})
    n = _angles_to_normal(res.x if res.fun <= weighted_std(a0) else a0, dim)
    return n / np.linalg.norm(n)


# ------------------------------------------------------------------------------ driver
def _sse(fit: Any, x: np.ndarray) -> float:
    r = fit.radial_distance(x)
    return float(r @ r)


def segment_fit(points: Any, *, model: str = "extended", max_depth: int = SEG.max_depth,
                min_points: int = SEG.min_points, min_gain: float = SEG.min_gain,
                control_points: Any = SEG.control_points, seed: int = 0,
                **fit_options: Any) -> SegmentResult:
    """Segment a cloud into parts and fit a model to each (see module docstring).

    Parameters
    ----------
    points : (N, 3) or (N, 2) array_like
    model : {"extended", "superquadric"}
        Model of every part.
    max_depth : int >= 0
        Deepest split level (0: no split, the single fit).
    min_points : int
        Fewest points per part.
    min_gain : float in [0, 1)
        Fractional drop of the summed squared radial error a split must achieve.
    control_points : int or (int, int)
        Extended fits' control points per exponent.
    seed : int
    **fit_options
        Passed to :func:`shapelib.fit` (``eof``, ``robust``, ``optimizer``...).

    Returns
    -------
    SegmentResult
    """
    from .fit import fit
    from .validate import check_points

    t0 = time.perf_counter()
    x = check_points(points)
    if isinstance(max_depth, bool) or not isinstance(max_depth, int | np.integer) \
            or max_depth < 0:
        raise InvalidParameterError(f"max_depth must be an integer >= 0, got {max_depth!r}")
    if isinstance(min_points, bool) or not isinstance(min_points, int | np.integer) \
            or min_points < 10:
        raise InvalidParameterError(f"min_points must be an integer >= 10, got {min_points!r}")
    if not (isinstance(min_gain, int | float) and 0 <= min_gain < 1):
        raise InvalidParameterError(f"min_gain must be in [0, 1), got {min_gain!r}")
    if str(model).lower() not in ("extended", "superquadric", "superellipse"):
        raise InvalidParameterError(f"model must be 'extended' or 'superquadric', got {model!r}")
    opts = dict(fit_options, seed=seed, model=model)
    if model == "extended":
        opts["control_points"] = control_points

    def fit_part(idx: np.ndarray):
        return fit(x[idx], **opts)

    def grow(idx: np.ndarray, res: Any, depth: int) -> SegmentNode:
        sse = _sse(res, x[idx])
        if depth >= max_depth or len(idx) < 2 * min_points:
            return SegmentNode(idx, res, sse, depth=depth, note="leaf: depth or size limit")
        err = res.radial_distance(x[idx])
        plane = find_split(x[idx], err, min_points=min_points)
        if plane is None:
            return SegmentNode(idx, res, sse, depth=depth, note="leaf: no concave split")
        side = (x[idx] - plane.point) @ plane.normal > 0
        parts = [idx[side], idx[~side]]
        fits = [fit_part(p) for p in parts]
        sse_children = sum(_sse(f, x[p]) for f, p in zip(fits, parts, strict=True))
        if sse_children >= (1.0 - min_gain) * sse:
            return SegmentNode(idx, res, sse, depth=depth,
                               note=f"leaf: split gained {1 - sse_children / sse:.1%}")
        kids = tuple(grow(p, f, depth + 1) for p, f in zip(parts, fits, strict=True))
        return SegmentNode(idx, res, sse, plane=plane, children=kids, depth=depth,
                           note=f"split gained {1 - sse_children / sse:.1%}")

    root_fit = fit_part(np.arange(len(x)))
    root = grow(np.arange(len(x)), root_fit, 0)
    leaves = root.leaves
    labels = np.empty(len(x), dtype=int)
    for k, leaf in enumerate(leaves):
        labels[leaf.indices] = k
    labels.setflags(write=False)
    parts = tuple(leaf.fit for leaf in leaves)
    n_params = sum(int(getattr(p.params, "n_params", 11 if p.dim == 3 else 6)) for p in parts)
    return SegmentResult(
        root=root, parts=parts, labels=labels, eof=float(sum(p.eof for p in parts)),
        eof_name=root_fit.eof_name,
        rms_radial=float(np.sqrt(sum(leaf.sse for leaf in leaves) / len(x))),
        single_rms_radial=float(np.sqrt(root.sse / len(x))), n_params=n_params,
        n_points=len(x), runtime_s=time.perf_counter() - t0,
        config={"model": model, "max_depth": int(max_depth), "min_points": int(min_points),
                "min_gain": float(min_gain), "control_points": control_points,
                "seed": int(seed), **fit_options},
    )


__all__ = ["SEG", "SegmentDefaults", "SegmentNode", "SegmentResult", "SplitPlane",
           "UnionSurface", "find_split", "hull_depth", "segment_fit"]
