"""The frozen result of a fit, in the manner of :class:`scipy.optimize.OptimizeResult`."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from . import superquadric as sq
from .params import SuperquadricParams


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
        The resolved recipe: every option and every choice the pipeline made that affects the
        result, so that ``shapelib.fit(points, **config)`` reproduces this fit.
    metrics : dict
        Further measures: ``rms_radial`` (world units), ``eof_unweighted``, ``inlier_fraction``,
        ``n_starts``, ``robust_iters``, ``stages`` (what each stage of the plain fit decided:
        ``robust``, ``escalated``, ``robust_fallback``, ``orthogonal_finish``, ``rim_prior``),
        ``residual_profile`` when stored (else :meth:`residual_profile` computes it from
        ``points``; ``to_dict()`` always includes it), ``visible_fraction`` (3D plain fits:
        the share of the fitted surface near the points, :meth:`visible_fraction`; like the
        profile, ``to_dict()`` always includes it and a fit asked only for its parameters
        does not pay it: 3-5 ms for 2,000 points, a fifth of a partial view's fit).
    history : tuple of dict
        Per-stage records (used by progressive extended fits).
    points : (N, d) float, optional
        The fitted points (world units, read-only), kept for :meth:`residual_profile`.
    requested : dict
        The arguments as the caller gave them (``"auto"`` and ``None`` included); see
        :attr:`fit_kwargs`.
    provenance : dict
        Where the fit was computed: library versions, ``git_revision``, ``platform``,
        ``kernels`` (see :func:`shapelib.provenance.provenance`).
    finalists : tuple of SuperquadricParams
        The candidates the plain fit's unweighted stages chose ``params`` among (one per
        converged start, world units, as converged on the stage's subsample; empty when no
        choice was made, e.g. a single start or the robust stage).  Not part of the result's
        value (not compared, not in :meth:`to_dict`): the extended fit starts from those of
        them that tie with ``params`` (:func:`shapelib.fit_extended.fit_extended`).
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
    metrics: dict[str, Any]
    history: tuple[dict[str, Any], ...] = ()
    points: np.ndarray | None = field(default=None, repr=False, compare=False)
    requested: dict[str, Any] = field(default_factory=dict, compare=False)
    provenance: dict[str, Any] = field(default_factory=dict, compare=False)
    finalists: tuple[SuperquadricParams, ...] = field(default=(), repr=False, compare=False)

    def residual_profile(self) -> np.ndarray:
        """How the points deviate from the fitted model: the data's level of the signature.

        See :func:`shapelib.signature.residual_profile`.  Read from ``metrics`` when stored
        there, else computed from ``points`` (the plain fit keeps its points for this: the
        profile costs about 2 ms for 2,000 3D points, a fifth of a fit, and a fit asked only for
        its parameters does not pay it).
        """
        stored = self.metrics.get("residual_profile")
        if stored is not None:
            return np.asarray(stored, float)
        if self.points is None:
            from .errors import InvalidParameterError

            raise InvalidParameterError("this result keeps no points and no stored "
                                        "residual_profile; pass the points to signature()")
        return self.profile_of_points(self.params)

    def profile_of_points(self, params: Any) -> np.ndarray:
        """:func:`shapelib.signature.residual_profile` of ``params`` about :attr:`points`,
        computed once per kernel choice for the fit's own ``params`` (``to_dict`` and the
        signature both need it, and its distance moments cost most of a plain fit's
        description); a fresh copy each call."""
        from . import _kernels
        from .signature import residual_profile

        if params is not self.params:
            return residual_profile(params, self.points)
        # a frozen result: the memo lives in the instance dict, as cached_property's do
        memo: dict[str, np.ndarray] = self.__dict__.setdefault("_profile_memo", {})
        key = _kernels.state()
        if key not in memo:
            memo[key] = residual_profile(params, self.points)
        return memo[key].copy()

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
        """The keyword arguments the fit was asked for (``config`` when not recorded).

        ``shapelib.fit(points, **fit_kwargs)`` repeats the request: on the same versions it
        gives the same result; ``shapelib.fit(points, **config)`` replays the resolved recipe.
        """
        return dict(self.requested) if self.requested else dict(self.config)

    # -------------------------------------------------------------- signatures
    def canonical(self) -> SuperquadricParams:
        """Canonical parameters (see :mod:`shapelib.canonical`): one representative per
        surface, equalities judged within the fit's noise.

        The noise is ``metrics["rms_radial"] / max(size)``: sizes and exponents that differ
        by less than it count as equal, and a diamond-ish fit (section exponent above 1,
        square section) closer than it to its pi/4-turned square-ish partner is reported as
        that partner, so every pose and seed of one noisy shape gets one answer.
        """
        from .canonical import canonical

        return canonical(self.params, noise=self.noise_level)

    @property
    def noise_level(self) -> float:
        """The fit's residual level: ``metrics["rms_radial"] / max(params.size)`` (0 when the
        metrics do not hold it)."""
        rms = self.metrics.get("rms_radial")
        if rms is None or not np.isfinite(rms):
            return 0.0
        return float(rms) / float(np.max(self.params.size))

    @cached_property
    def signature(self) -> np.ndarray:
        """Pose-invariant shape signature (1-D float32), see :mod:`shapelib.signature`;
        computed with the kernels the fit ran with (``config["kernels"]``)."""
        from . import _kernels
        from .signature import signature

        with _kernels.use(self.config.get("kernels")):
            return signature(self)

    @property
    def signature_space(self) -> str:
        """Name of the signature space of :attr:`signature`, e.g. ``superquadric-3d-v1``."""
        from .signature import space_for

        return space_for(self)

    # -------------------------------------------------------------- export
    def visible_fraction(self, tol: float | None = None) -> float:
        """Fraction of the fitted surface that lies near the fitted points (about 0.5 for a
        half view); see :func:`shapelib.coverage.visible_fraction`."""
        if self.points is None:
            from .errors import InvalidParameterError

            raise InvalidParameterError("this result keeps no points: call "
                                        "shapelib.coverage.visible_fraction(params, points)")
        from .coverage import visible_fraction

        return visible_fraction(self.params, self.points, tol=tol)

    def _full_metrics(self) -> dict[str, Any]:
        if self.points is None:
            return self.metrics
        out = dict(self.metrics)
        if "residual_profile" not in out:
            out["residual_profile"] = self.residual_profile().tolist()
        if "visible_fraction" not in out and self.dim == 3 and self.model == "superquadric":
            out["visible_fraction"] = self.visible_fraction()
        return out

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
            "metrics": _jsonable(self._full_metrics()),
            "history": [_jsonable(h) for h in self.history],
            "config": _jsonable(self.config),
            "fit_kwargs": _jsonable(self.fit_kwargs),
            "provenance": _jsonable(self.provenance),
        }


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
