"""A small batched Levenberg-Marquardt used for cheap multi-start probes.

The final fit always goes through :func:`scipy.optimize.least_squares`; this loop only ranks
starting points on a subsample, where scipy's per-call overhead would dominate.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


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
        try:
            step = np.linalg.solve(jtj + lam * np.diag(diag), -g)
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
