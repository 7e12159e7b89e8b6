"""The frozen result of a fit, in the manner of :class:`scipy.optimize.OptimizeResult`."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from . import superquadric as sq
from .params import SuperquadricParams


class _MetricsField:
    """The ``metrics`` field of :class:`FitResult`: a plain dict to every reader.

    The fit hands in a :class:`Metrics` whose costly entries are deferred; the first read of
    ``res.metrics`` computes them and keeps the plain dict, so nothing downstream ever sees
    the subclass (C-level serialisers such as orjson and pydantic-core read a dict's storage
    directly and would miss entries not yet computed).
    """

    _lock = threading.Lock()

    def __set_name__(self, owner: type, name: str) -> None:
        self._key = "_" + name

    def __get__(self, obj: Any, objtype: Any = None) -> dict[str, Any]:
        if obj is None:  # no class-level default: the dataclass field is required
            raise AttributeError(self._key[1:])
        m = obj.__dict__[self._key]
        if type(m) is Metrics:
            with self._lock:  # one realisation, one dict object for every reader
                m = obj.__dict__[self._key]
                if type(m) is Metrics:
                    m = m.copy()
                    obj.__dict__[self._key] = m
        return m

    def __set__(self, obj: Any, value: dict[str, Any]) -> None:
        obj.__dict__[self._key] = value


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`shapelib.fit` for a plain superquadric (3D) or superellipse (2D).

    Attributes
    ----------
    model : str
        ``"superquadric"`` (3D) or ``"superellipse"`` (2D).
    params : SuperquadricParams
        Fitted sizes, exponents and pose, world units.
    eof : float
        Value of the chosen error of fit (``eof_name``) at the solution, on the world-coordinate
        points, each point weighted by its inlier probability (see :mod:`shapelib.eof`).
    eof_name : str
    success : bool
        True when the optimiser reported convergence (not reaching a tolerance is reported,
        not raised).
    message : str
        The optimiser's reason for stopping.
    nfev : int
        Residual evaluations over all starts and stages.
    runtime_s : float
        Wall-clock time of the fit, seconds.
    inliers : (N,) bool
        Points judged to lie on the surface (inlier probability >= 0.5); all True when the
        robust stage did not run.
    weights : (N,) float
        Inlier probabilities in [0, 1] (ones when the robust stage did not run).
    n_points : int
    config : dict
        Every option of the fit, the seed, and library versions (``config["versions"]``).
    metrics : dict
        Further measures: ``rms_radial`` (world units), ``eof_unweighted``, ``inlier_fraction``,
        ``n_starts``, ``robust_iters``, ``residual_profile`` (what a signature needs from the
        points).  The plain fit computes ``residual_profile`` at the first read of
        ``metrics`` (2 ms for 2,000 3D points), not inside the fit.
    history : tuple of dict
        Per-stage records (used by progressive extended fits).
    """

    model: str
    params: SuperquadricParams
    eof: float
    eof_name: str
    success: bool
    message: str
    nfev: int
    runtime_s: float
    inliers: np.ndarray
    weights: np.ndarray
    n_points: int
    config: dict[str, Any]
    metrics: _MetricsField = _MetricsField()
    history: tuple[dict[str, Any], ...] = ()

    # -------------------------------------------------------------- geometry
    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return self.params.dim

    @property
    def volume(self) -> float:
        """Closed-form volume (3D) or area (2D) of the fitted model, world units."""
        return sq.volume(self.params)

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` evenly spread points (n, d) on the fitted model, world coordinates."""
        return sq.sample_surface(self.params, int(n), seed=seed)

    def mesh(self, resolution: int = 64):
        """``trimesh.Trimesh`` of the model (3D), or closed polyline vertices (n, 2) in 2D."""
        if self.dim == 3:
            return sq.mesh(self.params, resolution)
        return sq.polyline(self.params, 4 * resolution)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        """Inside-outside function ``F`` (N,) at world points ``x`` (N, d)."""
        return sq.inside_outside(self.params, x)

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Unit outward normals (N, d) at world points ``x`` (N, d)."""
        return sq.normals(self.params, x)

    def radial_distance(self, x: np.ndarray) -> np.ndarray:
        """Signed radial distances (N,) of world points to the fitted surface."""
        return sq.radial_distance(self.params, x)

    # -------------------------------------------------------------- reproduction
    @property
    def fit_kwargs(self) -> dict[str, Any]:
        """Keyword arguments that reproduce this fit: ``shapelib.fit(points, **fit_kwargs)``."""
        return {k: v for k, v in self.config.items() if k != "versions"}

    # -------------------------------------------------------------- signatures
    def canonical(self) -> SuperquadricParams:
        """Canonical parameters (see :mod:`shapelib.canonical`): the same surface, one
        representative per shape."""
        from .canonical import canonical

        return canonical(self.params)

    @cached_property
    def signature(self) -> np.ndarray:
        """Pose-invariant shape signature (1-D float32), see :mod:`shapelib.signature`."""
        from .signature import signature

        return signature(self)

    @property
    def signature_space(self) -> str:
        """Name of the signature space of :attr:`signature`, e.g. ``superquadric-3d-v1``."""
        from .signature import space_for

        return space_for(self)

    # -------------------------------------------------------------- export
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: model, dim, params, eof, volume, n_points, runtime_s, config..."""
        return {
            "model": self.model,
            "dim": self.dim,
            "params": self.params.to_dict(),
            "eof": float(self.eof),
            "eof_name": self.eof_name,
            "volume": self.volume,
            "n_points": int(self.n_points),
            "runtime_s": float(self.runtime_s),
            "success": bool(self.success),
            "message": self.message,
            "nfev": int(self.nfev),
            "n_inliers": int(np.count_nonzero(self.inliers)),
            "metrics": _jsonable(self.metrics),
            "history": [_jsonable(h) for h in self.history],
            "config": _jsonable(self.config),
        }


class Metrics(dict):
    """A fit's ``metrics``: a plain dict whose costly entries are computed on first read.

    ``Metrics(values, deferred={"key": thunk})`` behaves as ``dict(values, key=thunk())``
    for every read (indexing, ``get``, ``in``, iteration, ``len``, ``items``, ``copy``,
    ``json.dumps``, ``{**m}``, pickling, equality); the thunks run once, at the first read.
    :func:`shapelib.fit` defers the residual profile this way (2 ms for 2,000 3D points, a
    fifth of the fit, spent only when the metrics are asked for).  Copies and pickles are
    plain dicts.  Serialisers that read a dict's storage at C level (orjson, pydantic-core)
    see only the entries computed so far, so :class:`FitResult` never hands one out: its
    ``metrics`` attribute realises it into a plain dict at the first read.
    """

    __slots__ = ("_deferred",)

    def __init__(self, values: dict[str, Any] | None = None, *,
                 deferred: dict[str, Callable[[], Any]] | None = None) -> None:
        super().__init__(values or {})
        self._deferred = dict(deferred or {})

    def _realise(self) -> None:
        todo = self._deferred
        if todo:
            # compute every entry before dropping the thunks: a second thread reading meanwhile
            # then computes them again (the same values) rather than seeing them missing
            done = {k: f() for k, f in todo.items()}
            for k, v in done.items():  # a value written meanwhile (another thread) wins
                if self._deferred and not dict.__contains__(self, k):
                    dict.__setitem__(self, k, v)
            self._deferred = {}

    @property
    def pending(self) -> tuple[str, ...]:
        """Keys not computed yet (reading this does not compute them)."""
        return tuple(self._deferred)

    def __getitem__(self, key: Any) -> Any:
        self._realise()
        return dict.__getitem__(self, key)

    def __contains__(self, key: object) -> bool:
        self._realise()
        return dict.__contains__(self, key)

    def __iter__(self) -> Iterator[Any]:
        self._realise()
        return dict.__iter__(self)

    def __len__(self) -> int:
        self._realise()
        return dict.__len__(self)

    def __repr__(self) -> str:
        self._realise()
        return dict.__repr__(self)

    def __eq__(self, other: object) -> bool:
        self._realise()
        if isinstance(other, Metrics):
            other._realise()
        return dict.__eq__(self, other)

    def __ne__(self, other: object) -> bool:
        return not self == other

    __hash__ = None  # type: ignore[assignment]

    def __or__(self, other: Any) -> dict[str, Any]:  # type: ignore[override]
        return self.copy() | other

    def __ror__(self, other: Any) -> dict[str, Any]:  # type: ignore[override]
        return dict(other) | self.copy()

    def __ior__(self, other: Any) -> Metrics:  # type: ignore[override,misc]
        self._realise()
        dict.update(self, other)
        return self

    def __reversed__(self) -> Iterator[Any]:
        self._realise()
        return dict.__reversed__(self)

    def __reduce__(self) -> tuple[Any, ...]:
        return (dict, (self.copy(),))

    def __reduce_ex__(self, protocol: Any) -> tuple[Any, ...]:
        return self.__reduce__()

    def __copy__(self) -> dict[str, Any]:
        return self.copy()

    def __deepcopy__(self, memo: dict[int, Any]) -> dict[str, Any]:
        import copy

        return copy.deepcopy(self.copy(), memo)

    def get(self, key: Any, default: Any = None) -> Any:
        self._realise()
        return dict.get(self, key, default)

    def keys(self):  # type: ignore[override]
        self._realise()
        return dict.keys(self)

    def values(self):  # type: ignore[override]
        self._realise()
        return dict.values(self)

    def items(self):  # type: ignore[override]
        self._realise()
        return dict.items(self)

    def copy(self) -> dict[str, Any]:  # type: ignore[override]
        self._realise()
        return dict(dict.items(self))

    def setdefault(self, key: Any, default: Any = None) -> Any:
        self._realise()
        return dict.setdefault(self, key, default)

    def pop(self, key: Any, *default: Any) -> Any:
        self._realise()
        return dict.pop(self, key, *default)

    def popitem(self) -> tuple[Any, Any]:
        self._realise()
        return dict.popitem(self)

    def update(self, *args: Any, **kw: Any) -> None:
        self._realise()
        dict.update(self, *args, **kw)

    def __setitem__(self, key: Any, value: Any) -> None:
        self._realise()
        dict.__setitem__(self, key, value)

    def __delitem__(self, key: Any) -> None:
        self._realise()
        dict.__delitem__(self, key)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
