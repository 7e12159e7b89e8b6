"""Progressive recovery of extended superquadrics (3D) and superellipses (2D).

The pipeline (the method's progressive recovery, Table 1):

1. Level ``p = 1``: the plain superquadric from :func:`shapelib.fit` (multi-start, LM or GA,
   robust EM weights).  It is the extended model with constant exponent functions.  In the
   orthogonal distance (the 2D default) level 1 is refined from the plain fit's answer and
   from each of its finalists that tie with it (:attr:`~shapelib.result.FitResult.finalists`,
   the paired test of :func:`~shapelib.fit_select.tied`): the plain fit settles such ties by
   convention (the incumbent, else the minimum volume), for its own stability and canonical
   form, not by the data, and its choice is no evidence for the extended model.  Every
   distinct level-1 optimum starts a progression (optima whose costs agree within
   ``EXT.lm_rtol`` are one).  Measured on the Momocs outlines: the plain fit's minimum-volume
   basin of six apodemus outlines had 1.4x the contour error of a tied basin at p = 1
   (bench_extended's measure; 1.15x in the orthogonal distance), and the lower one at
   p = 10; the best run over the tied starts takes each where it is better.
2. Levels ``p = 2, 3, ...``: each exponent spline is resampled to ``p`` control values (a warm
   start from the previous level's curve) and every parameter is re-fitted by bounded LM
   (:func:`~shapelib.extended_problem.polish_ext`: the compiled Marquardt loop, or scipy's
   ``trf`` without the kernels) with the analytic Jacobian through the splines
   (:class:`~shapelib.extended_problem.ExtendedProblem`), by the GA, or by GA then LM.
3. Stop at the maximum ``p``, when the EOF falls below ``target``, or when it improved by less
   than ``rel_tol`` (relative) for ``patience`` consecutive levels.  The best level (at least
   the minimum ``p``) of the best run is returned; ``history`` has one record per level.
   Runs (starting frames, tied starts) are compared by their best level's EOF, in the
   orthogonal distance under the plain fit's weights, which they all share: each run's own EM
   weights would let a wrong basin weigh its misfit out (measured: a tied basin of an
   apodemus outline had a 5x lower weighted EOF at p = 10 than another, and a 2x higher
   unweighted one).

EOFs are those of :mod:`shapelib.eof`, with the latitude exponent ``f`` at each point's own
angle in the exponent correction (``1 - F^f``; the radial residual ``|p| (1 - F^(-f/2))`` is the
exact distance along the ray for this model), and in 2D ``"orthogonal"`` (the default there):
the signed distance to the nearest curve point (:mod:`shapelib.contour`).  An orthogonal fit
runs its plain stage on ``eof2`` and then refines level 1 (still a plain superellipse) in the
orthogonal distance before raising ``p``.  Measured on the Momocs outlines: every EOF along the
ray overstates the error where the ray grazes the outline (the ends of elongated shapes,
concavities), and the progression in ``eof2`` ended with 1.2x the contour error of the same
progression in the orthogonal distance (70 outlines; 1.35x on the quick benchmark's 21).

The problem and its polish live in :mod:`shapelib.extended_problem`, the result type in
:mod:`shapelib.extended_result`, the defaults (:data:`EXT`) in :mod:`shapelib.defaults`; this
module re-exports them where their users import them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._threads import single_threaded_blas
from .defaults import EXT, TOL, ExtendedDefaults
from .errors import InvalidParameterError
from .extended import ExtendedParams
from .extended_problem import (
    EXT_EOF_NAMES,
    ExtendedProblem,
    check_ext_eof,
    polish_ext,
    polish_ext_cost,
    pose_derivatives,
)
from .extended_result import ExtendedFitResult, result_from_dict
from .rotation import exp_so3


def _ga_level(prob: ExtendedProblem, theta0: np.ndarray, seed: int, population: int,
              generations: int, n_sub: int) -> tuple[np.ndarray, int, bool, str]:
    """GA over a box about the warm start (controls over their whole range)."""
    from .fit_ga import ga_minimize

    rng = np.random.default_rng(seed)
    n = len(prob.x)
    idx = np.arange(n) if n <= n_sub else rng.choice(n, n_sub, replace=False)
    sub = ExtendedProblem(x=prob.x[idx], eof=prob.eof, counts=prob.counts, r0=prob.r0,
                          sqrt_w=None if prob.sqrt_w is None else prob.sqrt_w[idx])
    d = prob.dim
    sc, sr = prob._slices()
    lo, hi = theta0 - 0.0, theta0 + 0.0
    lo[:d], hi[:d] = theta0[:d] - 0.3, theta0[:d] + 0.3
    for s in sc:
        lo[s], hi[s] = TOL.eps_min, TOL.eps_max
    lo[sr], hi[sr] = theta0[sr] - 0.15, theta0[sr] + 0.15
    lo[-d:], hi[-d:] = theta0[-d:] - 0.1, theta0[-d:] + 0.1

    def objective(pop: np.ndarray) -> np.ndarray:
        return np.array([sub.cost(t) for t in pop])

    x0 = np.clip(theta0, lo, hi)
    res = ga_minimize(objective, lo, hi, population=population, generations=generations,
                      seed=seed, x0=x0)
    return np.asarray(res.x, float), int(res.nfev), bool(res.success), "GA: " + res.message


# ------------------------------------------------------------------------------ driver
def _control_range(control_points: Any) -> tuple[int, int]:
    cp = control_points
    if isinstance(cp, int | np.integer) and not isinstance(cp, bool):
        lo, hi = 1, int(cp)
    else:
        try:
            lo, hi = (int(v) for v in cp)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"control_points must be an integer or (min, max), got {control_points!r}"
            ) from None
    if not 1 <= lo <= hi:
        raise InvalidParameterError(f"control_points needs 1 <= min <= max, got ({lo}, {hi})")
    if hi > 64:
        raise InvalidParameterError(f"control_points max must be <= 64, got {hi}")
    return lo, hi


def _level_record(params: ExtendedParams, p: int, eof: float, rms: float, nfev: int,
                  dt: float, accepted: bool) -> dict[str, Any]:
    rec: dict[str, Any] = {"control_points": p, "n_params": params.n_params,
                           "size": params.size.tolist()}
    if params.dim == 3:
        rec["controls_eta"] = params.controls_eta.tolist()
        rec["controls_omega"] = params.controls_omega.tolist()
    else:
        rec["controls"] = params.controls.tolist()
    rec.update(eof=float(eof), rms_radial=float(rms), nfev=int(nfev), time_s=float(dt),
               accepted=bool(accepted))
    return rec


def _to_world(pn: ExtendedParams, centre: np.ndarray, scale: float) -> ExtendedParams:
    return pn.replace(size=pn.size * scale, translation=pn.translation * scale + centre)


def _to_norm(pw: ExtendedParams, centre: np.ndarray, scale: float) -> ExtendedParams:
    return pw.replace(size=pw.size / scale, translation=(pw.translation - centre) / scale)


def ext_eof_value(params: ExtendedParams, x: np.ndarray, eof: str,
                  weights: np.ndarray | None = None) -> float:
    """EOF of an extended model on world points ``x`` (N, d): ``sum_i w_i r_i^2``."""
    prob = ExtendedProblem(x=np.asarray(x, float), eof=check_ext_eof(eof, params.dim),
                           counts=tuple(len(c) for c in params.control_lists),
                           r0=params.rotation if params.dim == 3 else np.eye(3),
                           sqrt_w=None if weights is None else np.sqrt(weights))
    return prob.cost(prob.pack(params))


def fit_extended(points: Any, *, seed: int = 0, eof: str | None = None, optimizer: str = "lm",
                 robust: str | bool = "auto", multistart: bool = True,
                 max_nfev: int | None = None, control_points: Any = EXT.control_points,
                 rel_tol: float = EXT.rel_tol, target: float | None = None,
                 patience: int = EXT.patience, population: int | None = None,
                 generations: int | None = None, **options: Any) -> ExtendedFitResult:
    """Fit an extended superquadric (N, 3) or extended superellipse (N, 2) progressively.

    Parameters
    ----------
    points : (N, 3) or (N, 2) array_like
    seed, eof, optimizer, robust, multistart, max_nfev
        As in :func:`shapelib.fit` (they drive the plain stage too; ``max_nfev`` is the LM
        budget of each level, default 60).  ``eof`` may also be ``"orthogonal"`` in 2D (the
        2D default; see the module docstring); the 3D default is ``"eof3"``.
    control_points : int or (int, int)
        ``(min, max)`` control values per exponent function (an int means ``(1, max)``).
    rel_tol : float >= 0
        Relative EOF gain below which a level does not count as an improvement.
    target : float, optional
        Stop as soon as the (normalised-frame) EOF is at most this.
    patience : int >= 1
        Consecutive non-improving levels before stopping.
    population, generations : int, optional
        GA settings (optimizer "ga"/"hybrid") of the plain stage and of each level.

    Returns
    -------
    ExtendedFitResult
        ``model == "extended"``; ``history`` has one record per level (the method's Table 1).
    """
    from . import _kernels
    from .fit import OPTIMIZERS
    from .fit import fit as plain_fit
    from .fit_noise import heavy_tailed
    from .provenance import provenance
    from .validate import check_budget, check_optimizer, check_options, check_points

    t0 = time.perf_counter()
    pmin, pmax = _control_range(control_points)
    if not (isinstance(rel_tol, int | float) and rel_tol >= 0):
        raise InvalidParameterError(f"rel_tol must be a number >= 0, got {rel_tol!r}")
    if isinstance(patience, bool) or not isinstance(patience, int | np.integer) or patience < 1:
        raise InvalidParameterError(f"patience must be an integer >= 1, got {patience!r}")
    opt = check_optimizer(optimizer, OPTIMIZERS)
    check_options(options, {"crossover", "mutation_rate", "bits"}, "extended")
    x = check_points(points)
    dim = x.shape[1]
    eof_name = check_ext_eof(eof, dim)
    # the plain stage knows the EOFs of shapelib.eof only; an orthogonal fit starts from the
    # exponent-corrected one and refines level 1 in the orthogonal distance
    plain_eof = "eof2" if eof_name == "orthogonal" else eof_name
    level_nfev = check_budget(max_nfev, EXT.level_max_nfev)
    ga_opts: dict[str, Any] = dict(options)
    if population is not None:
        ga_opts["population"] = population
    if generations is not None:
        ga_opts["generations"] = generations
    check_points(x, dim=dim, n_params=(9 if dim == 3 else 5) + 2 * pmin)

    plain = plain_fit(x, model="superquadric", seed=seed, eof=plain_eof, optimizer=opt,
                      robust=robust, multistart=multistart, max_nfev=max_nfev, **ga_opts)
    norm = plain.metrics["normalisation"]
    centre, scale = np.asarray(norm["centre"]), float(norm["scale"])
    xn = (x - centre) / scale
    n = len(x)
    rng = np.random.default_rng(seed)
    weights = np.asarray(plain.weights, float)
    # the progression reweights (EM, below) when the plain stage found strays or, with
    # robust="auto", when the plain fit's residuals are heavy tailed: misfit regions of a
    # real outline then weigh less while the exponent functions grow
    use_weights = plain.metrics.get("robust_iters", 0) > 0 or (
        robust == "auto" and heavy_tailed(plain.radial_distance(x) / scale))
    if use_weights and np.mean(weights >= TOL.robust_min_weight) < 0.5:
        # Outliers are a minority by definition; a robust stage that rejected most points
        # (seen on Momocs outlines, whose uneven spacing trips the sparse-point test) has
        # no inlier model to refine.
        use_weights, weights = False, np.ones(len(x))
    plain_n = _to_norm(ExtendedParams.from_plain(plain.params), centre, scale)
    nfev = int(plain.nfev)
    # 2D levels (every point) stop at a looser relative decrease (EXT.level_rtol_2d)
    level_rtol = EXT.level_rtol_2d if dim == 2 else EXT.lm_rtol
    lm_opts = {"opt": opt, "seed": int(seed), "max_nfev": level_nfev, "rtol": level_rtol,
               "ga_pop": int(population) if population is not None else EXT.ga_population,
               "ga_gen": int(generations) if generations is not None else EXT.ga_generations,
               "centre": centre, "scale": scale}

    def world(pn: ExtendedParams) -> ExtendedParams:
        return _to_world(pn, centre, scale)

    def world_eof(pn: ExtendedParams, w: np.ndarray, cost: float | None = None
                  ) -> tuple[float, float]:
        """World-frame EOF and RMS radial distance of a normalised-frame model; ``cost``, if
        given, is its unweighted orthogonal cost on every normalised point (distances scale
        with the frame, so the EOF is ``scale^2 cost``)."""
        rad = pn.radial_distance(xn) * scale
        inl = w >= TOL.robust_min_weight
        rms = float(np.sqrt(np.mean(rad[inl] ** 2))) if inl.any() else float("nan")
        if cost is not None:
            return cost * scale**2, rms
        return ext_eof_value(world(pn), x, eof_name, w), rms

    work = _subset(n, EXT.level_points, rng)
    # a level's own polish cost is its world EOF (up to the frame's scale) when it fitted
    # every point unweighted in the orthogonal distance
    lm_opts["cost_is_eof"] = (eof_name == "orthogonal" and len(work) == n and not use_weights
                              and bool(np.all(weights == 1.0)))
    plain_time, plain_nfev = plain.runtime_s, int(plain.nfev)
    # Level 1: the plain fit refined in the orthogonal distance, from each of the plain fit's
    # finalists that tie with its answer (its tie rule settles those by convention, not by
    # the data; see _tied_finalists), one start per distinct optimum.  Every start runs the
    # progression; the run with the lowest EOF under the plain fit's weights wins.
    w_plain = weights
    starts: list[tuple[ExtendedParams, float, np.ndarray, dict[str, Any]]] = []
    n_tied, origin = 1, [0]  # origin: index in the tied set of each start
    if eof_name == "orthogonal":
        sw = np.sqrt(weights[work]) if use_weights else None
        tried = [plain_n] + [_to_norm(ExtendedParams.from_plain(c), centre, scale)
                             for c in _tied_finalists(plain, x, plain_eof)]
        n_tied, origin = len(tried), []
        costs: list[float] = []
        for j, st in enumerate(tried):
            tl = time.perf_counter()
            with single_threaded_blas():
                ref, cost, k, _, _ = _fit_level(st, xn[work], sw, eof_name, 1,
                                                {**lm_opts, "opt": "lm",
                                                 "max_nfev": TOL.lm_max_nfev,
                                                 "rtol": EXT.lm_rtol})
            nfev += k
            c1 = float(cost) if cost is not None else np.inf
            # optima whose costs agree within the polish's own tolerance are one (the same
            # curve reached from another start, or its quarter-turned description)
            if any(abs(c1 - c) <= EXT.lm_rtol * c for c in costs):
                continue
            costs.append(c1)
            w1 = _em_weights(ref, xn, weights, eof_name) if use_weights else weights
            ew, rms = world_eof(ref, w1)
            starts.append((ref, ew, w1, _level_record(
                world(ref), 1, ew, rms, plain_nfev + k,
                plain_time + time.perf_counter() - tl, True)))
            origin.append(j)
    else:
        ew, rms = world_eof(plain_n, weights)
        starts.append((plain_n, ew, weights,
                       _level_record(world(plain_n), 1, ew, rms, plain_nfev, plain_time, True)))
    success = bool(plain.success)
    with single_threaded_blas():
        run, k, n_runs = _progress(starts, multistart, xn, work, w_plain, use_weights,
                                   eof_name, pmin, pmax, rel_tol, patience, target, lm_opts,
                                   world_eof)
        nfev += k
        start_i = origin[run.start]
        history = [starts[run.start][3], *run.history]
        p_best, _, best_n = run.best
        weights = run.weights
        stopped, success, message = run.stopped, run.ok and success, run.msg
        if p_best > 1 and len(work) < n:  # final polish of the chosen level on every point
            tl = time.perf_counter()
            sw = np.sqrt(weights) if use_weights else None
            pol, _, k, ok, msg = _fit_level(best_n, xn, sw, eof_name, p_best,
                                         {**lm_opts, "opt": "lm", "rtol": EXT.lm_rtol})
            nfev += k
            success, message = ok, msg
            if use_weights:
                weights = _em_weights(pol, xn, weights, eof_name)
            ew, rms = world_eof(pol, weights)
            i = next(j for j, h in enumerate(history) if h["control_points"] == p_best)
            history[i] = _level_record(world(pol), p_best, ew, rms, history[i]["nfev"] + k,
                                       history[i]["time_s"] + time.perf_counter() - tl, True)
            best_n = pol
    best = world(best_n)
    rad = best.radial_distance(x)
    inl = weights >= TOL.robust_min_weight
    config: dict[str, Any] = {
        "model": "extended", "eof": eof_name, "optimizer": opt, "seed": int(seed),
        "robust": robust, "multistart": bool(multistart), "max_nfev": level_nfev,
        "control_points": [pmin, pmax], "rel_tol": float(rel_tol), "target": target,
        "patience": int(patience), **ga_opts, "kernels": _kernels.state(),
    }
    from .signature import representative, residual_profile

    metrics = {
        "rms_radial": float(np.sqrt(np.mean(rad[inl] ** 2))) if inl.any() else float("nan"),
        "eof_unweighted": ext_eof_value(best, x, eof_name),
        "inlier_fraction": float(inl.mean()),
        "control_points": p_best, "n_params": best.n_params, "levels": len(history),
        "n_starts": plain.metrics.get("n_starts", 1),
        "robust_iters": plain.metrics.get("robust_iters", 0),
        "normalisation": {"centre": centre.tolist(), "scale": scale},
        "stopped": stopped, "n_frames": n_runs,
        # level 1's start: how many of the plain fit's finalists tied (its own answer
        # included), and which one the chosen run started from (0: its own answer)
        "tied_starts": n_tied, "start_finalist": start_i,
        # the data's level of the signature, measured about the representative superquadric
        "residual_profile": residual_profile(representative(best), x).tolist(),
        "residual_profile_version": 1,
    }
    if dim == 2:  # RMS distance to the nearest curve point, world units
        od = _orthogonal_distances(best, x)
        metrics["rms_orthogonal"] = (float(np.sqrt(np.mean(od[inl] ** 2))) if inl.any()
                                     else float("nan"))
    w_ro = np.array(weights, copy=True)
    w_ro.setflags(write=False)
    inl.setflags(write=False)
    return ExtendedFitResult(
        model="extended", params=best, eof=ext_eof_value(best, x, eof_name, weights),
        eof_name=eof_name, success=success, message=f"{message}; {stopped}", nfev=nfev,
        runtime_s=time.perf_counter() - t0, inliers=inl, weights=w_ro, n_points=n,
        config=config, metrics=metrics, history=tuple(history), provenance=provenance(),
    )


def _tied_finalists(plain: Any, x: np.ndarray, eof: str) -> list[Any]:
    """The plain fit's finalists (world units) that tie with its answer or with the best of
    them in its own EOF (:func:`~shapelib.fit_select.tied`), its answer excluded."""
    from .fit_select import tied

    cands = [plain.params, *plain.finalists]
    if len(cands) == 1:
        return []
    return [cands[i] for i in tied(cands, x, eof) if i > 0]


@dataclass
class _Run:
    """The progression from one starting frame: levels ``max(2, pmin)..`` one at a time, with
    the stopping rule (see :func:`fit_extended`)."""

    cur: ExtendedParams
    best_eof: float
    weights: np.ndarray
    levels: list[tuple[int, float, ExtendedParams]]
    history: list[dict[str, Any]] = field(default_factory=list)
    nfev: int = 0
    stall: int = 0
    ok: bool = True
    msg: str = ""
    stopped: str = ""
    start: int = 0  # index of the level-1 start it runs from

    def step(self, p: int, xn: np.ndarray, work: np.ndarray, use_weights: bool, eof: str,
             rel_tol: float, patience: int, target: float | None, o: dict[str, Any],
             world_eof) -> None:
        tl = time.perf_counter()
        sw = np.sqrt(self.weights[work]) if use_weights else None
        new, cost, k, self.ok, self.msg = _fit_level(self.cur, xn[work], sw, eof, p, o)
        self.nfev += k
        if use_weights:
            self.weights = _em_weights(new, xn, self.weights, eof)
        ew, rms = world_eof(new, self.weights, cost if o["cost_is_eof"] else None)
        improved = (self.best_eof - ew) / max(self.best_eof, 1e-300) >= rel_tol
        self.history.append(_level_record(_scaled(new, o), p, ew, rms, k,
                                          time.perf_counter() - tl, improved))
        self.levels.append((p, ew, new))
        if ew < self.best_eof:  # warm-start the next level from the best model so far
            self.cur, self.best_eof = new, ew
        if target is not None and ew <= target:
            self.stopped = f"EOF reached the target {target:g}"
            return
        self.stall = 0 if improved else self.stall + 1
        if self.stall >= patience:
            self.stopped = (f"EOF improved by less than rel_tol={rel_tol:g} for {patience} "
                            "level(s)")

    @property
    def best(self) -> tuple[int, float, ExtendedParams]:
        return min(self.levels, key=lambda r: r[1])


def _progress(starts: list[tuple[ExtendedParams, float, np.ndarray, dict[str, Any]]],
              multistart: bool, xn: np.ndarray, work: np.ndarray, w_plain: np.ndarray,
              use_weights: bool, eof: str, pmin: int, pmax: int, rel_tol: float,
              patience: int, target: float | None, o: dict[str, Any], world_eof
              ) -> tuple[_Run, int, int]:
    """Run the progression from every frame (:func:`_frames`) of every level-1 start
    ``(model, EOF, weights, record)`` for ``EXT.frame_levels`` levels (3D; in 2D every run
    goes to the end), then only the best run on to ``pmax``; returns that run, the
    evaluations of all of them and the number of runs.

    Runs are compared by their best level's EOF; in the orthogonal distance under
    ``w_plain``, weights they all share (a run's own EM weights would let a wrong basin weigh
    its misfit out).  Elsewhere (3D) under each run's own weights, as before: the common
    weights were measured on the 2D outlines only, and on the footbones segmentation
    (bench_extended's foot section) they moved the RMS radial error from 0.4102 to 0.4113."""
    runs = []
    for i, (m, ew, w, _) in enumerate(starts):
        frames = _frames(m) if multistart and pmax >= 2 else [m]
        runs += [_Run(cur=fr, best_eof=ew, weights=w.copy(), start=i,
                      levels=[(1, ew, m)] if pmin == 1 else []) for fr in frames]
    n_runs = len(runs)

    def score(r: _Run) -> float:
        if not (use_weights and eof == "orthogonal"):  # unweighted: all share unit weights
            return r.best[1]
        return float(world_eof(r.best[2], w_plain)[0])

    first, dropped = max(2, pmin), 0
    for p in range(first, pmax + 1):
        for r in runs:
            if not r.stopped:
                r.step(p, xn, work, use_weights, eof, rel_tol, patience, target, o, world_eof)
        if xn.shape[1] == 3 and p == first + EXT.frame_levels - 1 and len(runs) > 1:
            keep = min(runs, key=score)
            dropped = sum(r.nfev for r in runs) - keep.nfev
            runs = [keep]
        if all(r.stopped for r in runs):
            break
    run = min(runs, key=score)
    if not run.stopped:
        run.stopped = "reached the maximum number of control points"
    return run, dropped + sum(r.nfev for r in runs), n_runs


def _scaled(pn: ExtendedParams, o: dict[str, Any]) -> ExtendedParams:
    return _to_world(pn, o["centre"], o["scale"])


def _subset(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of a seeded subsample of ``k`` of ``n`` points (all when n <= k)."""
    if n <= k:
        return np.arange(n)
    return np.sort(rng.choice(n, k, replace=False))


def _fit_level(start: ExtendedParams, x: np.ndarray, sqrt_w: np.ndarray | None, eof: str,
               p: int, o: dict[str, Any]
               ) -> tuple[ExtendedParams, float | None, int, bool, str]:
    """One level: resample ``start`` to ``p`` controls and refit by LM, GA or both.  Returns
    the model, the LM's final cost ``sum w r^2`` (None after GA alone), the evaluations, the
    success flag and the message."""
    start = start.with_controls(p)
    counts = (p, p) if start.dim == 3 else (p,)
    prob = ExtendedProblem(x=x, eof=eof, counts=counts,
                           r0=start.rotation if start.dim == 3 else np.eye(3), sqrt_w=sqrt_w)
    th = prob.pack(start)
    k, ok, msg, cost = 0, True, "", None
    if o["opt"] in ("ga", "hybrid"):
        th, k, ok, msg = _ga_level(prob, th, o["seed"] + p, o["ga_pop"], o["ga_gen"],
                                   EXT.ga_points)
    if o["opt"] in ("lm", "hybrid"):
        th, cost, k2, ok, msg = polish_ext_cost(prob, th, o["max_nfev"], o["rtol"])
        k += k2
    return prob.unpack(th), cost, k, ok, msg


def _orthogonal_distances(model: ExtendedParams, x: np.ndarray) -> np.ndarray:
    """Signed distances (N,) of points ``x`` (N, 2) to the nearest point of a 2D model, by
    the compiled foot search when the kernels are enabled (else :mod:`shapelib.contour`)."""
    prob = ExtendedProblem(x=x, eof="orthogonal", counts=(len(model.controls),))
    return prob.residuals(prob.pack(model))


def _em_weights(model: ExtendedParams, xn: np.ndarray, weights: np.ndarray,
                eof: str = "eof2") -> np.ndarray:
    """One EM update of the inlier probabilities from the current model's residuals (the
    orthogonal distance for an orthogonal fit, else the radial one)."""
    from .fit_em import mixture_weights

    if eof == "orthogonal":
        d = _orthogonal_distances(model, xn)
    else:
        d = model.radial_distance(xn)
    sigma = max(float(np.sqrt((weights @ d**2) / max(weights.sum(), 1e-12))), 1e-4)
    pi_in = float(np.clip(weights.mean(), 0.05, 0.999))
    if model.dim == 3:
        surf = float(model.mesh(24).area)
    else:
        line = model.polyline(256)
        surf = float(np.sum(np.linalg.norm(np.roll(line, -1, axis=0) - line, axis=1)))
    box = float(np.prod(np.maximum(np.ptp(xn, axis=0), 1e-6)))
    return mixture_weights(d, sigma, pi_in, surf, box)


def _frames(plain: ExtendedParams) -> list[ExtendedParams]:
    """Starting frames that differ in which object axis carries the latitude (3D: each of the
    three axes as z, cyclically), or by a quarter turn (2D).  The plain model is symmetric under
    these; the extended model is not, and the wrong choice is a local minimum.

    In 3D a frame whose two equatorial semi-axes are within ``EXT.turn_ratio`` of each other
    also gets starts turned by +-pi/4 about its latitude axis: the plain fit's orientation in
    that plane is then ill-determined, and the longitude spline's phase is a local minimum
    (measured: a benchmark shape with semi-axes 0.80, 0.77, 0.87 ended at 1.1% of its size
    from the 3 frames and at 0.03% with the turned starts)."""
    if plain.dim == 2:
        r = plain.rotation
        turn = np.array([[0.0, -1.0], [1.0, 0.0]])
        return [plain, plain.replace(size=plain.size[::-1], rotation=r @ turn)]
    out, turned = [], []
    for perm in ([0, 1, 2], [1, 2, 0], [2, 0, 1]):
        fr = (plain.replace(size=plain.size[perm], rotation=plain.rotation[:, perm],
                            controls_eta=[1.0], controls_omega=[1.0]) if perm != [0, 1, 2]
              else plain)
        out.append(fr)
        a1, a2 = fr.size[0], fr.size[1]
        if max(a1, a2) / min(a1, a2) < EXT.turn_ratio:
            for ang in (np.pi / 4, -np.pi / 4):
                turned.append(fr.replace(rotation=fr.rotation @ exp_so3(np.array([0, 0, ang]))))
    return out + turned


__all__ = ["EXT", "EXT_EOF_NAMES", "ExtendedDefaults", "ExtendedFitResult", "ExtendedProblem",
           "check_ext_eof", "ext_eof_value", "fit_extended", "polish_ext", "pose_derivatives",
           "result_from_dict"]
