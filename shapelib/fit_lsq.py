"""Least-squares recovery of a plain superquadric: the stages of the default fit.

On points already normalised to zero mean and unit RMS radius (see :func:`shapelib.fit`):

``strays -> starts -> rank (probe) -> converge -> escalate -> robust (EM) -> finish``

1. :func:`detect_strays`: a k-NN density test on a seeded subsample flags points off the
   surface; when there are enough of them the robust stage runs.
2. :func:`~shapelib.moments.moment_starts` gives one start per discrete ambiguity, the first
   (the unturned moment frame) being the *primary* start; :func:`~shapelib.fit_starts.probe`
   ranks them with a few batched Marquardt steps.
3. :func:`converge_subsampled` converges the primary start and the probe's finalists on a
   shared subsample and keeps one by :func:`~shapelib.fit_select.choose`: the primary start's
   fit unless another is significantly better (a paired test on per-point residuals).
4. A fit whose residual is far above the measured surface noise is challenged by the wide
   start set (:func:`~shapelib.fit_starts.wide_starts`), the same rule deciding; the winner
   is polished on all points (:func:`polish_all`).
5. Robust mode: EM inlier weights (:mod:`shapelib.fit_em`), re-ranked and escalated on the
   inliers.
6. A partial view that the model explains down to its noise is finished in the orthogonal
   distance (:mod:`shapelib.orthogonal`), its centre on the plane of the view's rim
   (:mod:`shapelib.rim`): the unseen part mirrors the seen one.

Every stage records what it decided in :class:`LsqOutcome`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from . import _kernels
from .defaults import TOL
from .eof import Problem
from .fit_em import EMOutcome, em, em_finish
from .fit_noise import local_noise, sparse_points
from .fit_select import (
    adequate,
    choose,
    consensus,
    eof_cost,
    partial_view,
    significantly_worse,
)
from .fit_starts import bounds, finite, probe, probe_bounds, subsample, wide_starts
from .lm import lm_problem
from .moments import moment_starts
from .params import SuperquadricParams
from .superquadric import radial_distance


@dataclass(frozen=True)
class LsqOutcome:
    """Normalised-frame outcome of :func:`fit_superquadric_lsq`.

    ``stages`` records each decision that changed the result (escalated, robust, partial
    view finished in the orthogonal distance...), for the fit's provenance.  ``finalists``
    are the candidates the unweighted stages chose among, as converged there (see
    :func:`converge_subsampled`; empty when none was compared); they do not change the fit.
    """

    params: SuperquadricParams
    weights: np.ndarray
    nfev: int
    success: bool
    message: str
    n_starts: int
    robust_iters: int
    outlier_fraction: float
    stages: dict[str, Any] = field(default_factory=dict)
    finalists: tuple[SuperquadricParams, ...] = ()


@dataclass(frozen=True)
class Strays:
    """The density test's verdict: ``w0`` 0/1 weights of ``dens_i`` (None: no strays)."""

    dens_i: np.ndarray
    w0: np.ndarray | None
    knn: tuple[np.ndarray, np.ndarray] | None

    @property
    def dense(self) -> np.ndarray:
        """Indices of the density subsample's points that are not strays."""
        return self.dens_i if self.w0 is None else self.dens_i[self.w0 > 0]


@dataclass(frozen=True)
class Fit:
    """What a stage hands on: the fit, how it stopped, and what the stage spent and tried."""

    params: SuperquadricParams
    weights: np.ndarray
    success: bool
    message: str
    nfev: int = 0
    robust_iters: int = 0
    n_wide: int = 0  # wide starts searched by an escalation (0: none)
    noise: float | None = None  # the inliers' local surface noise, if the stage measured it
    finalists: tuple[SuperquadricParams, ...] = ()  # candidates compared (converge_subsampled)


_POLISH_MESSAGES = {
    0: "iteration budget (max_nfev) reached before convergence",
    1: "converged: relative EOF decrease below TOL.polish_rtol, or parameters settled",
    2: "converged: no damped step lowers the EOF further",
    3: "converged: stalled, the last TOL.stall_steps steps lowered the EOF by less than "
       "TOL.stall_rtol",
}


def polish(prob: Problem, theta0: np.ndarray, max_nfev: int) -> tuple[np.ndarray, int, bool, str]:
    """Levenberg-Marquardt from ``theta0`` to convergence on all of ``prob``'s points.

    With the compiled kernels: the projected Marquardt loop of :mod:`shapelib._kernels`, run
    until an accepted step lowers the EOF by less than ``TOL.polish_rtol`` or no damped step
    lowers it.  After ``max_nfev`` steps it goes on in stretches of ``TOL.stall_steps`` (at
    most ``TOL.stall_stretches``) while each lowers the EOF by at least ``TOL.stall_rtol``
    (relative); a stretch below that ends it as converged (stalled), the message says which
    rule stopped it, and ``success`` is False only when the last stretch still paid.
    Without them:
    :func:`scipy.optimize.least_squares`, MINPACK's ``lm`` first and, if it leaves the
    exponent box (or fails), the bounded trust-region reflective ``trf`` inside the box.
    """
    lo, hi = bounds(prob.dim, prob.x)
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    if _kernels.enabled() and len(prob.x) > prob.n:
        plo, phi = finite(lo, hi)

        def run(th: np.ndarray, steps: int) -> tuple[np.ndarray, float, int, int]:
            t, c, k, st = _kernels.lm(prob.xt, prob.sw, np.ascontiguousarray(th), prob.r0,
                                      prob.code, plo, phi, steps, 1e-3, TOL.polish_rtol, False)
            return t, float(c), int(k), int(st)

        th, cost, nfev, status = run(theta0, max_nfev)
        # out of budget: go on in stretches while they pay; a stretch that lowers the EOF by
        # less than TOL.stall_rtol ends the fit as converged (stalled)
        for _ in range(TOL.stall_stretches):
            if status != 0:
                break
            th, new, k, status = run(th, TOL.stall_steps)
            nfev += k
            if status == 0 and cost - new < TOL.stall_rtol * cost:
                status = 3
            cost = new
        return th, nfev, bool(status > 0), _POLISH_MESSAGES[status]

    # MINPACK asks for J only at points whose residuals it has just evaluated: keep it.
    last: dict[str, np.ndarray] = {}
    with_jac = _kernels.enabled()

    def fun(t: np.ndarray) -> np.ndarray:
        r, j = prob.evaluate(t, jacobian=with_jac)
        if with_jac:
            last["t"], last["j"] = t.copy(), j
        return r

    def jac(t: np.ndarray) -> np.ndarray:
        if "t" in last and np.array_equal(last["t"], t):
            return last["j"]
        return prob.evaluate(t, jacobian=True)[1]

    nfev = 0
    if len(prob.x) > prob.n:
        sol = least_squares(fun, theta0, jac=jac, method="lm", ftol=TOL.lm_ftol,
                            xtol=TOL.lm_xtol, gtol=TOL.lm_gtol, max_nfev=max_nfev)
        nfev += int(sol.nfev)
        if sol.status > 0 and np.all(sol.x >= lo) and np.all(sol.x <= hi):
            return sol.x, nfev, True, str(sol.message)
    sol = least_squares(fun, theta0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        ftol=TOL.lm_ftol, xtol=TOL.lm_xtol, gtol=TOL.lm_gtol, max_nfev=max_nfev)
    return sol.x, nfev + int(sol.nfev), bool(sol.status > 0), str(sol.message)


def converge_subsampled(x: np.ndarray, start: SuperquadricParams | list[SuperquadricParams],
                        eof: str, weights: np.ndarray | None, rng: np.random.Generator,
                        incumbent: int | None = None,
                        seen: list[SuperquadricParams] | None = None
                        ) -> tuple[SuperquadricParams, int]:
    """Converge starts on seeded subsamples and keep one; ``(fit, nfev)``.

    Given several starts, each converges on one shared subsample (``TOL.final_points``) and
    :func:`~shapelib.fit_select.choose` keeps one (the ``incumbent`` unless another is
    significantly better); it then converges on ``TOL.polish_points``, next to the optimum
    that :func:`polish` on all points reaches in a few steps.  ``seen``, if given, collects
    the converged candidates that were compared (a list the caller owns; nothing else reads
    it here).
    """
    dim = x.shape[1]
    nfev = 0
    cands = start if isinstance(start, list) else [start]
    n = len(x)

    def converge(c: SuperquadricParams, idx: np.ndarray, iters: int) -> SuperquadricParams:
        nonlocal nfev
        sw = None if weights is None else np.sqrt(weights[idx])
        prob = Problem(x=x[idx], eof=eof, r0=c.rotation if dim == 3 else np.eye(3), sqrt_w=sw)
        lo, hi = probe_bounds(dim, prob.x)
        th, _, k = lm_problem(prob, prob.pack(c), lo, hi, iters=iters, rtol=1e-9)
        nfev += k
        return prob.unpack(th)

    def pick(m: int) -> np.ndarray:
        return rng.choice(n, m, replace=False) if n > m else np.arange(n)

    cur = cands[0]
    if len(cands) > 1:
        idx = pick(TOL.final_points)
        done = [converge(c, idx, 15) for c in cands]
        cur = done[choose(done, x[idx], eof, incumbent=incumbent, data=x)]
        if seen is not None:
            seen.extend(done)
    if n > 1.5 * TOL.polish_points:
        cur = converge(cur, pick(TOL.polish_points), 40)
    return cur, nfev


def polish_all(x: np.ndarray, cur: SuperquadricParams, eof: str, weights: np.ndarray | None,
               max_nfev: int) -> tuple[SuperquadricParams, int, bool, str]:
    """:func:`polish` of ``cur`` on every point (weighted by ``weights`` if given)."""
    sw = None if weights is None else np.sqrt(weights)
    prob = Problem(x=x, eof=eof, r0=cur.rotation if x.shape[1] == 3 else np.eye(3), sqrt_w=sw)
    th, k, ok, msg = polish(prob, prob.pack(cur), max_nfev)
    return prob.unpack(th), k, ok, msg


def staged_polish(x: np.ndarray, start: SuperquadricParams | list[SuperquadricParams],
                  eof: str, weights: np.ndarray | None, max_nfev: int,
                  rng: np.random.Generator, incumbent: int | None = None,
                  seen: list[SuperquadricParams] | None = None
                  ) -> tuple[SuperquadricParams, int, bool, str]:
    """:func:`converge_subsampled`, then :func:`polish_all`; ``(fit, nfev, success, msg)``."""
    cur, nfev = converge_subsampled(x, start, eof, weights, rng, incumbent, seen)
    cur, k, ok, msg = polish_all(x, cur, eof, weights, max_nfev)
    return cur, nfev + k, ok, msg


# ----------------------------------------------------------------------------- stages


def detect_strays(x: np.ndarray, robust: str | bool, want_knn: bool,
                  rng: np.random.Generator) -> Strays:
    """Stage 1: stray points by k-NN density on a seeded subsample (``TOL.density_points``).

    ``robust=True`` always weights them out, ``"auto"`` when more than
    ``TOL.sparse_fraction`` of the subsample is sparse, ``False`` never.  Small clouds get
    one k-NN query that the noise estimate reuses.
    """
    n = len(x)
    dens_i = rng.choice(n, min(n, TOL.density_points), replace=False)
    knn = cKDTree(x).query(x, 12) if n <= TOL.density_points and want_knn else None
    w0 = None
    if robust is not False:
        sparse = sparse_points(x[dens_i], dk=None if knn is None else knn[0][dens_i, 8])
        if robust is True or float(np.mean(sparse)) > TOL.sparse_fraction:
            w0 = np.where(sparse, 0.0, 1.0)
    return Strays(dens_i=dens_i, w0=w0, knn=knn)


def _rms(params: SuperquadricParams, x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(radial_distance(params, x) ** 2)))


def _escalates(escalate: str | bool, far: bool) -> bool:
    """The escalation's decision: the test's verdict ``far`` unless one was forced."""
    return far if escalate == "auto" else bool(escalate)


def _far_above(rms: float, noise: float) -> bool:
    """True when a residual ``rms`` exceeds ``TOL.escalate_factor`` x noise + floor."""
    return rms > TOL.escalate_factor * noise + TOL.escalate_floor


def plain_stage(x: np.ndarray, primary: SuperquadricParams,
                finalists: list[SuperquadricParams], pick: np.ndarray, eof: str,
                searching: bool, knn: Any, max_nfev: int, rng: np.random.Generator,
                escalate: str | bool = "auto") -> Fit:
    """Stages 3-4 without strays: converge the primary start, then let the probe's finalists
    and, for a fit far above the noise, the wide start set challenge it.

    ``escalate``: ``"auto"`` searches the wide set when the fit is far above the noise,
    ``True`` / ``False`` always / never (the noise is measured either way, so a replayed
    decision draws the same random numbers as the original).

    The primary start (the unturned moment frame) is the fit's default path; a challenger
    replaces it only when significantly better (:func:`~shapelib.fit_select.choose` with the
    incumbent), so near-tied basins of a real shape do not flip with a resampling.
    """
    # a large cloud is polished on all points once, after the choice; a small one first
    # (its subsample stage is a single 400-point one, too coarse to judge escalation by)
    defer = len(x) > 1.5 * TOL.polish_points
    seen: list[SuperquadricParams] = []  # every candidate compared, for Fit.finalists

    def settle(cands: list[SuperquadricParams], incumbent: int | None
               ) -> tuple[SuperquadricParams, int, tuple[bool, str] | None]:
        if defer:
            return (*converge_subsampled(x, cands, eof, None, rng, incumbent, seen), None)
        fit, k, ok, msg = staged_polish(x, cands, eof, None, max_nfev, rng, incumbent, seen)
        return fit, k, (ok, msg)

    cur, nfev, status = settle([primary] + (finalists if searching else []), 0)
    n_wide = 0
    rms = _rms(cur, x)  # the noise estimate only when the floor alone does not settle it
    noise = None
    if searching and rms > TOL.escalate_floor:
        noise = local_noise(x, rng, nb=None if knn is None else knn[1])
    if searching and _escalates(escalate, noise is not None and _far_above(rms, noise)):
        wide = wide_starts(x)
        n_wide = len(wide)
        ranked, k = probe(x[pick], wide, eof, rounds=TOL.escalate_rounds)
        nfev += k
        new, k, new_status = settle([r[1] for r in ranked], None)
        nfev += k
        if choose([cur, new], x, eof, incumbent=0) == 1:
            cur, status = new, new_status
    if status is None:
        cur, k, ok, msg = polish_all(x, cur, eof, None, max_nfev)
        nfev += k
    else:
        ok, msg = status
    return Fit(cur, np.ones(len(x)), ok, msg, nfev=nfev, n_wide=n_wide, noise=noise,
               finalists=tuple(seen))


def robust_stage(x: np.ndarray, cur: SuperquadricParams, eof: str, strays: Strays,
                 n_starts: int, searching: bool, max_nfev: int, rng: np.random.Generator,
                 escalate: str | bool = "auto") -> Fit:
    """Stage 5: EM weights, re-ranked on the inliers, escalated when far above the noise.

    Points the density test called strays stay out of the re-ranking and the escalation,
    whatever EM made of them.  Candidates of the escalation are compared by consensus
    (points within 3 noise of the surface), not by their weighted EOF, which a wrong basin's
    adapted weights can make look best.  ``n_starts`` is the size of the first start set;
    ``escalate`` as in :func:`plain_stage`.
    """
    dens_i = strays.dens_i
    dens_ok = np.ones(len(dens_i), bool) if strays.w0 is None else strays.w0 > 0
    # EM's Gaussian is bounded by the surface noise of the dense points (all of them: no
    # draw from rng), or a run from a wrong basin widens it until strays become inliers
    s_max = TOL.em_sigma_factor * local_noise(x[strays.dense], rng, m=len(strays.dense))
    out = em(x, cur, eof, strays.w0, dens_i, max_nfev, sigma_max=s_max)
    nfev, iters = out.nfev, out.iters
    n_wide = 0
    if searching:
        inl = dens_i[(out.weights[dens_i] >= TOL.robust_min_weight) & dens_ok]
        if len(inl) > 4 * n_starts:
            ranked, k = probe(x[subsample(inl, rng)], moment_starts(x[inl]), eof)
            nfev += k
            if ranked[0][0] < TOL.rerank_gain * eof_cost(out.params, x[inl], eof):
                w_re = ((out.weights[dens_i] >= TOL.robust_min_weight) & dens_ok).astype(float)
                alt = em(x, ranked[0][1], eof, w_re, dens_i, max_nfev, sigma_max=s_max)
                nfev += alt.nfev
                w_in = alt.weights >= TOL.robust_min_weight
                if eof_cost(alt.params, x[w_in], eof) <= eof_cost(out.params, x[w_in], eof):
                    out = EMOutcome(alt.params, alt.weights, iters + alt.iters, 0, alt.success,
                                    alt.message)
                    iters = out.iters
        inl_all = out.weights >= TOL.robust_min_weight
        noise = local_noise(x[inl_all], rng)
        pool = dens_i[(out.weights[dens_i] >= TOL.robust_min_weight) & dens_ok]
        # as the re-ranking above: too few inliers left to rank starts by (an EM that
        # weighted nearly every point out) is no search, whatever ``escalate`` says
        if len(pool) > 4 * n_starts and _escalates(
                escalate, _far_above(_rms(out.params, x[inl_all]), noise)):
            tol = TOL.consensus_noise * noise
            base = consensus(out.params, x, tol)
            wide = wide_starts(x[pool])
            n_wide = len(wide)
            ranked, k = probe(x[subsample(pool, rng)], wide, eof, rounds=TOL.escalate_rounds)
            nfev += k
            w_sub = ((out.weights[dens_i] >= TOL.robust_min_weight) & dens_ok).astype(float)
            best, won = base, None
            for _, cand, _ in ranked:  # EM on the subsample only; the winner is polished
                trial = em(x, cand, eof, w_sub, dens_i, max_nfev, finish=False,
                           sigma_max=s_max)
                nfev += trial.nfev
                score = consensus(trial.params, x, tol)
                if score > best:
                    best, won = score, trial
            if won is not None:
                new = em_finish(x, won.params, eof, won.weights, max_nfev, s_max)
                nfev += new.nfev
                if consensus(new.params, x, tol) >= base:
                    out = EMOutcome(new.params, new.weights, iters, 0, new.success, new.message)
    return Fit(out.params, out.weights, out.success, out.message, nfev=nfev,
               robust_iters=iters, n_wide=n_wide)


def fit_superquadric_lsq(x: np.ndarray, *, eof: str, seed: int, robust: str | bool,
                         multistart: bool, max_nfev: int,
                         start: SuperquadricParams | None = None,
                         finish: str = "eof", escalate: str | bool = "auto") -> LsqOutcome:
    """Fit a plain superquadric to normalised points ``x`` (N, d).

    Parameters
    ----------
    x : (N, d) float
        Points with zero mean and unit RMS radius.
    eof : str
        EOF to minimise (see :mod:`shapelib.eof`).
    seed : int
        Seed of every subsample.
    robust : {"auto", True, False}
        EM inlier weighting: always, never, or ``"auto"``: when more than
        ``TOL.sparse_fraction`` of a subsample lies in sparse neighbourhoods (strays off the
        surface, see :func:`~shapelib.fit_noise.sparse_points`).
    multistart : bool
        Probe every discrete ambiguity (else the first moment start only).
    max_nfev : int
        Budget of each polish.
    start : SuperquadricParams, optional
        Use this single start instead of the moment starts.
    finish : {"eof", "auto", "orthogonal"}
        The last stage: ``"eof"`` ends in the EOF's optimum; ``"auto"`` (3D) finishes a
        partial view (:func:`~shapelib.fit_select.partial_view`) that the model explains down
        to its noise (:func:`~shapelib.fit_select.adequate`) in the orthogonal distance
        (:mod:`shapelib.orthogonal`), since the EOF's own optimum is biased on partial views
        with the rim prior on its centre when the points have a rim (:mod:`shapelib.rim`;
        the result then no longer minimises ``eof`` exactly); ``"orthogonal"`` (3D) always
        finishes so.
    escalate : {"auto", True, False}
        The wide-start escalation (see :func:`plain_stage`); only when searching.
    """
    rng = np.random.default_rng(seed)
    searching = multistart and start is None
    strays = detect_strays(x, robust, robust is not False or searching, rng)
    if start is not None:
        starts = [start]
    else:
        starts = [s for e0 in TOL.start_eps for s in moment_starts(x[strays.dense]
                                                                   if strays.w0 is not None
                                                                   else x, eps0=e0)]
        starts = starts if multistart else starts[:1]
    pool = np.arange(len(x)) if strays.w0 is None else strays.dense
    pick = subsample(pool, rng)
    nfev = 0
    finalists = [starts[0]]
    if len(starts) > 1:
        ranked, nfev = probe(x[pick], starts, eof)
        finalists = [r[1] for r in ranked[:TOL.finalists]]
    if strays.w0 is None:
        fit = plain_stage(x, starts[0], finalists if len(starts) > 1 else [], pick, eof,
                          searching, strays.knn, max_nfev, rng, escalate)
    else:
        fit = robust_stage(x, finalists[0], eof, strays, len(starts),
                           searching and len(starts) > 1, max_nfev, rng, escalate)
    nfev += fit.nfev
    stages: dict[str, Any] = {"robust": strays.w0 is not None, "escalated": fit.n_wide > 0,
                              "robust_fallback": False, "orthogonal_finish": False,
                              "rim_prior": False}
    cur, weights, ok, msg = fit.params, fit.weights, fit.success, fit.message
    compared = fit.finalists
    kept = float(np.mean(weights >= TOL.robust_min_weight))
    if stages["robust"] and (kept < TOL.robust_collapse
                             or kept * len(x) < 3 * len(bounds(x.shape[1])[0])):
        # a robust stage that rejects most points explained a part of the shape, not strays
        seen: list[SuperquadricParams] = []
        cur, k, ok, msg = staged_polish(x, finalists, eof, None, max_nfev, rng, seen=seen)
        nfev += k
        compared = tuple(seen)
        msg = (f"{msg}; the robust stage kept only {kept:.0%} of the points, so the "
               "unweighted fit is reported")
        weights = np.ones(len(x))
        stages["robust_fallback"] = True
    # only where the model explains the view down to its noise: a real whole shape's
    # centroid is off its fit's centre too, and there the finish made fits less stable
    if x.shape[1] == 3 and (finish == "orthogonal" or (
            finish == "auto" and partial_view(cur, x, weights)
            and adequate(cur, x, weights, rng, noise=fit.noise))):
        cur, k, on_rim = _orthogonal_polish(x, cur, weights if stages["robust"] else None,
                                            weights >= TOL.robust_min_weight, rng)
        nfev += k
        msg = f"{msg}; partial view: refined in the orthogonal distance" + (
            ", its centre on the rim's plane (rim prior)" if on_rim else "")
        stages["orthogonal_finish"] = True
        stages["rim_prior"] = on_rim
    n_starts = len(starts) + fit.n_wide
    return LsqOutcome(params=cur, weights=weights, nfev=nfev, success=ok, message=msg,
                      n_starts=n_starts, robust_iters=fit.robust_iters,
                      outlier_fraction=float(np.mean(weights < TOL.robust_min_weight)),
                      stages=stages, finalists=compared)


def _orthogonal_polish(x: np.ndarray, cur: SuperquadricParams, weights: np.ndarray | None,
                       inliers: np.ndarray, rng: np.random.Generator
                       ) -> tuple[SuperquadricParams, int, bool]:
    """Final polish of a partial view's fit in the orthogonal distance (ML under Gaussian
    noise); ``(fit, nfev, rim prior used)``.

    When the inliers have a rim (:func:`~shapelib.rim.find_rim`), the centre gets its
    Gaussian prior: the rim's centroid along the rim's normal, with the centroid's standard
    error, the data's noise being the start's RMS orthogonal distance (the MAP fit).  A
    MAP fit significantly worse on the inliers than the start (an open shape whose rim is
    no view's) gives way to the plain orthogonal polish.
    """
    from .orthogonal import orthogonal_distance, orthogonal_polish
    from .rim import find_rim

    lo, hi = probe_bounds(3, x)
    rim = find_rim(x[inliers], rng)
    if rim is not None:
        prior = (rim.normal, float(rim.normal @ rim.centroid),
                 max(rim.offset_se, TOL.rim_se_floor))
        held, k = orthogonal_polish(x, cur, lo, hi, weights=weights, centre_prior=prior)
        # the prior settles what the data leave open, never what they decide: kept unless
        # it fits the inliers significantly worse than the start (choose's paired test)
        xi = x[inliers]
        if not significantly_worse(orthogonal_distance(held, xi) ** 2,
                                   orthogonal_distance(cur, xi) ** 2):
            return held, k, True
    else:
        k = 0
    new, k2 = orthogonal_polish(x, cur, lo, hi, weights=weights)
    return new, k + k2, False


__all__ = ["LsqOutcome", "bounds", "detect_strays", "fit_superquadric_lsq", "partial_view",
           "plain_stage", "polish", "robust_stage", "staged_polish"]
