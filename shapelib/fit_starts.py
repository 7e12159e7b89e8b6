"""Starting models of the plain fit and the probe that ranks them.

:func:`~shapelib.moments.moment_starts` gives one start per discrete ambiguity of the moment
estimate; :func:`wide_starts` adds every pi/4 turn, three exponent levels and the partial-view
centres for the escalation.  :func:`probe` runs a few batched Marquardt steps per start on a
seeded subsample and keeps the best distinct ones (successive halving).
"""

from __future__ import annotations

import numpy as np

from .defaults import TOL
from .eof import pack_theta, unpack_theta
from .lm import lm_starts
from .moments import moment_starts
from .params import SuperquadricParams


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


def probe_bounds(dim: int, x: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bounds` with the unbounded entries at +-1e6 (the compiled loop needs finite ones)."""
    return finite(*bounds(dim, x))


def finite(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds with infinite entries replaced by +-1e6."""
    return np.where(np.isfinite(lo), lo, -1e6), np.where(np.isfinite(hi), hi, 1e6)


def probe(x: np.ndarray, starts: list[SuperquadricParams], eof: str,
           rounds: tuple[tuple[int, int], ...] = TOL.probe_rounds
           ) -> tuple[list[tuple[float, SuperquadricParams, SuperquadricParams]], int]:
    """Successive halving of starts with a few Marquardt steps per round, all starts batched.

    ``rounds`` is a sequence of ``(keep, iterations)``: keep the best ``keep`` candidates of
    the previous round and give each ``iterations`` more steps.  Returns the survivors of the
    last round, best first, as ``(cost on x, probed params, the start it came from)``.
    """
    dim = x.shape[1]
    lo, hi = probe_bounds(dim, x)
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
        order = distinct(th, r0s, np.argsort(cost, kind="stable"), dim)
        th, r0s, origin, cost = th[order], r0s[order], origin[order], cost[order]
    ranked = [(float(c), unpack_theta(t, r0), starts[o])
              for c, t, r0, o in zip(cost, th, r0s, origin, strict=True)]
    return ranked, nfev


def subsample(idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """At most ``TOL.start_points`` of the indices ``idx`` (seeded), for a probe."""
    if len(idx) <= TOL.start_points:
        return idx
    return rng.choice(idx, TOL.start_points, replace=False)


def distinct(th: np.ndarray, r0s: np.ndarray, order: np.ndarray, dim: int,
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
    # every pair's shape at once (K is a few dozen at most), the rotations of the pairs whose
    # shapes are near only, then the greedy pass over each candidate's set of twins
    ii, jj = np.nonzero(np.max(np.abs(shape[:, None, :] - shape[None, :, :]), axis=2) < tol)
    rel = np.abs(np.swapaxes(rot[ii], 1, 2) @ rot[jj]) - np.eye(dim)
    same = np.sqrt(np.sum(rel * rel, axis=(1, 2))) < 5 * tol
    twins: dict[int, set[int]] = {}
    for i, j in zip(ii[same].tolist(), jj[same].tolist(), strict=True):
        twins.setdefault(i, set()).add(j)
    kept: list[int] = []
    for i in order.tolist():
        if not twins.get(i, set()).intersection(kept):
            kept.append(i)
    return np.asarray(kept, dtype=int)


def wide_starts(x: np.ndarray) -> list[SuperquadricParams]:
    """The escalation's start set: every pi/4 turn, three exponent levels, partial-view centres.

    Starting every exponent at 1 (an ellipsoid) leaves some basins out of reach of a short
    probe: a square section (e2 ~ 0.2) is often only found from a blunt start, a diamond or a
    pinched profile (~1.7) from a sharp one.
    """
    frames = moment_starts(x, all_turns=True)  # the exponent levels share sizes and poses
    out = [s.replace(eps=np.full_like(s.eps, e0)) for e0 in TOL.escalate_eps for s in frames]
    return out + partial_starts(x)


def partial_starts(x: np.ndarray) -> list[SuperquadricParams]:
    """Starts for partial views: the centre on the cloud's extreme along each principal axis.

    A surface cut by a plane through its centre has its centroid displaced towards the dome
    and its true centre near the cut, at the cloud's extreme along the cut normal; the semi-
    axis along that normal is then the full extent.  Each of the 6 (axis, side) centres comes
    with the 3 choices of z axis.
    """
    from .moments import principal_frame
    from .rotation import proper_batch

    c, axes, _ = principal_frame(x)
    proj = (x - c) @ axes
    out: list[SuperquadricParams] = []
    d = x.shape[1]
    centres = [c + side * axes[:, k] for k in range(d)
               for side in (proj[:, k].min(), proj[:, k].max())]
    # every centre's |projections| at once (one percentile call, the same values)
    rel = np.abs(np.stack([(x - centre) @ axes for centre in centres]))
    sizes = np.maximum(np.percentile(rel, TOL.percentile, axis=1), TOL.size_min_rel)
    perms = [[o[0], o[1], z] for z in range(3) for o in [[i for i in range(3) if i != z]]]
    frames = list(proper_batch(np.stack([axes[:, perm] for perm in perms]))) if d == 3 else []
    for centre, size in zip(centres, sizes, strict=True):
        if d == 2:
            out.append(SuperquadricParams(size=size, eps=[1.0], rotation=axes,
                                          translation=centre))
            continue
        for perm, frame in zip(perms, frames, strict=True):
            out.append(SuperquadricParams(size=size[perm], eps=[1.0, 1.0], rotation=frame,
                                          translation=centre))
    return out



__all__ = ["bounds", "partial_starts", "probe", "probe_bounds", "subsample", "wide_starts"]
