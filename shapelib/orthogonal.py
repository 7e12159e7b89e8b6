"""Orthogonal (Euclidean point-to-surface) distances of a superellipsoid, for a final polish.

Under isotropic Gaussian noise the maximum-likelihood fit minimises the squared orthogonal
distances of the points to the surface.  The EOFs of :mod:`shapelib.eof` are cheaper stand-ins
that share the optimum of this fit when the cloud covers the whole surface, but not on a
partial view: measured on the benchmark's half-cut views with 1% noise, LM on EOF3 started at
the true model converged 1-3% (of the largest semi-axis) away from it on 5 shapes of 20; in
the orthogonal distance every one of the 20 stays within 0.7%.

The foot point of each point ``p`` (object frame, first octant by symmetry) starts at the
radial projection ``p F(p)^(-e1/2)``; then one step to the projection of ``p`` on the tangent
plane there and one Newton step back onto the surface along the gradient of ``log F``.
Six such rounds, or two Newton steps each, changed no benchmark fit by more than 0.05% of its
size (the median foot point is within 1e-4 of the size of the true one, measured against a
dense sampling; the worst, on the edges of box-like shapes, 1e-2).  The residual is the
signed distance ``(p - q) . n`` from the foot ``q`` along the unit normal ``n`` (positive
outside).  At the exact foot point the distance's derivative with respect to any parameter
is that of ``log F`` at the (fixed) foot divided by ``|grad log F|`` there (the foot point's
own motion is along the surface, orthogonal to ``p - q``), which gives the Jacobian.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from .eof import Problem
from .params import SuperquadricParams
from .superquadric import log_implicit

#: Tangent-plane rounds (each followed by ``_NEWTON`` Newton steps) of the foot-point iteration.
FOOT_ROUNDS = 1
_NEWTON = 1


def foot_points(p: np.ndarray, size: np.ndarray, eps: np.ndarray,
                rounds: int = FOOT_ROUNDS) -> np.ndarray:
    """Nearest surface points (N, 3) of object-frame points ``p`` (N, 3); see the module."""
    s = np.where(p < 0, -1.0, 1.0)
    pa = np.abs(p)
    lf = log_implicit(pa, size, eps, derivatives=False).lf
    q = np.maximum(pa * np.exp(-0.5 * eps[0] * lf)[:, None], 1e-12)
    for _ in range(rounds):
        g = log_implicit(q, size, eps).d_p
        dq = pa - q
        q = np.maximum(q + dq - (np.sum(dq * g, 1) / np.sum(g * g, 1))[:, None] * g, 1e-12)
        for _ in range(_NEWTON):
            li = log_implicit(q, size, eps)
            g = li.d_p
            q = np.maximum(q - (li.lf / np.sum(g * g, 1))[:, None] * g, 1e-12)
    return q * s


def evaluate_numpy(x: np.ndarray, theta: np.ndarray, r0: np.ndarray,
                   sqrt_w: np.ndarray | None = None, jacobian: bool = True,
                   rounds: int = FOOT_ROUNDS) -> tuple[np.ndarray, np.ndarray]:
    """Signed orthogonal distances (N,) of world points ``x`` (N, 3) and their Jacobian (N, 11).

    ``theta`` is laid out as in :mod:`shapelib.eof` (rotation ``r0 @ exp(v)``); the numpy
    reference of :func:`evaluate`.
    """
    prob = Problem(x=x, eof="eof2", r0=r0)
    theta = np.asarray(theta, dtype=float)
    size, eps, rot, t = np.exp(theta[:3]), theta[3:5], prob.rotation(theta), theta[-3:]
    p = (prob.x - t) @ rot
    q = foot_points(p, size, eps, rounds)
    li = log_implicit(q, size, eps)
    gn = np.linalg.norm(li.d_p, axis=1)
    r = np.sum((p - q) * li.d_p, axis=1) / gn
    jac = np.empty((0, 11))
    if jacobian:
        jac = prob._dlf(theta, q, li, rot, q) / gn[:, None]
    if sqrt_w is not None:
        r = r * sqrt_w
        if jacobian:
            jac = jac * sqrt_w[:, None]
    return r, jac


def evaluate(x: np.ndarray, theta: np.ndarray, r0: np.ndarray,
             sqrt_w: np.ndarray | None = None, jacobian: bool = True,
             xt: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`evaluate_numpy` through the compiled kernel when it is enabled."""
    if not _kernels.enabled():
        return evaluate_numpy(x, theta, r0, sqrt_w, jacobian)
    if xt is None:
        xt = np.ascontiguousarray(np.asarray(x, dtype=float).T)
    r = np.empty(xt.shape[1])
    jac_t = np.empty((11, xt.shape[1]))
    sw = np.empty(0) if sqrt_w is None else np.ascontiguousarray(sqrt_w, dtype=float)
    _kernels.orthogonal3(xt, sw, np.ascontiguousarray(theta, dtype=float),
                         np.array(r0, dtype=float, order="C"), jacobian, r, jac_t)
    return r, (jac_t.T if jacobian else np.empty((0, 11)))


def orthogonal_distance(params: SuperquadricParams, x: np.ndarray) -> np.ndarray:
    """Signed orthogonal distances (N,) of world points ``x`` (N, 3) to a superellipsoid."""
    from .eof import pack_theta

    return evaluate(np.asarray(x, float), pack_theta(params, params.rotation), params.rotation,
                    jacobian=False)[0]


def orthogonal_polish(x: np.ndarray, params: SuperquadricParams, lower: np.ndarray,
                      upper: np.ndarray, weights: np.ndarray | None = None, iters: int = 30,
                      rtol: float = 1e-7,
                      centre_prior: tuple[np.ndarray, float, float] | None = None
                      ) -> tuple[SuperquadricParams, int]:
    """Marquardt steps on the (weighted) squared orthogonal distances from ``params``.

    Stops when a step, accepted or not, changes the cost by less than ``rtol`` of it: the
    start (an EOF optimum) is already close, and near the optimum the one-round foot points
    leave the cost rounding-level rough, so a loop that only stops on accepted steps spent
    a dozen rejected ones raising the damping (measured: 26 evaluations instead of 6).
    Steps are clipped into ``[lower, upper]``.  ``centre_prior`` ``(u, h, s)``: a unit vector
    (3,), a value and a standard error, a Gaussian prior ``u . t ~ N(h, s^2)`` on the centre
    ``t`` (see :mod:`shapelib.rim`).  With the start's RMS distance ``sigma`` as the noise it
    adds the residual ``(sigma / s) (u . t - h)``: the MAP fit.  Returns the refined model
    and the number of evaluations.
    """
    from .eof import pack_theta, unpack_theta

    r0 = params.rotation
    x = np.ascontiguousarray(x, dtype=float)
    xt = np.ascontiguousarray(x.T)
    sw = None if weights is None else np.sqrt(weights)
    theta = np.clip(pack_theta(params, r0), lower + 1e-9, upper - 1e-9)

    r, j = evaluate(x, theta, r0, sw, xt=xt)
    if centre_prior is not None:  # noise: the start's RMS distance (an EOF optimum's misfit)
        u, h, se = np.asarray(centre_prior[0], float), centre_prior[1], centre_prior[2]
        w = float(np.sqrt(np.mean(r * r))) / se
        row = np.zeros((1, 11))
        row[0, -3:] = w * u

    def full(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, j = evaluate(x, th, r0, sw, xt=xt)
        if centre_prior is None:
            return r, j
        return np.append(r, w * (float(u @ th[-3:]) - h)), np.vstack([j, row])

    r, j = full(theta)
    cost = float(r @ r)
    nfev = 1
    lam = 1e-3
    for _ in range(iters):
        jtj = j.T @ j
        diag = np.maximum(np.diag(jtj), 1e-12)
        try:
            step = np.linalg.solve(jtj + lam * np.diag(diag), -(j.T @ r))
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        cand = np.clip(theta + step, lower, upper)
        r_c, j_c = full(cand)
        nfev += 1
        c_c = float(r_c @ r_c)
        settled = abs(cost - c_c) < rtol * cost
        if np.isfinite(c_c) and c_c < cost:
            theta, r, j, cost = cand, r_c, j_c, c_c
            lam = max(lam / 10.0, 1e-9)
        else:
            lam *= 10.0
        if settled or lam > 1e8:
            break
    return unpack_theta(theta, r0), nfev


__all__ = ["evaluate", "evaluate_numpy", "foot_points", "orthogonal_distance",
           "orthogonal_polish"]
