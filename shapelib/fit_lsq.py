"""Least-squares recovery of a plain superquadric: multi-start LM plus robust EM reweighting.

The pipeline, on points already normalised to zero mean and unit RMS radius:

1. :func:`~shapelib.moments.moment_starts` gives one start per discrete ambiguity.
2. Each start is probed with a few Marquardt steps on a seeded subsample; the best survives.
3. :func:`scipy.optimize.least_squares` (``trf``, analytic Jacobian, bounded exponents) polishes
   it on all points.
4. Robust mode: an EM loop over a Gaussian (surface) + uniform (box) mixture of the radial
   residuals gives each point an inlier probability ``w_i``; the LM is re-solved with residuals
   scaled by ``sqrt(w_i)`` until the weights settle (after EMS, Liu et al. 2022, but on the
   chosen EOF rather than a probabilistic surface model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from . import _kernels
from .defaults import TOL
from .eof import Problem, pack_theta, unpack_theta
from .lm import lm_problem, lm_starts
from .moments import moment_starts
from .params import SuperquadricParams
from .superquadric import radial_distance


@dataclass(frozen=True)
class LsqOutcome:
    """Normalised-frame outcome of :func:`fit_superquadric_lsq`."""

    params: SuperquadricParams
    weights: np.ndarray
    nfev: int
    success: bool
    message: str
    n_starts: int
    robust_iters: int
    outlier_fraction: float


def bounds(dim: int, x: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds on ``theta`` in the normalised frame (unit RMS radius).

    Sizes lie in ``[TOL.size_min_rel, TOL.size_max_rel]``, exponents in
    ``[TOL.eps_min, TOL.eps_max]``; with data ``x`` (N, d) the centre is kept inside the data's
    bounding box grown by ``TOL.centre_margin`` of its span on each side (the centre of a
    closed surface lies inside the hull of its samples; on a partial view, near its edge).
    """
    n_eps = 2 if dim == 3 else 1
    n_rot = 3 if dim == 3 else 1
    if x is None:
        t_lo, t_hi = np.full(dim, -np.inf), np.full(dim, np.inf)
    else:
        mn, mx = x.min(axis=0), x.max(axis=0)
        pad = TOL.centre_margin * (mx - mn)
        t_lo, t_hi = mn - pad, mx + pad
    lo = np.concatenate([np.full(dim, np.log(TOL.size_min_rel)), np.full(n_eps, TOL.eps_min),
                         np.full(n_rot, -np.inf), t_lo])
    hi = np.concatenate([np.full(dim, np.log(TOL.size_max_rel)), np.full(n_eps, TOL.eps_max),
                         np.full(n_rot, np.inf), t_hi])
    return lo, hi


def _probe_lo_hi(dim: int, x: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = bounds(dim, x)
    return np.where(np.isfinite(lo), lo, -1e6), np.where(np.isfinite(hi), hi, 1e6)


_POLISH_MESSAGES = {
    0: "iteration budget (max_nfev) reached before convergence",
    1: "converged: relative EOF decrease below TOL.polish_rtol, or parameters settled",
    2: "converged: no damped step lowers the EOF further",
}


def polish(prob: Problem, theta0: np.ndarray, max_nfev: int) -> tuple[np.ndarray, int, bool, str]:
    """Levenberg-Marquardt from ``theta0`` to convergence on all of ``prob``'s points.

    With the compiled kernels: the Marquardt loop of :mod:`shapelib._kernels` (projected onto
    the bounds), run until an accepted step lowers the EOF by less than ``TOL.polish_rtol``
    or no damped step lowers it (at most ``max_nfev`` steps); scipy's per-call overhead
    was most of a 2D fit's time.  Without them: :func:`scipy.optimize.least_squares`,
    MINPACK's ``lm`` first (analytic Jacobian) and, if it leaves the exponent box (or fails),
    the bounded trust-region reflective ``trf`` inside the box.
    """
    lo, hi = bounds(prob.dim, prob.x)
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    if _kernels.enabled() and len(prob.x) > prob.n:
        th, _, nfev, status = _kernels.lm(
            prob.xt, prob.sw, np.ascontiguousarray(theta0), prob.r0, prob.code,
            np.where(np.isfinite(lo), lo, -1e6), np.where(np.isfinite(hi), hi, 1e6), max_nfev,
            1e-3, TOL.polish_rtol, False)
        return th, int(nfev), bool(status > 0), _POLISH_MESSAGES[int(status)]

    # The compiled kernel computes the Jacobian nearly for free alongside the residuals, and
    # MINPACK only asks for J at points whose residuals it has just evaluated: keep it.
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


def _surface_area(params: SuperquadricParams) -> float:
    a = params.size
    if params.dim == 3:
        p = 1.6075  # Knud Thomsen's ellipsoid approximation; weights only need the scale
        return float(4 * np.pi * ((a[0]**p * a[1]**p + a[0]**p * a[2]**p + a[1]**p * a[2]**p)
                                  / 3) ** (1 / p))
    h = ((a[0] - a[1]) / (a[0] + a[1])) ** 2
    return float(np.pi * (a[0] + a[1]) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h))))


def mixture_weights(d: np.ndarray, sigma: float, pi_in: float, surface: float,
                    box_volume: float) -> np.ndarray:
    """Posterior inlier probabilities under a Gaussian-on-surface + uniform-in-box mixture.

    Parameters
    ----------
    d : (N,) float
        Distances to the surface.
    sigma : float
        Gaussian spread of inliers about the surface.
    pi_in : float
        Prior inlier fraction.
    surface : float
        Surface area (length in 2D) of the model; inlier density is N(d; sigma) / surface.
    box_volume : float
        Volume (area) of the data's bounding box; outlier density is 1 / box_volume.
    """
    log_in = (np.log(pi_in) - 0.5 * (d / sigma) ** 2 - np.log(np.sqrt(2 * np.pi) * sigma)
              - np.log(surface))
    log_out = np.log(1.0 - pi_in) - np.log(box_volume)
    return 1.0 / (1.0 + np.exp(np.clip(log_out - log_in, -700, 700)))


def eof_cost(params: SuperquadricParams, x: np.ndarray, eof: str) -> float:
    """Unweighted EOF of ``params`` on ``x``."""
    pr = Problem(x=x, eof=eof, r0=params.rotation if params.dim == 3 else np.eye(3))
    return pr.cost(pr.pack(params))


def _consensus(params: SuperquadricParams, x: np.ndarray, tol: float) -> int:
    """Number of points within ``tol`` (radial distance) of the surface."""
    return int(np.count_nonzero(np.abs(radial_distance(params, x)) < tol))


def heavy_tailed(d: np.ndarray) -> bool:
    """True when residuals have more far points than Gaussian noise would explain."""
    mad = 1.4826 * np.median(np.abs(d - np.median(d)))
    scale = max(mad, 1e-4)
    return float(np.mean(np.abs(d) > 6.0 * scale)) > 0.005


def sparse_points(x: np.ndarray, k: int = 8, ratio: float = 2.0,
                  dk: np.ndarray | None = None) -> np.ndarray:
    """Points in sparse neighbourhoods: stray points off a sampled surface, (N,) bool.

    A surface sample's k-th neighbour lies within a distance that scales like the square
    root of k / (surface density); a stray point in the surrounding volume is several times
    farther from its k-th neighbour.  Points farther than ``ratio`` times the median are
    flagged.
    """
    if dk is None:  # else: the k-th neighbour distances (N,), already computed
        dk = cKDTree(x).query(x, k + 1)[0][:, -1]
    return dk > ratio * np.median(dk)


def _probe(x: np.ndarray, starts: list[SuperquadricParams], eof: str,
           rounds: tuple[tuple[int, int], ...] = ((99, 4), (4, 6))
           ) -> tuple[list[tuple[float, SuperquadricParams, SuperquadricParams]], int]:
    """Successive halving of starts with a few Marquardt steps per round, all starts batched.

    ``rounds`` is a sequence of ``(keep, iterations)``: keep the best ``keep`` candidates of
    the previous round and give each ``iterations`` more steps.  Returns the survivors of the
    last round, best first, as ``(cost on x, probed params, the start it came from)``.
    """
    dim = x.shape[1]
    lo, hi = _probe_lo_hi(dim, x)
    nfev = 0
    eye = np.eye(3)
    r0s = np.stack([s.rotation if dim == 3 else eye for s in starts])
    th = np.stack([pack_theta(s, r0) for s, r0 in zip(starts, r0s, strict=True)])
    origin = np.arange(len(starts))
    cost = np.zeros(len(starts))
    xt = np.ascontiguousarray(x.T)
    for keep, iters in rounds:
        th, r0s, origin = th[:keep], r0s[:keep], origin[:keep]
        th, cost, k = lm_starts(x, eof, th, r0s if dim == 3 else None, lo, hi, iters=iters,
                                xt=xt)
        nfev += k * len(th)
        order = _distinct(th, r0s, np.argsort(cost, kind="stable"), dim)
        th, r0s, origin, cost = th[order], r0s[order], origin[order], cost[order]
    ranked = [(float(c), unpack_theta(t, r0), starts[o])
              for c, t, r0, o in zip(cost, th, r0s, origin, strict=True)]
    return ranked, nfev


def _subsample(idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """At most ``TOL.start_points`` of the indices ``idx`` (seeded), for a probe."""
    if len(idx) <= TOL.start_points:
        return idx
    return rng.choice(idx, TOL.start_points, replace=False)


def _distinct(th: np.ndarray, r0s: np.ndarray, order: np.ndarray, dim: int,
              tol: float = 0.02) -> np.ndarray:
    """``order`` without candidates that converged onto an earlier (better) one.

    Several starts often run into the same basin; carrying copies forward wastes the later
    rounds (and, in the escalation, whole EM runs) on one solution while a distinct runner-up
    is dropped.  Two candidates are the same when their log sizes, exponents and centres differ
    by less than ``tol`` and their rotations by less than ``5 tol`` (Frobenius norm of
    ``|R_i^T R_j| - I``: the model is symmetric under axis sign flips).
    """
    from .rotation import exp_so3_batch

    d = dim
    if dim == 3:
        rot = r0s @ exp_so3_batch(th[:, 5:8])[0]
    else:
        c, s_ = np.cos(th[:, 3]), np.sin(th[:, 3])
        rot = np.stack([np.stack([c, -s_], -1), np.stack([s_, c], -1)], -2)
    shape = np.concatenate([th[:, :d + (2 if d == 3 else 1)], th[:, -d:]], axis=1)
    # every pair at once (K is a few dozen at most), then the greedy pass over booleans
    near = np.max(np.abs(shape[:, None, :] - shape[None, :, :]), axis=2) < tol
    rel = np.abs(np.swapaxes(rot, 1, 2)[:, None] @ rot[None, :]) - np.eye(dim)
    same = near & (np.sqrt(np.sum(rel * rel, axis=(2, 3))) < 5 * tol)
    kept: list[int] = []
    for i in order.tolist():
        if not any(same[i, j] for j in kept):
            kept.append(i)
    return np.asarray(kept, dtype=int)


def staged_polish(x: np.ndarray, start: SuperquadricParams | list[SuperquadricParams],
                  eof: str, weights: np.ndarray | None, max_nfev: int,
                  rng: np.random.Generator) -> tuple[SuperquadricParams, int, bool, str]:
    """Converge on seeded subsamples, then polish on all points.

    Given several starts, each first converges on a small subsample (TOL.final_points) and
    only the best there goes on; the survivor converges on TOL.polish_points with the small
    Marquardt loop of :mod:`shapelib.lm`, and the final :func:`polish` on all points starts
    next to their optimum, usually converging in two or three steps.
    """
    dim = x.shape[1]
    nfev = 0
    cands = start if isinstance(start, list) else [start]
    n = len(x)

    def converge(c: SuperquadricParams, m: int, iters: int) -> tuple[float, SuperquadricParams]:
        nonlocal nfev
        idx = rng.choice(n, m, replace=False) if n > m else np.arange(n)
        sw = None if weights is None else np.sqrt(weights[idx])
        prob = Problem(x=x[idx], eof=eof, r0=c.rotation if dim == 3 else np.eye(3), sqrt_w=sw)
        lo, hi = _probe_lo_hi(dim, prob.x)
        th, cost, k = lm_problem(prob, prob.pack(c), lo, hi, iters=iters, rtol=1e-9)
        nfev += k
        return cost, prob.unpack(th)

    cur = cands[0]
    if len(cands) > 1:
        # Among finalists that explain the subsample equally well (cost within
        # CANON.eof_rel of the best), the one of minimum volume goes on (issue #4).
        from .canonical import select_min_volume

        done = [converge(c, TOL.final_points, 15) for c in cands]
        cur = done[select_min_volume([p for _, p in done], [c for c, _ in done])][1]
    if n > 1.5 * TOL.polish_points:
        cur = converge(cur, TOL.polish_points, 40)[1]
    sw = None if weights is None else np.sqrt(weights)
    prob = Problem(x=x, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3), sqrt_w=sw)
    th, k, ok, msg = polish(prob, prob.pack(cur), max_nfev)
    return prob.unpack(th), nfev + k, ok, msg


def local_noise(x: np.ndarray, rng: np.random.Generator, k: int = 12, m: int = 150,
                nb: np.ndarray | None = None) -> float:
    """Robust estimate of the surface noise: distances of points to their neighbours' plane.

    For ``m`` seeded sample points, the RMS distance of the ``k`` nearest neighbours to their
    best-fit plane (line in 2D); the median over the samples.  Curvature adds a little, which
    only makes the estimate conservative.
    """
    if len(x) <= k:  # too few points for a neighbourhood: no evidence of low noise
        return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1)))) if len(x) else 1.0
    idx = np.arange(len(x)) if len(x) <= m else rng.choice(len(x), m, replace=False)
    if nb is None:  # else: the k nearest neighbours (self first) of every point, (N, >= k)
        _, nb_pick = cKDTree(x).query(x[idx], k)
    else:
        nb_pick = nb[idx, :k]
    lam = _plane_variance(x, nb_pick)
    return float(np.sqrt(np.median(np.maximum(lam, 0.0))))


def _plane_variance(x: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """Smallest covariance eigenvalue (M,) of each neighbourhood ``x[nb[i]]``, nb (M, k)."""
    from . import _kernels

    if nb.size and (nb.min() < 0 or nb.max() >= len(x)):  # the kernel does not bounds-check
        raise IndexError(f"neighbour indices must lie in [0, {len(x)}), got "
                         f"{int(nb.min())}..{int(nb.max())}")
    if _kernels.enabled() and x.shape[1] in (2, 3):  # one compiled pass, closed-form roots
        out = np.empty(len(nb))
        _kernels.plane_variance(np.ascontiguousarray(x, dtype=float),
                                np.ascontiguousarray(nb, dtype=np.intp), out)
        return out
    nbr = x[nb]
    nbr = nbr - nbr.mean(axis=1, keepdims=True)
    cov = (nbr.transpose(0, 2, 1) @ nbr) / nbr.shape[1]  # (m, d, d); matmul, not einsum
    return np.linalg.eigvalsh(cov)[:, 0]


def wide_starts(x: np.ndarray) -> list[SuperquadricParams]:
    """The escalation's start set: every pi/4 turn, three exponent levels, partial-view centres.

    Starting every exponent at 1 (an ellipsoid) leaves some basins out of reach of a short
    probe: a square section (e2 ~ 0.2) is often only found from a blunt start, a diamond or a
    pinched profile (~1.7) from a sharp one.
    """
    out = []
    for e0 in TOL.escalate_eps:
        out += moment_starts(x, all_turns=True, eps0=e0)
    return out + partial_starts(x)


def partial_starts(x: np.ndarray) -> list[SuperquadricParams]:
    """Starts for partial views: the centre on the cloud's extreme along each principal axis.

    A surface cut by a plane through its centre has its centroid displaced towards the dome
    and its true centre near the cut, at the cloud's extreme along the cut normal; the semi-
    axis along that normal is then the full extent.  Each of the 6 (axis, side) centres comes
    with the 3 choices of z axis.
    """
    from .moments import principal_frame
    from .rotation import proper

    c, axes, _ = principal_frame(x)
    proj = (x - c) @ axes
    out: list[SuperquadricParams] = []
    d = x.shape[1]
    for k in range(d):
        for side in (proj[:, k].min(), proj[:, k].max()):
            centre = c + side * axes[:, k]
            rel = np.abs((x - centre) @ axes)
            size = np.maximum(np.percentile(rel, TOL.percentile, axis=0), TOL.size_min_rel)
            if d == 2:
                out.append(SuperquadricParams(size=size, eps=[1.0], rotation=axes,
                                              translation=centre))
                continue
            for z in range(3):
                o = [i for i in range(3) if i != z]
                perm = [o[0], o[1], z]
                out.append(SuperquadricParams(size=size[perm], eps=[1.0, 1.0],
                                              rotation=proper(axes[:, perm]),
                                              translation=centre))
    return out


def fit_superquadric_lsq(x: np.ndarray, *, eof: str, seed: int, robust: str | bool,
                         multistart: bool, max_nfev: int,
                         start: SuperquadricParams | None = None,
                         partial_polish: bool = False) -> LsqOutcome:
    """Fit a plain superquadric to normalised points ``x`` (N, d).

    Parameters
    ----------
    x : (N, d) float
        Points with zero mean and unit RMS radius.
    eof : str
        EOF to minimise (see :mod:`shapelib.eof`).
    seed : int
        Seed of the probe subsample.
    robust : {"auto", True, False}
        EM inlier weighting: always, never, or ``"auto"``: when more than 3% of a subsample
        lies in sparse neighbourhoods (strays off the surface, see :func:`sparse_points`),
        or when the plain fit's radial residuals are heavy tailed.
    multistart : bool
        Probe every discrete ambiguity (else the first moment start only).
    max_nfev : int
        Budget of each scipy polish.
    start : SuperquadricParams, optional
        Use this single start instead of the moment starts.
    partial_polish : bool
        In 3D, when the fit is of a partial view (:func:`partial_view`), finish with a polish
        in the orthogonal distance (:mod:`shapelib.orthogonal`): the EOF's own optimum is
        biased on partial views.  The result then no longer minimises ``eof`` exactly.
    """
    rng = np.random.default_rng(seed)
    n = len(x)
    nfev = 0
    w0 = None  # 0/1 density weights of the points in ``dens_i`` when strays are present
    dens_i = rng.choice(n, min(n, TOL.density_points), replace=False)
    # Small clouds: one k-NN query serves both the density filter and the noise estimate.
    wants_knn = robust is not False or (multistart and start is None)
    knn = cKDTree(x).query(x, 12) if n <= TOL.density_points and wants_knn else None
    if robust is not False:
        sparse = sparse_points(x[dens_i], dk=None if knn is None else knn[0][dens_i, 8])
        if robust is True or float(np.mean(sparse)) > TOL.sparse_fraction:
            w0 = np.where(sparse, 0.0, 1.0)
    if start is not None:
        starts = [start]
    else:
        xs = x if w0 is None else x[dens_i[w0 > 0]]
        starts = [s for e0 in TOL.start_eps for s in moment_starts(xs, eps0=e0)]
        if not multistart:
            starts = starts[:1]
    pool = np.arange(n) if w0 is None else dens_i[w0 > 0]
    pick = pool if len(pool) <= TOL.start_points else rng.choice(pool, TOL.start_points,
                                                                 replace=False)
    if len(starts) > 1:
        ranked, k = _probe(x[pick], starts, eof)
        nfev += k
        finalists = [r[1] for r in ranked[:TOL.finalists]]
    else:
        finalists = [starts[0]]
    cur = finalists[0]
    ok, msg = True, "not polished"
    escalated = False
    if w0 is None:
        cur, k, ok, msg = staged_polish(x, finalists, eof, None, max_nfev, rng)
        nfev += k
    if multistart and start is None and w0 is None:
        # A fit much worse than the local noise is a wrong basin: search harder.
        rms = float(np.sqrt(np.mean(radial_distance(cur, x) ** 2)))
        # (the noise estimate, ~1 ms, only when the floor alone does not settle it)
        if rms > TOL.escalate_floor and rms > TOL.escalate_factor * local_noise(
                x, rng, nb=None if knn is None else knn[1]) + TOL.escalate_floor:
            escalated = True
            more = wide_starts(x)
            ranked, k = _probe(x[pick], more, eof, rounds=((99, 10), (6, 15), (3, 15)))
            nfev += k
            new, k, ok2, msg2 = staged_polish(x, [r[1] for r in ranked], eof, None,
                                              max_nfev, rng)
            nfev += k
            if eof_cost(new, x, eof) < eof_cost(cur, x, eof):
                cur, ok, msg = new, ok2, msg2
    weights = np.ones(n)
    robust_iters = 0
    d = radial_distance(cur, x)
    use_robust = w0 is not None or (robust == "auto" and heavy_tailed(d))
    if use_robust:
        plain = None if w0 is not None else (cur, ok, msg)  # the unweighted fit, if made
        # The surface noise, measured on the density subsample's dense points (every one of
        # them: no draw from rng), bounds EM's Gaussian: started in a wrong basin, EM
        # otherwise widens sigma until it explains most strays as surface points.
        near = dens_i if w0 is None else dens_i[w0 > 0]
        s_max = TOL.em_sigma_factor * local_noise(x[near], rng, m=len(near))
        cur, weights, robust_iters, k, ok, msg = _em(x, cur, eof, w0, dens_i, d, rng,
                                                     max_nfev, sigma_max=s_max)
        nfev += k
        if multistart and start is None and len(starts) > 1:
            # Points the density test called strays stay out of the re-ranking and the
            # escalation below, whatever EM made of them: an EM run from a wrong basin can
            # widen its Gaussian until every point is an inlier (seen on one outlier cloud of
            # 20, whose escalation then probed starts on the stray-filled box and found only
            # boxes; with this it found the shape's basin, though not the shape, 10% off,
            # until EM's spread was bounded by the surface noise).
            dens_ok = np.ones(len(dens_i), bool) if w0 is None else w0 > 0
            # The first probe ran on density-filtered points that still hold some strays;
            # rank the starts again on the EM inliers and redo EM if another basin wins.
            inl = dens_i[(weights[dens_i] >= TOL.robust_min_weight) & dens_ok]
            if len(inl) > 4 * len(starts):
                sub = _subsample(inl, rng)
                ranked, k = _probe(x[sub], moment_starts(x[inl]), eof)
                nfev += k
                if ranked[0][0] < 0.9 * eof_cost(cur, x[inl], eof):
                    d = radial_distance(ranked[0][1], x)
                    em_out = _em(x, ranked[0][1], eof,
                                 ((weights[dens_i] >= 0.5) & dens_ok).astype(float),
                              dens_i, d, rng, max_nfev, sigma_max=s_max)
                    nfev += em_out[3]
                    w_in = em_out[1] >= TOL.robust_min_weight
                    if eof_cost(em_out[0], x[w_in], eof) <= eof_cost(cur, x[w_in], eof):
                        cur, weights, ok, msg = em_out[0], em_out[1], em_out[4], em_out[5]
                        robust_iters += em_out[2]
            # Escalation as in the plain path, judged on the inliers.  Candidates are compared
            # by consensus (points within 3 noise of the surface), not by their weighted EOF:
            # a wrong basin's weights adapt to it and can make its own weighted EOF look best.
            inl_all = weights >= TOL.robust_min_weight
            noise = local_noise(x[inl_all], rng)
            rms = float(np.sqrt(np.mean(radial_distance(cur, x[inl_all]) ** 2)))
            if rms > TOL.escalate_factor * noise + TOL.escalate_floor:
                escalated = True
                tol = 3.0 * noise
                base = _consensus(cur, x, tol)
                best: tuple = (base, cur, weights, ok, msg)
                pool = dens_i[(weights[dens_i] >= TOL.robust_min_weight) & dens_ok]
                more = wide_starts(x[pool])
                ranked, k = _probe(x[_subsample(pool, rng)], more, eof,
                                   rounds=((99, 10), (6, 15), (3, 15)))
                nfev += k
                w_sub = ((weights[dens_i] >= TOL.robust_min_weight) & dens_ok).astype(float)
                # candidates run EM on the subsample only; the winner is polished after
                won = None
                for _, cand, _ in ranked:
                    em_out = _em(x, cand, eof, w_sub, dens_i, radial_distance(cand, x), rng,
                                 max_nfev, finish=False, sigma_max=s_max)
                    nfev += em_out[3]
                    score = _consensus(em_out[0], x, tol)
                    if score > best[0]:
                        best = (score, em_out[0], em_out[1], em_out[4], em_out[5])
                        won = em_out
                if won is not None:
                    new, w_new, k, ok_new, msg_new = _em_finish(x, won[0], eof, won[1], max_nfev,
                                                                s_max)
                    nfev += k
                    if _consensus(new, x, tol) >= base:
                        cur, weights, ok, msg = new, w_new, ok_new, msg_new
        # A robust stage that rejects most of the points has explained a part of the shape,
        # not removed strays (measured on real outlines: a heavy residual tail from model
        # misfit switched EM on, and it kept 0-45% of the points).  Keep the unweighted fit
        # then: below TOL.robust_min_inliers when only the residual tail called for EM, below
        # TOL.robust_collapse when the density test (or robust=True) did.
        kept = float(np.mean(weights >= TOL.robust_min_weight))
        floor = TOL.robust_min_inliers if w0 is None else TOL.robust_collapse
        if kept < floor or kept * n < 3 * len(bounds(x.shape[1])[0]):
            if plain is None:
                pc, k, ok_p, msg_p = staged_polish(x, finalists, eof, None, max_nfev, rng)
                nfev += k
                plain = (pc, ok_p, msg_p)
            cur, ok, msg = plain
            msg = (f"{msg}; the robust stage kept only {kept:.0%} of the points, so the "
                   "unweighted fit is reported")
            weights = np.ones(n)
    if partial_polish and x.shape[1] == 3 and partial_view(cur, x, weights):
        cur, k = _orthogonal_polish(x, cur, None if w0 is None and not use_robust else weights)
        nfev += k
        msg = f"{msg}; partial view: refined in the orthogonal distance"
    return LsqOutcome(params=cur, weights=weights, nfev=nfev, success=ok, message=msg,
                      n_starts=len(starts) + (24 if escalated else 0),
                      robust_iters=robust_iters,
                      outlier_fraction=float(np.mean(weights < TOL.robust_min_weight)))


def partial_view(params: SuperquadricParams, x: np.ndarray, weights: np.ndarray) -> bool:
    """True when the fitted centre is far from the inliers' centroid: a partial view.

    The centroid of area-weighted samples of a whole surface is the centre of the shape (it
    is symmetric about it); a view of part of the surface has its centroid displaced towards
    the visible part.  Measured in object coordinates relative to each semi-axis, against
    ``TOL.partial_offset``.
    """
    inl = weights >= TOL.robust_min_weight
    if not inl.any():
        return False
    u = (x[inl].mean(axis=0) - params.translation) @ params.rotation / params.size
    return bool(np.max(np.abs(u)) > TOL.partial_offset)


def _orthogonal_polish(x: np.ndarray, cur: SuperquadricParams, weights: np.ndarray | None
                       ) -> tuple[SuperquadricParams, int]:
    """Final polish of a partial view's fit in the orthogonal distance (ML under Gaussian noise).

    On a partial view the optimum of EOF3 (or any EOF of :mod:`shapelib.eof`) is biased away
    from the true model, not only when the search is wrong (see :mod:`shapelib.orthogonal`).
    """
    from .orthogonal import orthogonal_polish

    lo, hi = _probe_lo_hi(3, x)
    return orthogonal_polish(x, cur, lo, hi, weights=weights)


def _em(x: np.ndarray, cur: SuperquadricParams, eof: str, w0: np.ndarray | None,
        dens_i: np.ndarray, d: np.ndarray, rng: np.random.Generator, max_nfev: int,
        finish: bool = True, sigma_max: float = np.inf
        ) -> tuple[SuperquadricParams, np.ndarray, int, int, bool, str]:
    """EM over the Gaussian + uniform mixture: weights <-> weighted LM, until weights settle.

    The iterations run on the density subsample ``dens_i`` (generalised EM: a few Marquardt
    steps per M-step); the final weights and a polish then use every point
    (:func:`_em_finish`).  With ``finish=False`` the polish is skipped: the weights of every
    point are those of the subsample's model (for ranking candidates before polishing one).
    The Gaussian's spread never exceeds ``sigma_max`` (a multiple of the measured surface
    noise): measured on the benchmark's strays, an EM run from a wrong basin otherwise grew
    it until 88-95% of the points (80% true) were inliers of a shape 10% off.
    """
    dim = x.shape[1]
    span = np.ptp(x, axis=0)
    box = float(np.prod(np.maximum(span, 1e-6)))
    xs = x[dens_i]
    ds = d[dens_i]
    if w0 is not None:
        inl = w0 > 0.5
    else:
        inl = np.abs(ds) < 3 * 1.4826 * np.median(np.abs(ds))
    sigma = max(float(np.sqrt(np.mean(ds[inl] ** 2))) if inl.any() else 1e-2, 1e-4)
    sigma = min(sigma, sigma_max)
    pi_in = float(np.clip(inl.mean(), 0.05, 0.99))
    w_prev = inl.astype(float)
    lo, hi = _probe_lo_hi(dim, xs)
    nfev = 0
    it = 0
    for it in range(1, TOL.robust_iters + 1):
        w = mixture_weights(ds, sigma, pi_in, _surface_area(cur), box)
        sigma = min(max(float(np.sqrt((w @ ds**2) / max(w.sum(), 1e-12))), 1e-4), sigma_max)
        pi_in = float(np.clip(w.mean(), 0.05, 0.999))
        prob = Problem(x=xs, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3),
                       sqrt_w=np.sqrt(w))
        th, _, k = lm_problem(prob, prob.pack(cur), lo, hi, iters=TOL.em_steps, rtol=1e-7)
        nfev += k
        cur = prob.unpack(th)
        ds = radial_distance(cur, xs)
        change = float(np.max(np.abs(w - w_prev)))
        w_prev = w
        if change < TOL.em_tol and it > 1:
            break
    d = radial_distance(cur, x)
    w = mixture_weights(d, sigma, pi_in, _surface_area(cur), box)
    if not finish:
        return cur, w, it, nfev, True, "EM on the density subsample (not polished)"
    cur, w, k, ok, msg = _em_finish(x, cur, eof, w, max_nfev, sigma_max)
    return cur, w, it, nfev + k, ok, msg


def _em_finish(x: np.ndarray, cur: SuperquadricParams, eof: str, w: np.ndarray,
               max_nfev: int, sigma_max: float = np.inf
               ) -> tuple[SuperquadricParams, np.ndarray, int, bool, str]:
    """Weighted polish of an EM result on every point, then its final inlier weights."""
    dim = x.shape[1]
    box = float(np.prod(np.maximum(np.ptp(x, axis=0), 1e-6)))
    prob = Problem(x=x, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3), sqrt_w=np.sqrt(w))
    th, k, ok, msg = polish(prob, prob.pack(cur), max_nfev)
    cur = prob.unpack(th)
    d = radial_distance(cur, x)
    sigma = min(max(float(np.sqrt((w @ d**2) / max(w.sum(), 1e-12))), 1e-4), sigma_max)
    w = mixture_weights(d, sigma, float(np.clip(w.mean(), 0.05, 0.999)), _surface_area(cur), box)
    return cur, w, k, ok, msg
