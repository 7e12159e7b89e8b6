"""Orthogonal (geometric) distance from points to an extended superellipse, with derivatives.

The algebraic EOFs of :mod:`shapelib.eof` and the radial distance all measure along the ray
through the model's centre.  On outlines that are far from a superellipse (bottles, fish,
mandibles) the ray meets the curve at a grazing angle near the ends and in concavities, so they
overstate the error there and the fit trades a good match in one place for a poor one elsewhere.
What a user sees, and what the 2D benchmark measures, is the distance to the nearest curve
point.  This module computes that distance and its exact derivatives, for the ``"orthogonal"``
EOF of the 2D extended fit.

The curve in the object frame, at the polar angle ``t`` of the scaled point ``u = p / a`` (see
:mod:`shapelib.extended`)::

    q(t) = (cos t, sin t),  e = f(t)   (the exponent spline)
    L(t) = log(|cos t|^(2/e) + |sin t|^(2/e)),   G(t) = exp(-e L / 2)
    s(t) = a * q(t) * G(t)

For a data point ``p`` the foot ``t*`` minimises ``|p - s(t)|``: the nearest vertex of a dense
sampling, then safeguarded Newton steps on ``t`` (:func:`foot_angles`).  The residual is the
signed distance ``r = +-|p - s(t*)|``, positive where ``p - s(t*)`` points along the outward
normal, and ``n = (p - s(t*)) / r`` is the normal at the foot.  Because ``p - s(t*)`` is
normal to the curve at the foot, the movement of the foot drops out of the first derivative
(the envelope theorem), so ``dr/dtheta = -n . ds/dtheta`` at fixed ``t`` for the shape
parameters and ``n . dp/dtheta`` for the pose: the Jacobian is exact at converged feet, and it is
tested against finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._kernels.contour import _DT, FOOT_TOL
from .defaults import TOL
from .extended import EPS_FLOOR
from .spline import longitude_spline, positive

#: Curve vertices of the foot search (equally spaced in the scaled polar angle).  With the
#: Newton refinement the feet are exact to rounding; the grid only has to put the start in the
#: right basin of the nearest curve point.  Measured on the quick benchmark's 21 Momocs
#: outlines: 256 gives the contour errors of 512 at p = 1, 2, 10 (0.0607 instead of 0.0608 at
#: p = 6; the feet of the fitted models differ by at most 6e-8 of the RMS radius) at a tenth
#: less time per evaluation; 128 moves feet by up to 2e-7.
FOOT_GRID = 256

#: Most steps refining each foot from its grid vertex (see :func:`foot_angles`): Newton
#: converges in 3-5, the bisection next to an axis point of unbounded curvature in about 35
#: (from one grid spacing to :data:`FOOT_TOL`).
FOOT_STEPS = 48


@dataclass(frozen=True)
class CurvePoints:
    """Curve points of a 2D extended model at scaled polar angles, and their derivatives.

    Attributes
    ----------
    s : (N, 2) float
        Object-frame curve points ``s(t)``.
    ds_dt : (N, 2) float
        Tangents ``ds/dt``.
    dlng_de : (N,) float
        ``d log G / d e`` (the control derivative is ``s * dlng_de * de_dc``).
    de_dc : (N, p) float or empty
        ``d e / d c`` at each angle (empty unless asked for).
    """

    s: np.ndarray
    ds_dt: np.ndarray
    dlng_de: np.ndarray
    de_dc: np.ndarray


def curve_points(size: np.ndarray, controls: np.ndarray, t: np.ndarray,
                 control_derivatives: bool = False) -> CurvePoints:
    """Object-frame points of the extended superellipse at scaled polar angles ``t`` (N,).

    Parameters
    ----------
    size : (2,) float
        Semi-axes.
    controls : (p,) float
        Control values of ``f(theta)``.
    t : (N,) float
        Polar angles (radians) of the scaled point ``p / a``.
    control_derivatives : bool
        Also return the spline basis ``de/dc``.
    """
    t = np.asarray(t, float).ravel()
    c = np.asarray(controls, float)
    spl = longitude_spline(len(c))
    raw, raw_t = spl.values(c, t)
    e, de_ds = positive(raw, EPS_FLOOR)
    e_t = de_ds * raw_t
    cos, sin = np.cos(t), np.sin(t)
    ac = np.maximum(np.abs(cos), TOL.tiny)
    as_ = np.maximum(np.abs(sin), TOL.tiny)
    lc, ls = np.log(ac), np.log(as_)
    a_ = 2.0 * lc / e
    b_ = 2.0 * ls / e
    lg = np.logaddexp(a_, b_)
    sx = np.exp(a_ - lg)
    sy = 1.0 - sx
    # d log G / d e at fixed t; d L / d e = -(sx A + sy B) / e
    dlng_de = 0.5 * (sx * a_ + sy * b_ - lg)
    # sx tan t and sy cot t without dividing by a vanishing cosine or sine (2 / e > 1)
    # (copysign, not sign: a sine of exactly 0 counts as +TINY, as in the compiled kernel)
    sx_tan = np.exp(a_ - lg - lc) * np.copysign(1.0, cos) * sin
    sy_cot = np.exp(b_ - lg - ls) * np.copysign(1.0, sin) * cos
    dlng_dt = sx_tan - sy_cot + dlng_de * e_t
    g = np.exp(-0.5 * e * lg)
    q = np.stack([cos, sin], axis=1)
    dq = np.stack([-sin, cos], axis=1)
    s = size * q * g[:, None]
    ds_dt = size * (dq + q * dlng_dt[:, None]) * g[:, None]
    if control_derivatives:
        b, _ = spl.basis(t, derivative=False)
        de_dc = de_ds[:, None] * b
    else:
        de_dc = np.empty((0, len(c)))
    return CurvePoints(s=s, ds_dt=ds_dt, dlng_de=dlng_de, de_dc=de_dc)


@lru_cache(maxsize=8)
def grid_table(grid: int) -> np.ndarray:
    """``cos``, ``sin`` and their logs (clamped at ``TOL.tiny``) at the foot search's grid
    angles ``-pi + 2 pi k / grid``, (4, grid) float, read-only: the part of the curve
    vertices that does not depend on the model, so the compiled search need not redo it."""
    tg = np.linspace(-np.pi, np.pi, int(grid), endpoint=False)
    cos, sin = np.cos(tg), np.sin(tg)
    out = np.ascontiguousarray(np.stack([cos, sin, np.log(np.maximum(np.abs(cos), TOL.tiny)),
                                         np.log(np.maximum(np.abs(sin), TOL.tiny))]))
    out.setflags(write=False)
    return out


def foot_angles(size: np.ndarray, controls: np.ndarray, p: np.ndarray,
                grid: int = FOOT_GRID, steps: int = FOOT_STEPS) -> np.ndarray:
    """Scaled polar angles (N,) of the curve points nearest to object-frame points ``p``.

    The nearest of ``grid`` curve vertices, then at most ``steps`` safeguarded Newton steps on
    ``g(t) = (s(t) - p) . s'(t)``, the half-derivative of ``|p - s(t)|^2``, until a step is at
    most :data:`FOOT_TOL` long.  The nearest vertex brackets a local minimum within one grid
    spacing on either side; each step moves the bracket's end that the sign of ``g``
    excludes (``g >= 0``: the minimum lies below ``t``), and a step is a bisection unless
    Newton's stays in the bracket, halves the previous step and comes from where the distance
    is convex (``g' > 0``; elsewhere Newton heads for a maximum).  Plain Newton steps are not
    enough: where the exponent exceeds 1 at an axis angle (0, +-pi/2, +-pi) the curvature is
    unbounded, ``g`` has an infinite slope at the axis and Newton overshoots it further each
    step (seed 148 of the kernel test: feet 2e-6 off after 3 steps, the projected residual
    then 1e-4 off); and for a point inside, next to such an axis point, the axis vertex is a
    maximum of the distance with minima on either side within one grid spacing.
    """
    from scipy.spatial import cKDTree

    tg = np.linspace(-np.pi, np.pi, int(grid), endpoint=False)
    verts = curve_points(size, controls, tg).s
    _, k = cKDTree(verts).query(p)
    t0 = tg[k]
    h = 2.0 * np.pi / grid
    t, den0, up0 = _refine(size, controls, p, t0, t0 - h, t0 + h, steps)
    # a concave start (the vertex next to a maximum of the distance): a minimum may lie on
    # either side, so the other side is searched too and the nearer foot wins
    both = np.flatnonzero(~(den0 > 0.0))
    if both.size:
        lo = np.where(up0[both], t0[both], t0[both] - h)
        hi = np.where(up0[both], t0[both] + h, t0[both])
        q = p[both]
        t2 = _refine(size, controls, q, 0.5 * (lo + hi), lo, hi, steps)[0]
        d1 = np.sum((curve_points(size, controls, t[both]).s - q) ** 2, axis=1)
        d2 = np.sum((curve_points(size, controls, t2).s - q) ** 2, axis=1)
        t[both] = np.where(d2 < d1, t2, t[both])
    return t


def _refine(size: np.ndarray, controls: np.ndarray, p: np.ndarray, t: np.ndarray,
            lo: np.ndarray, hi: np.ndarray, steps: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The safeguarded Newton steps of :func:`foot_angles` from angles ``t`` (N,) in brackets
    ``[lo, hi]``: the feet (N,), and ``g'`` and ``g >= 0`` at the starts (N,)."""
    t, lo, hi = t.copy(), lo.copy(), hi.copy()
    last = 2.0 * (hi - lo)  # no bound on the first step (the bracket is one)
    den0 = np.zeros(len(t))
    up0 = np.zeros(len(t), dtype=bool)
    live = np.arange(len(t))
    for it in range(int(steps)):
        if live.size == 0:
            break
        # Newton on g with s'' by a forward difference (one call for the two angle sets; its
        # O(dt) error only slows the convergence from quadratic by a 1e-5 linear term)
        tl, n = t[live], live.size
        cp = curve_points(size, controls, np.concatenate([tl, tl + _DT]))
        s, ds = cp.s[:n], cp.ds_dt[:n]
        s2 = (cp.ds_dt[n:] - ds) / _DT
        d = s - p[live]
        num = np.sum(d * ds, axis=1)
        den = np.sum(ds**2, axis=1) + np.sum(d * s2, axis=1)
        up = num >= 0.0
        if it == 0:
            den0, up0 = den, up
        hi[live] = np.where(up, tl, hi[live])
        lo[live] = np.where(up, lo[live], tl)
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = tl - num / den
        newton = ((den > 0.0) & (lo[live] <= tn) & (tn <= hi[live])
                  & (np.abs(tn - tl) <= 0.5 * last[live]))
        tn = np.where(newton, tn, 0.5 * (lo[live] + hi[live]))
        last[live] = np.abs(tn - tl)
        t[live] = tn
        live = live[last[live] > FOOT_TOL]
    return t, den0, up0


@dataclass(frozen=True)
class OrthogonalResiduals:
    """Signed orthogonal distances and what their derivatives need.

    Attributes
    ----------
    r : (N,) float
        ``n . (p - s)``: positive outside, object-frame units.
    normal : (N, 2) float
        Unit outward normals at the feet (``dr / dp``).
    d_lnsize : (N, 2) float
        ``dr / d log a``.
    d_c : (N, p) float
        ``dr / d c`` (empty unless asked for).
    t : (N,) float
        Foot angles.
    """

    r: np.ndarray
    normal: np.ndarray
    d_lnsize: np.ndarray
    d_c: np.ndarray
    t: np.ndarray


def orthogonal_residuals(p: np.ndarray, size: np.ndarray, controls: np.ndarray,
                         derivatives: bool = True) -> OrthogonalResiduals:
    """Signed orthogonal distances (N,) of object-frame points ``p`` (N, 2) to the curve."""
    p = np.asarray(p, float)
    t = foot_angles(size, controls, p)
    cp = curve_points(size, controls, t, control_derivatives=derivatives)
    tan = cp.ds_dt
    # outward normal of a counter-clockwise curve: the tangent turned clockwise
    nrm = np.stack([tan[:, 1], -tan[:, 0]], axis=1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    # the residual is the signed distance |p - s| and its direction is the normal: at a
    # converged foot the two agree, but next to an axis point of unbounded curvature the
    # computed tangent turns like |t - axis|^(2/e - 1), so that a foot exact to rounding can
    # still give a normal some degrees off (and n . (p - s) an error of its square)
    w = p - cp.s
    dw = np.linalg.norm(w, axis=1)
    sg = np.where(np.sum(nrm * w, axis=1) >= 0.0, 1.0, -1.0)
    nrm = np.where((dw > 0.0)[:, None], sg[:, None] * w / np.where(dw > 0.0, dw, 1.0)[:, None],
                   nrm)
    r = sg * dw
    if not derivatives:
        z = np.empty((0, 2))
        return OrthogonalResiduals(r, nrm, z, np.empty((0, len(controls))), t)
    d_lnsize = -nrm * cp.s
    ns = np.sum(nrm * cp.s, axis=1)
    d_c = -(ns * cp.dlng_de)[:, None] * cp.de_dc
    return OrthogonalResiduals(r, nrm, d_lnsize, d_c, t)


__all__ = ["FOOT_GRID", "FOOT_STEPS", "CurvePoints", "OrthogonalResiduals", "curve_points",
           "foot_angles", "grid_table", "orthogonal_residuals"]
