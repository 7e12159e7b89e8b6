"""The front door: :func:`fit` validates input, normalises, dispatches and reports."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from . import _kernels
from ._threads import single_threaded_blas
from .defaults import TOL
from .eof import Problem, check_eof, n_params
from .errors import InvalidParameterError
from .fit_lsq import LsqOutcome, bounds, fit_superquadric_lsq, polish
from .moments import canonical_axes, moment_starts
from .params import SuperquadricParams
from .provenance import provenance, versions
from .result import FitResult
from .superquadric import radial_distance

MODELS = ("superquadric", "superellipsoid", "superellipse", "extended", "parts")
OPTIMIZERS = ("lm", "ga", "hybrid")
FINISHES = ("auto", "orthogonal", "eof")


def _resolve_model(model: str, dim: int) -> str:
    m = str(model).lower()
    if m not in MODELS:
        raise InvalidParameterError(f"model must be one of {', '.join(MODELS)}; got {model!r}")
    if m == "superellipsoid":
        m = "superquadric"
    if m == "superellipse" and dim != 2:
        raise InvalidParameterError(
            f"model 'superellipse' needs (N, 2) points, got (N, {dim}); use 'superquadric'")
    if m == "superquadric" and dim == 2:
        m = "superellipse"
    return m


def fit(points: Any, model: str = "superquadric", *, seed: int = 0, eof: str | None = None,
        optimizer: str = "lm", robust: str | bool = "auto", multistart: bool = True,
        max_nfev: int | None = None, escalate: str | bool = "auto", finish: str = "auto",
        kernels: str | None = None, **options: Any) -> FitResult:
    """Fit a superquadric (3D) or superellipse (2D) to surface points.

    Parameters
    ----------
    points : (N, 3) or (N, 2) array_like
        Surface samples, any units and pose.
    model : {"superquadric", "superellipse", "extended", "parts"}
        ``"superquadric"`` fits a superellipsoid to 3D points (and a superellipse to 2D ones);
        ``"extended"`` fits an extended superquadric (spline exponents, see
        :mod:`shapelib.extended`); ``"parts"`` a set of them
        (:func:`shapelib.decompose`, whose options -- ``max_parts``, ``part_model``... --
        pass through ``options``; it returns a :class:`~shapelib.parts.PartsResult`).
    seed : int
        Seed of every random choice (probe subsample, GA); stored in ``config``.
    eof : {"eof1", "eof2", "eof3", "radial"}, optional
        Error of fit to minimise; default ``"eof3"`` in 3D and ``"eof2"`` in 2D.  With the
        default in 3D, a fit detected as being of a partial view (its centre far from the
        points' centroid, see :func:`shapelib.fit_select.partial_view`) that the model
        explains down to the measured surface noise is finished in the orthogonal
        point-to-surface distance, the maximum-likelihood objective under Gaussian
        noise, whose optimum EOF3's is biased away from on partial views
        (:mod:`shapelib.orthogonal`), with the rim prior on its centre (:mod:`shapelib.rim`:
        the view's rim is centred on the shape, so the unseen part mirrors the seen one);
        ``res.message`` says so.  Name an EOF to minimise it alone (unless
        ``finish="orthogonal"``).
    optimizer : {"lm", "ga", "hybrid"}
        Multi-start Levenberg-Marquardt (default), the genetic algorithm, or GA then LM polish.
    robust : {"auto", True, False}
        EM inlier weighting against stray points (``"auto"``: when a k-NN density test finds
        more than ``TOL.sparse_fraction`` of a subsample in sparse neighbourhoods; in 3D
        with ``TOL.choose_criterion`` other than ``"eof"`` the robust fit then faces the
        unweighted one, :func:`shapelib.fit_select.robust_or_plain`, and
        ``config["robust"]`` records the one kept).
    multistart : bool
        Try every discrete ambiguity of the moment estimate.
    max_nfev : int, optional
        Budget of each LM polish (default ``TOL.lm_max_nfev``).
    escalate : {"auto", True, False}
        Search the wide start set when the converged fit is far above the surface noise
        (``"auto"``), always or never (multistart LM only).
    finish : {"auto", "orthogonal", "eof"}
        The last stage: ``"auto"`` as described under ``eof``; ``"orthogonal"`` (3D)
        always finishes in the orthogonal distance, e.g. for an open surface or single view
        (a scan of a tooth crown) that no superquadric explains down to its noise, so that
        the rim bounds the unseen extent; ``"eof"`` never.
    kernels : {"numba", "numpy"}, optional
        Run with the compiled kernels or the numpy reference (default: the current setting,
        ``SHAPELIB_KERNELS``); they agree to rounding, not bit for bit.
    **options
        Model-specific options (extended models: ``control_points``...; GA: ``population``,
        ``generations``, ``crossover``).

    Returns
    -------
    FitResult
        (:class:`~shapelib.parts.PartsResult` for ``model="parts"``).
        ``res.fit_kwargs`` holds the arguments as asked for, ``res.config`` the resolved
        recipe: every choice the pipeline made (robust stage, escalation, finish, budget,
        kernels...), so that ``fit(points, **res.config)`` gives the same result, also when
        the tests behind ``"auto"`` would decide otherwise on another version;
        ``res.provenance`` says where it was computed (:func:`shapelib.provenance.provenance`).
    """
    if kernels is not None and kernels not in _kernels.KERNELS:
        raise InvalidParameterError(f"kernels must be one of {', '.join(_kernels.KERNELS)} or "
                                    f"None; got {kernels!r}")
    with _kernels.use(kernels):  # the whole fit, its final EOF and metrics included
        return _fit(points, model, seed=seed, eof=eof, optimizer=optimizer, robust=robust,
                    multistart=multistart, max_nfev=max_nfev, escalate=escalate,
                    finish=finish, kernels=kernels, **options)


def _fit(points: Any, model: str = "superquadric", *, seed: int = 0, eof: str | None = None,
        optimizer: str = "lm", robust: str | bool = "auto", multistart: bool = True,
        max_nfev: int | None = None, escalate: str | bool = "auto", finish: str = "auto",
        kernels: str | None = None, start: SuperquadricParams | None = None,
        **options: Any) -> FitResult:
    """:func:`fit` with ``kernels`` already in use.

    ``start`` (plain LM fits only, world frame): polish from these parameters alone instead
    of searching the moment starts -- a warm start, for :mod:`shapelib.decomposition`'s
    refits of a part whose points changed a little.  Not part of :func:`fit`'s API: such a
    fit's ``config`` does not replay it (the decomposition's final parts are fitted without).
    """
    from .validate import check_budget, check_count, check_optimizer, check_options, check_points

    t0 = time.perf_counter()
    arr = check_points(points)  # any array-like; raises the precise shape/value error
    dim = arr.shape[1]
    name = _resolve_model(model, dim)
    requested: dict[str, Any] = {
        "model": model, "seed": seed, "eof": eof, "optimizer": optimizer, "robust": robust,
        "multistart": multistart, "max_nfev": max_nfev, "escalate": escalate,
        "finish": finish, "kernels": kernels, **options}
    if name == "extended":
        from .fit_extended import fit_extended

        if escalate != "auto" or finish != "auto":
            raise InvalidParameterError("escalate and finish apply to the plain models, not "
                                        "'extended'")
        ext = fit_extended(arr, seed=seed, eof=eof, optimizer=optimizer, robust=robust,
                           multistart=multistart, max_nfev=max_nfev, **options)
        return dataclasses.replace(ext, requested=requested)
    if name == "parts":
        if escalate != "auto" or finish != "auto":
            raise InvalidParameterError("escalate and finish apply to the plain models, not "
                                        "'parts'")
        return _fit_parts(arr, seed=seed, eof=eof, optimizer=optimizer, robust=robust,
                          multistart=multistart, max_nfev=max_nfev, **options)
    opt = check_optimizer(optimizer, OPTIMIZERS)
    if robust not in ("auto", True, False):
        raise InvalidParameterError(f"robust must be 'auto', True or False; got {robust!r}")
    if escalate not in ("auto", True, False):
        raise InvalidParameterError(f"escalate must be 'auto', True or False; got {escalate!r}")
    if finish not in FINISHES:
        raise InvalidParameterError(f"finish must be one of {', '.join(FINISHES)}; "
                                    f"got {finish!r}")
    if finish == "orthogonal" and dim != 3:
        raise InvalidParameterError("finish='orthogonal' needs (N, 3) points")
    eof_name = check_eof(eof if eof is not None else ("eof3" if dim == 3 else "eof2"))
    # "auto" finishes partial views orthogonally only for the default EOF (a named one is
    # minimised alone)
    finish_mode = finish if finish != "auto" else ("auto" if eof is None and dim == 3
                                                   else "eof")
    check_options(options, {"population", "generations", "crossover", "mutation_rate", "bits"},
                  name)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise InvalidParameterError(f"seed must be an integer, got {seed!r}")
    nfev_budget = check_budget(max_nfev, TOL.lm_max_nfev)
    x = check_count(arr, n_params(dim))
    centre = x.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((x - centre) ** 2, axis=1))))
    xn = (x - centre) / scale
    # Fit in the cloud's own principal axes: the optimiser then sees the same numbers whatever
    # the input's pose (its box bounds and start order are otherwise tied to the world axes;
    # measured: 4 of 40 rotated partial scans fitted up to 11% apart without this).
    # The coordinates are then snapped to a grid of 1e-9 (of the RMS radius, far below any
    # scanner's precision): a rotated copy of a cloud differs from it only by rounding, and
    # the multistart's near-ties (two basins of almost equal EOF) would otherwise turn those
    # 1e-16 differences into different answers.
    frame = canonical_axes(xn)
    xn = np.round(xn @ frame, 9)
    with single_threaded_blas():
        used_kernels = _kernels.state()
        if opt == "lm":
            warm = None if start is None else _to_frame(start, frame, centre, scale)
            out = fit_superquadric_lsq(xn, eof=eof_name, seed=int(seed), robust=robust,
                                       multistart=multistart, max_nfev=nfev_budget,
                                       finish=finish_mode, escalate=escalate, start=warm)
            # the density test's verdict is a threshold: its robust fit faces the unweighted
            if (robust == "auto" and dim == 3 and multistart
                    and TOL.choose_criterion != "eof" and out.stages.get("robust")):
                from .fit_select import robust_or_plain

                out = robust_or_plain(xn, out, lambda: fit_superquadric_lsq(
                    xn, eof=eof_name, seed=int(seed), robust=False, multistart=multistart,
                    max_nfev=nfev_budget, finish=finish_mode, escalate=escalate, start=warm),
                    eof_name, int(seed))
        else:
            out = _fit_ga(xn, eof=eof_name, seed=int(seed), robust=robust, hybrid=opt == "hybrid",
                          max_nfev=nfev_budget, **options)
        where = provenance()
    stages = dict(out.stages)
    config: dict[str, Any] = {
        "model": name, "eof": eof_name, "optimizer": opt, "seed": int(seed),
        # the decisions of the "auto" tests, as taken (a replay follows them)
        "robust": bool(stages.get("robust", False)) if opt != "ga" else robust,
        "multistart": bool(multistart), "max_nfev": nfev_budget,
        "escalate": bool(stages.get("escalated", False)),
        "finish": "orthogonal" if stages.get("orthogonal_finish") else "eof",
        "kernels": used_kernels, **options,
    }
    world = _to_world(out.params, frame, scale, centre)
    w = out.weights
    rad = radial_distance(world, x)
    final = Problem(x=x, eof=eof_name, r0=world.rotation if dim == 3 else np.eye(3))
    r_all = final.residuals(final.pack(world))  # EOF residuals in world units, unit weights
    inl = w >= TOL.robust_min_weight
    metrics = {
        "rms_radial": float(np.sqrt(np.mean(rad[inl] ** 2))) if inl.any() else float("nan"),
        "eof_unweighted": float(r_all @ r_all),
        "inlier_fraction": float(inl.mean()),
        "n_starts": out.n_starts,
        "robust_iters": out.robust_iters,
        "stages": stages,
        "normalisation": {"centre": centre.tolist(), "scale": scale},
        "residual_profile_version": 1,
    }
    res = FitResult(
        model=name, params=world, eof=float((w * r_all) @ r_all),
        eof_name=eof_name, success=out.success, message=out.message, nfev=out.nfev,
        runtime_s=time.perf_counter() - t0, inliers=_ro(inl), weights=_ro(w),
        n_points=len(x), config=config, metrics=metrics, points=_ro(x),
        requested=requested, provenance=where,
        finalists=tuple(_to_world(c, frame, scale, centre) for c in out.finalists),
    )
    return res


def _to_world(p: SuperquadricParams, frame: np.ndarray, scale: float, centre: np.ndarray
              ) -> SuperquadricParams:
    """A fit of the normalised points ``(x - centre) / scale @ frame`` in world units."""
    rot = frame @ p.rotation
    if np.linalg.det(rot) < 0:  # a reflected frame: flip one object axis (the model is
        rot[:, -1] *= -1.0      # symmetric under it), so the rotation stays proper
    return SuperquadricParams(size=p.size * scale, eps=p.eps, rotation=rot,
                              translation=(frame @ p.translation) * scale + centre)


def _to_frame(p: SuperquadricParams, frame: np.ndarray, centre: np.ndarray, scale: float
              ) -> SuperquadricParams:
    """World-frame parameters ``p`` in a fit's normalised principal frame (the inverse of
    the map back to the world in :func:`_fit`)."""
    rot = frame.T @ p.rotation
    if np.linalg.det(rot) < 0:  # an improper frame: flip one object axis (a symmetry)
        rot[:, -1] *= -1.0
    return SuperquadricParams(size=p.size / scale, eps=p.eps, rotation=rot,
                              translation=frame.T @ (p.translation - centre) / scale)


def _fit_parts(points: np.ndarray, *, seed: int, eof: str | None, optimizer: str,
               robust: str | bool, multistart: bool, max_nfev: int | None,
               part_model: str = "superquadric", **options: Any) -> Any:
    """``model="parts"``: :func:`shapelib.decompose` with the per-part fit options.

    Only the fit options that differ from :func:`fit`'s defaults are passed on, so the
    decomposition's recorded config holds what was asked for.  ``part_model`` is
    decompose's ``model`` (``"superquadric"`` or ``"extended"`` parts).
    """
    from .decomposition import decompose

    if part_model not in ("superquadric", "extended"):
        raise InvalidParameterError("part_model must be 'superquadric' or 'extended', got "
                                    f"{part_model!r}")
    given = {"eof": (eof, None), "optimizer": (optimizer, "lm"), "robust": (robust, "auto"),
             "multistart": (multistart, True), "max_nfev": (max_nfev, None)}
    fit_opts = {k: v for k, (v, default) in given.items() if v != default}
    res = decompose(points, seed=seed, model=part_model, **fit_opts, **options)
    # the recipe in fit's own terms, so that fit(points, **res.config) replays it
    cfg = dict(res.config)
    config = {"model": "parts", "part_model": cfg.pop("model", part_model), **cfg}
    return dataclasses.replace(res, config=config)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def ga_bounds(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """GA search box in the normalised frame (zero mean, unit RMS radius)."""
    n_eps = 2 if dim == 3 else 1
    lo = np.concatenate([np.full(dim, np.log(0.05)), np.full(n_eps, TOL.eps_min),
                         np.full(3 if dim == 3 else 1, -np.pi), np.full(dim, -0.5)])
    hi = np.concatenate([np.full(dim, np.log(3.0)), np.full(n_eps, TOL.eps_max),
                         np.full(3 if dim == 3 else 1, np.pi), np.full(dim, 0.5)])
    return lo, hi


def _fit_ga(xn: np.ndarray, *, eof: str, seed: int, robust: str | bool, hybrid: bool,
            max_nfev: int, population: int = 96, generations: int = 150,
            crossover: str = "two-point", mutation_rate: float = 1.0, bits: int = 16
            ) -> LsqOutcome:
    """Genetic-algorithm recovery (optionally followed by the LM/EM pipeline)."""
    from .fit_ga import ga_minimize

    dim = xn.shape[1]
    rng = np.random.default_rng(seed)
    sub = xn if len(xn) <= 500 else xn[rng.choice(len(xn), 500, replace=False)]
    ref = moment_starts(xn)[0]
    r0 = ref.rotation if dim == 3 else np.eye(3)
    prob = Problem(x=sub, eof=eof, r0=r0)
    lo, hi = ga_bounds(dim)
    if dim == 2:  # the 2D angle is absolute; centre its range on the moment estimate
        phi0 = float(np.arctan2(ref.rotation[1, 0], ref.rotation[0, 0]))
        lo[dim + 1], hi[dim + 1] = phi0 - np.pi / 2, phi0 + np.pi / 2

    def objective(pop: np.ndarray) -> np.ndarray:
        out = np.empty(len(pop))
        if _kernels.enabled():
            _kernels.costs(prob.xt, np.ascontiguousarray(pop, dtype=float), prob.r0, prob.code,
                           out)
        else:
            for i, th in enumerate(pop):
                r = prob.evaluate(th, jacobian=False)[0]
                out[i] = r @ r
        # Selection works on log-cost: raw costs of a random population span many decades,
        # so fitness-proportionate selection on them would be nearly uniform.
        return np.log(out + 1e-12)

    # No seeding with the moment start: elitism would let its basin take over the population
    # (measured: seeded runs ended in the same local minimum as single-start LM).
    res = ga_minimize(objective, lo, hi, population=population, generations=generations,
                      crossover=crossover, mutation_rate=mutation_rate, bits=bits, seed=seed)
    best = prob.unpack(res.x)
    nfev = int(res.nfev)
    if hybrid:
        out = fit_superquadric_lsq(xn, eof=eof, seed=seed, robust=robust, multistart=False,
                                   max_nfev=max_nfev, start=best)
        return LsqOutcome(params=out.params, weights=out.weights, nfev=nfev + out.nfev,
                          success=out.success, message="GA, then LM: " + out.message,
                          n_starts=1, robust_iters=out.robust_iters,
                          outlier_fraction=out.outlier_fraction, stages=out.stages)
    return LsqOutcome(params=best, weights=np.ones(len(xn)), nfev=nfev, success=res.success,
                      message="GA: " + res.message, n_starts=1, robust_iters=0,
                      outlier_fraction=0.0)


__all__ = ["FINISHES", "MODELS", "OPTIMIZERS", "bounds", "fit", "polish", "versions"]
