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

from .defaults import TOL
from .eof import Problem
from .lm import lm_probe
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


def bounds(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds on ``theta`` in the normalised frame (unit RMS radius)."""
    n_eps = 2 if dim == 3 else 1
    n_rot = 3 if dim == 3 else 1
    lo = np.concatenate([np.full(dim, np.log(TOL.size_min_rel)), np.full(n_eps, TOL.eps_min),
                         np.full(n_rot, -np.inf), np.full(dim, -np.inf)])
    hi = np.concatenate([np.full(dim, np.log(1e3)), np.full(n_eps, TOL.eps_max),
                         np.full(n_rot, np.inf), np.full(dim, np.inf)])
    return lo, hi


def _probe_lo_hi(dim: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = bounds(dim)
    return np.where(np.isfinite(lo), lo, -1e6), np.where(np.isfinite(hi), hi, 1e6)


def polish(prob: Problem, theta0: np.ndarray, max_nfev: int) -> tuple[np.ndarray, int, bool, str]:
    """Bounded trust-region LM (scipy ``least_squares``, ``trf``) from ``theta0``."""
    lo, hi = bounds(prob.dim)
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    cache: dict[str, np.ndarray] = {}

    def fun(t: np.ndarray) -> np.ndarray:
        r, j = prob.evaluate(t)
        cache["t"], cache["j"] = t.copy(), j
        return r

    def jac(t: np.ndarray) -> np.ndarray:
        if "t" in cache and np.array_equal(cache["t"], t):
            return cache["j"]
        return prob.jacobian(t)

    sol = least_squares(fun, theta0, jac=jac, bounds=(lo, hi), method="trf",
                        x_scale="jac", ftol=TOL.lm_ftol, xtol=TOL.lm_xtol, gtol=TOL.lm_gtol,
                        max_nfev=max_nfev)
    return sol.x, int(sol.nfev), bool(sol.status > 0), str(sol.message)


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


def heavy_tailed(d: np.ndarray) -> bool:
    """True when residuals have more far points than Gaussian noise would explain."""
    mad = 1.4826 * np.median(np.abs(d - np.median(d)))
    scale = max(mad, 1e-4)
    return float(np.mean(np.abs(d) > 6.0 * scale)) > 0.005


def sparse_points(x: np.ndarray, k: int = 8, ratio: float = 2.0) -> np.ndarray:
    """Points in sparse neighbourhoods: stray points off a sampled surface, (N,) bool.

    A surface sample's k-th neighbour lies within a distance that scales like the square
    root of k / (surface density); a stray point in the surrounding volume is several times
    farther from its k-th neighbour.  Points farther than ``ratio`` times the median are
    flagged.
    """
    dk = cKDTree(x).query(x, k + 1)[0][:, -1]
    return dk > ratio * np.median(dk)


def _probe(x: np.ndarray, starts: list[SuperquadricParams], eof: str, sqrt_w, lo, hi
           ) -> tuple[SuperquadricParams, int]:
    """Rank starts by a few Marquardt steps; refine the best two; return the winner."""
    dim = x.shape[1]
    nfev = 0
    scored = []
    for s in starts:
        pr = Problem(x=x, eof=eof, r0=s.rotation if dim == 3 else np.eye(3), sqrt_w=sqrt_w)
        th, c, k = lm_probe(pr.evaluate, pr.pack(s), lo, hi, iters=4)
        nfev += k
        scored.append((c, pr.unpack(th)))
    scored.sort(key=lambda t: t[0])
    best = None
    for _, s in scored[:2]:
        pr = Problem(x=x, eof=eof, r0=s.rotation if dim == 3 else np.eye(3), sqrt_w=sqrt_w)
        th, c, k = lm_probe(pr.evaluate, pr.pack(s), lo, hi, iters=10)
        nfev += k
        if best is None or c < best[0]:
            best = (c, pr.unpack(th))
    assert best is not None
    return best[1], nfev


def fit_superquadric_lsq(x: np.ndarray, *, eof: str, seed: int, robust: str | bool,
                         multistart: bool, max_nfev: int,
                         start: SuperquadricParams | None = None) -> LsqOutcome:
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
    """
    dim = x.shape[1]
    rng = np.random.default_rng(seed)
    n = len(x)
    nfev = 0
    w0 = None
    if robust is not False:
        sub_i = rng.choice(n, min(n, 500), replace=False)
        trigger = float(np.mean(sparse_points(x[sub_i]))) > 0.03
        if robust is True or trigger:
            w0 = np.where(sparse_points(x), 0.0, 1.0)
    if start is not None:
        starts = [start]
    else:
        starts = moment_starts(x if w0 is None else x[w0 > 0])
        if not multistart:
            starts = starts[:1]
    plo, phi = _probe_lo_hi(dim)
    if len(starts) > 1:
        pool = np.arange(n) if w0 is None else np.flatnonzero(w0 > 0)
        pick = pool if len(pool) <= TOL.start_points else rng.choice(pool, TOL.start_points,
                                                                     replace=False)
        cur, k = _probe(x[pick], starts, eof, None, plo, phi)
        nfev += k
    else:
        cur = starts[0]
    prob = Problem(x=x, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3),
                   sqrt_w=None if w0 is None else np.sqrt(w0))
    th, k, ok, msg = polish(prob, prob.pack(cur), max_nfev)
    nfev += k
    cur = prob.unpack(th)
    weights = np.ones(n) if w0 is None else w0
    robust_iters = 0
    d = radial_distance(cur, x)
    use_robust = w0 is not None or (robust == "auto" and heavy_tailed(d))
    if use_robust:
        span = np.ptp(x, axis=0)
        box = float(np.prod(np.maximum(span, 1e-6)))
        inl = weights > 0.5 if w0 is not None else np.abs(d) < 3 * 1.4826 * np.median(np.abs(d))
        sigma = max(float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else 1e-2, 1e-4)
        pi_in = float(np.clip(inl.mean(), 0.05, 0.99))
        for it in range(TOL.robust_iters):
            robust_iters = it + 1
            w_new = mixture_weights(d, sigma, pi_in, _surface_area(cur), box)
            sigma = max(float(np.sqrt((w_new @ d**2) / max(w_new.sum(), 1e-12))), 1e-4)
            pi_in = float(np.clip(w_new.mean(), 0.05, 0.999))
            prob = Problem(x=x, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3),
                           sqrt_w=np.sqrt(w_new))
            th, k, ok, msg = polish(prob, prob.pack(cur), max(20, max_nfev // 4))
            nfev += k
            new = prob.unpack(th)
            d = radial_distance(new, x)
            change = float(np.max(np.abs(w_new - weights)))
            weights = w_new
            cur = new
            if change < 0.02 and it > 0:
                break
        weights = mixture_weights(d, sigma, pi_in, _surface_area(cur), box)
    return LsqOutcome(params=cur, weights=weights, nfev=nfev, success=ok, message=msg,
                      n_starts=len(starts), robust_iters=robust_iters,
                      outlier_fraction=float(np.mean(weights < TOL.robust_min_weight)))
