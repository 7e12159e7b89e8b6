"""Robust stage of the plain fit: EM over a Gaussian (surface) + uniform (box) mixture.

Each point gets an inlier probability from its radial residual; the LM is re-solved with
residuals scaled by ``sqrt(w_i)`` until the weights settle (after EMS, Liu et al. 2022, but on
the chosen EOF rather than a probabilistic surface model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .defaults import TOL
from .eof import Problem
from .fit_starts import probe_bounds
from .lm import lm_problem
from .params import SuperquadricParams
from .superquadric import radial_distance


@dataclass(frozen=True)
class EMOutcome:
    """Result of :func:`em` or :func:`em_finish` (normalised frame)."""

    params: SuperquadricParams
    weights: np.ndarray
    iters: int
    nfev: int
    success: bool
    message: str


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


def em(x: np.ndarray, cur: SuperquadricParams, eof: str, w0: np.ndarray | None,
       dens_i: np.ndarray, max_nfev: int, finish: bool = True, sigma_max: float = np.inf
       ) -> EMOutcome:
    """EM over the Gaussian + uniform mixture: weights <-> weighted LM, until weights settle.

    The iterations run on the density subsample ``dens_i`` (generalised EM: a few Marquardt
    steps per M-step); the final weights and a polish then use every point
    (:func:`em_finish`); ``w0`` are 0/1 density weights of the points ``dens_i`` (or None).
    With ``finish=False`` the polish is skipped: the weights of every
    point are those of the subsample's model (for ranking candidates before polishing one).
    The Gaussian's spread never exceeds ``sigma_max`` (a multiple of the measured surface
    noise; see ``TOL.em_sigma_factor``).
    """
    dim = x.shape[1]
    span = np.ptp(x, axis=0)
    box = float(np.prod(np.maximum(span, 1e-6)))
    xs = x[dens_i]
    ds = radial_distance(cur, xs)
    if w0 is not None:
        inl = w0 > 0.5
    else:
        inl = np.abs(ds) < 3 * 1.4826 * np.median(np.abs(ds))
    sigma = max(float(np.sqrt(np.mean(ds[inl] ** 2))) if inl.any() else 1e-2, 1e-4)
    sigma = min(sigma, sigma_max)
    pi_in = float(np.clip(inl.mean(), *TOL.em_prior_range))
    w_prev = inl.astype(float)
    lo, hi = probe_bounds(dim, xs)
    nfev = 0
    it = 0
    for it in range(1, TOL.robust_iters + 1):
        w = mixture_weights(ds, sigma, pi_in, _surface_area(cur), box)
        sigma = min(max(float(np.sqrt((w @ ds**2) / max(w.sum(), 1e-12))), 1e-4), sigma_max)
        pi_in = float(np.clip(w.mean(), *TOL.em_prior_range))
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
        return EMOutcome(cur, w, it, nfev, True, "EM on the density subsample (not polished)")
    out = em_finish(x, cur, eof, w, max_nfev, sigma_max)
    return EMOutcome(out.params, out.weights, it, nfev + out.nfev, out.success, out.message)


def em_finish(x: np.ndarray, cur: SuperquadricParams, eof: str, w: np.ndarray,
              max_nfev: int, sigma_max: float = np.inf) -> EMOutcome:
    """Weighted polish of an EM result on every point, then its final inlier weights."""
    dim = x.shape[1]
    box = float(np.prod(np.maximum(np.ptp(x, axis=0), 1e-6)))
    prob = Problem(x=x, eof=eof, r0=cur.rotation if dim == 3 else np.eye(3), sqrt_w=np.sqrt(w))
    from .fit_lsq import polish

    th, k, ok, msg = polish(prob, prob.pack(cur), max_nfev)
    cur = prob.unpack(th)
    d = radial_distance(cur, x)
    sigma = min(max(float(np.sqrt((w @ d**2) / max(w.sum(), 1e-12))), 1e-4), sigma_max)
    pi_in = float(np.clip(w.mean(), *TOL.em_prior_range))
    w = mixture_weights(d, sigma, pi_in, _surface_area(cur), box)
    return EMOutcome(cur, w, 0, k, ok, msg)



__all__ = ["EMOutcome", "em", "em_finish", "mixture_weights"]
