"""A small batched Levenberg-Marquardt used for cheap multi-start probes.

The final fit always goes through :func:`scipy.optimize.least_squares`; this loop only ranks
starting points on a subsample, where scipy's per-call overhead would dominate.
:func:`lm_problem` and :func:`lm_starts` run it on a :class:`~shapelib.eof.Problem` through the
compiled kernels (:mod:`shapelib._kernels`) when they are enabled, else through the numpy
functions :func:`lm_probe` and :func:`lm_probe_batch` below (same steps, same rules).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from . import _kernels

if TYPE_CHECKING:
    from .eof import Problem


def held_at_bounds(theta: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray
                   ) -> np.ndarray:
    """Parameters on a bound whose descent direction ``-g`` leaves the box, (..., n) bool.

    They are held there for the step (the active set of a projected Gauss-Newton method);
    the compiled loop applies the same rule.
    """
    return ((theta <= lower) & (g > 0)) | ((theta >= upper) & (g < 0))


def _hold(a: np.ndarray, g: np.ndarray, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The damped system ``a``, (..., n, n), and ``g`` with held rows/columns set to identity."""
    keep = ~held
    a = a * keep[..., :, None] * keep[..., None, :]
    a = a + np.eye(a.shape[-1]) * held[..., :, None]
    return a, np.where(held, 0.0, g)


def lm_probe(fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], theta0: np.ndarray,
             lower: np.ndarray, upper: np.ndarray, iters: int = 12,
             lam0: float = 1e-3, rtol: float = 1e-6) -> tuple[np.ndarray, float, int]:
    """Run a few damped Gauss-Newton (Marquardt) steps with box projection.

    Parameters
    ----------
    fun : callable
        ``theta (n,) -> (residuals (N,), jacobian (N, n))``.
    theta0 : (n,) float
        Start.
    lower, upper : (n,) float
        Box bounds; steps are clipped into the box.
    iters : int
        Maximum number of accepted or rejected steps.
    rtol : float
        Stop when an accepted step lowers the cost by less than this fraction.

    Returns
    -------
    theta : (n,) float
    cost : float
        ``sum r^2`` at ``theta``.
    nfev : int
        Residual evaluations used.
    """
    theta = np.clip(np.asarray(theta0, float), lower, upper)
    r, j = fun(theta)
    cost = float(r @ r)
    nfev = 1
    lam = lam0
    for _ in range(iters):
        jtj = j.T @ j
        g = j.T @ r
        diag = np.maximum(np.diag(jtj), 1e-12)
        a, gh = _hold(jtj + lam * np.diag(diag), g, held_at_bounds(theta, g, lower, upper))
        try:
            step = np.linalg.solve(a, -gh)
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        cand = np.clip(theta + step, lower, upper)
        r_c, j_c = fun(cand)
        nfev += 1
        c_c = float(r_c @ r_c)
        if np.isfinite(c_c) and c_c < cost:
            rel = (cost - c_c) / max(cost, 1e-300)
            theta, r, j, cost = cand, r_c, j_c, c_c
            lam = max(lam / 10.0, 1e-9)
            if rel < rtol:
                break
        else:
            lam *= 10.0
            if lam > 1e8:
                break
    return theta, cost, nfev


def lm_probe_batch(fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                   thetas0: np.ndarray, lower: np.ndarray, upper: np.ndarray, iters: int = 4,
                   lam0: float = 1e-3) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`lm_probe` for K starts at once (same steps, one damping factor per start).

    Parameters
    ----------
    fun : callable
        ``thetas (K, n) -> (residuals (K, N), jacobians (K, N, n))``.
    thetas0 : (K, n) float

    Returns
    -------
    thetas : (K, n) float
    costs : (K,) float
    nfev : int
        Batched evaluations (each covers all K starts).
    """
    th = np.clip(np.asarray(thetas0, float), lower, upper)
    r, j = fun(th)
    cost = np.einsum("kn,kn->k", r, r)
    lam = np.full(len(th), lam0)
    n = th.shape[1]
    eye = np.eye(n)
    nfev = 1
    for _ in range(iters):
        jt = j.transpose(0, 2, 1)
        jtj = jt @ j
        g = np.einsum("kni,kn->ki", j, r)
        diag = np.maximum(np.einsum("kii->ki", jtj), 1e-12)
        a, gh = _hold(jtj + lam[:, None, None] * diag[:, :, None] * eye, g,
                      held_at_bounds(th, g, lower, upper))
        try:
            step = np.linalg.solve(a, -gh[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.stack([np.linalg.lstsq(a[i], -gh[i], rcond=None)[0] for i in range(len(a))])
        cand = np.clip(th + step, lower, upper)
        r_c, j_c = fun(cand)
        nfev += 1
        c_c = np.einsum("kn,kn->k", r_c, r_c)
        better = np.isfinite(c_c) & (c_c < cost)
        th = np.where(better[:, None], cand, th)
        r = np.where(better[:, None], r_c, r)
        j = np.where(better[:, None, None], j_c, j)
        cost = np.where(better, c_c, cost)
        lam = np.where(better, np.maximum(lam / 10.0, 1e-9), np.minimum(lam * 10.0, 1e8))
    return th, cost, nfev


def lm_problem(prob: Problem, theta0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               iters: int = 12, lam0: float = 1e-3, rtol: float = 1e-6
               ) -> tuple[np.ndarray, float, int]:
    """:func:`lm_probe` on ``prob`` (its points, weights and EOF); same returns."""
    if not _kernels.enabled():
        return lm_probe(prob.evaluate, theta0, lower, upper, iters=iters, lam0=lam0, rtol=rtol)
    th, cost, nfev, _ = _kernels.lm(prob.xt, prob.sw, np.ascontiguousarray(theta0, dtype=float),
                                    prob.r0, prob.code, lower, upper, iters, lam0, rtol, False)
    return th, float(cost), int(nfev)


def lm_starts(x: np.ndarray, eof: str, thetas0: np.ndarray, r0s: np.ndarray | None,
              lower: np.ndarray, upper: np.ndarray, iters: int = 4, lam0: float = 1e-3,
              xt: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`lm_probe_batch` for K starts on unweighted points ``x`` (N, d); same returns.

    ``r0s`` (K, 3, 3) are the starts' reference rotations (3D; None in 2D); ``xt`` optionally
    the points already transposed to (d, N), C-contiguous.
    """
    from .eof import evaluate_batch

    thetas0 = np.ascontiguousarray(thetas0, dtype=float)
    if not _kernels.enabled():
        return lm_probe_batch(partial(evaluate_batch, x, eof, r0s=r0s), thetas0, lower, upper,
                              iters=iters, lam0=lam0)
    if r0s is None:  # a writable copy: a read-only one (broadcast_to of a single start is
        # "contiguous" and passed through) compiled a second kernel signature inside a fit
        r0s = np.tile(np.eye(3), (len(thetas0), 1, 1))
    if xt is None:
        xt = np.ascontiguousarray(np.asarray(x, dtype=float).T)
    th, costs, nfev = _kernels.lm_many(xt, thetas0,
                                       np.ascontiguousarray(r0s, dtype=float),
                                       _kernels.EOF_CODES[eof], lower, upper, iters, lam0)
    return th, costs, int(nfev)
