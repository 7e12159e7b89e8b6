"""The least-squares problem of an extended model on fixed data, and its bounded polish.

:class:`ExtendedProblem` evaluates the residuals and the analytic Jacobian (through the
exponent splines) of every EOF of :mod:`shapelib.eof` and, in 2D, of ``"orthogonal"``: the
signed distance to the nearest curve point (:mod:`shapelib.contour`).  With the compiled
kernels (:mod:`shapelib._kernels`) both come from one pass over the points and
:func:`polish_ext` runs the compiled Marquardt loop of the plain fit; without them, the numpy
reference :meth:`ExtendedProblem.evaluate_numpy` and :func:`scipy.optimize.least_squares`.

Parameter vector ``theta``, 3D: ``[ln a (3), c_eta (p), c_omega (p), v (3), t (3)]`` (rotation
``R0 exp(v)``); 2D: ``[ln a (2), c (p), phi, t (2)]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.optimize import least_squares

from . import _kernels
from .contour import FOOT_GRID, FOOT_STEPS, grid_table, orthogonal_residuals
from .defaults import EXT, TOL
from .eof import EOF_NAMES, KernelArrays, check_eof, eof3_scale
from .errors import InvalidParameterError
from .extended import EPS_FLOOR, ExtendedParams, log_implicit_ext
from .rotation import angle2d, d_rot2d, exp_so3, log_so3, right_jacobian_so3, rot2d
from .spline import latitude_spline, longitude_spline

#: Messages of the compiled polish by its status (see :func:`shapelib._kernels.lm`).
_POLISH_MESSAGES = {
    0: "iteration budget (max_nfev) reached before convergence",
    1: "converged: relative EOF decrease below rtol, or parameters settled",
    2: "converged: no damped step lowers the EOF further",
}


#: EOFs of the extended fit: those of :mod:`shapelib.eof` and, in 2D, ``"orthogonal"``, the
#: signed distance from each point to the nearest curve point (:mod:`shapelib.contour`).
EXT_EOF_NAMES = (*EOF_NAMES, "orthogonal")


def check_ext_eof(name: str | None, dim: int) -> str:
    """Validate the EOF of an extended fit; ``None`` gives the default (3D ``"eof3"``, 2D
    ``"orthogonal"``)."""
    if name is None:
        return "eof3" if dim == 3 else "orthogonal"
    key = str(name).lower()
    if key == "orthogonal":
        if dim != 2:
            raise InvalidParameterError("eof 'orthogonal' is defined for 2D (extended "
                                        "superellipse) fits only")
        return key
    if key not in EXT_EOF_NAMES:
        raise InvalidParameterError(f"eof must be one of {', '.join(EXT_EOF_NAMES)}; got "
                                    f"{name!r}")
    return check_eof(key)


# ------------------------------------------------------------------------------ problem
def pose_derivatives(dim: int, rot_param: np.ndarray, y: np.ndarray, g: np.ndarray,
                     rot: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d(scalar)/d(rotation params) and d/d(translation) from ``g = d scalar / d p``.

    ``p = R^T (x - t)`` with ``R = R0 exp(v)`` (3D) or ``rot2d(phi)`` (2D); see
    :meth:`shapelib.eof.Problem._pose_derivs` for the derivation.
    """
    if dim == 3:
        c = np.empty_like(g)
        c[:, 0] = g[:, 1] * p[:, 2] - g[:, 2] * p[:, 1]
        c[:, 1] = g[:, 2] * p[:, 0] - g[:, 0] * p[:, 2]
        c[:, 2] = g[:, 0] * p[:, 1] - g[:, 1] * p[:, 0]
        d_rot = c @ right_jacobian_so3(rot_param)
    else:
        d_rot = np.einsum("nj,jk,nk->n", y, d_rot2d(float(rot_param[0])), g)[:, None]
    return d_rot, -(g @ rot.T)


@dataclass
class ExtendedProblem(KernelArrays):
    """Least-squares problem of an extended model on fixed data.

    Parameters
    ----------
    x : (N, d) float
        Data points.
    eof : str
        One of :data:`shapelib.eof.EOF_NAMES`.
    counts : tuple of int
        Control values per spline (3D ``(p_eta, p_omega)``, 2D ``(p,)``).
    r0 : (3, 3) float
        Reference rotation (3D).
    sqrt_w : (N,) float, optional
        Square roots of the point weights.
    """

    x: np.ndarray
    eof: str
    counts: tuple[int, ...]
    r0: np.ndarray = field(default_factory=lambda: np.eye(3))
    sqrt_w: np.ndarray | None = None

    @property
    def code(self) -> int:
        """The EOF's code in :mod:`shapelib._kernels`."""
        if self.eof == "orthogonal":
            return _kernels.ORTHOGONAL
        return _kernels.EOF_CODES[self.eof]

    @cached_property
    def kernel_spec(self) -> tuple:
        """The ``ext`` tuple of :mod:`shapelib._kernels.extended`: spline maps, exponent floor,
        foot-search grid table and steps."""
        splines = ([latitude_spline(self.counts[0]), longitude_spline(self.counts[1])]
                   if self.dim == 3 else [longitude_spline(self.counts[0])])
        # writable copies (the cached maps are read-only): one kernel signature
        maps = [np.ones((1, 1)) if s.p == 1 else
                np.array(s.curvature_map, order="C")
                for s in splines]
        if len(maps) == 1:
            maps.append(np.zeros((1, 1)))
        table = (np.array(grid_table(FOOT_GRID)) if self.eof == "orthogonal"
                 else np.zeros((4, 1)))
        return (maps[0], maps[1], float(EPS_FLOOR), table, int(FOOT_STEPS))

    @property
    def n(self) -> int:
        return (9 if self.dim == 3 else 5) + sum(self.counts)

    def _slices(self) -> tuple[list[slice], slice]:
        d = self.dim
        out, k = [], d
        for c in self.counts:
            out.append(slice(k, k + c))
            k += c
        return out, slice(k, k + (3 if d == 3 else 1))

    def pack(self, params: ExtendedParams) -> np.ndarray:
        if self.dim == 3:
            rp = log_so3(self.r0.T @ params.rotation)
        else:
            rp = np.array([angle2d(params.rotation)])
        return np.concatenate([np.log(params.size), *params.control_lists, rp,
                               params.translation])

    def rotation(self, theta: np.ndarray) -> np.ndarray:
        _, sr = self._slices()
        if self.dim == 3:
            return self.r0 @ exp_so3(theta[sr])
        return rot2d(float(theta[sr][0]))

    def unpack(self, theta: np.ndarray) -> ExtendedParams:
        d = self.dim
        sc, _ = self._slices()
        cs = [theta[s] for s in sc]
        rot, tr = self.rotation(theta), theta[-d:]
        if d == 3:
            return ExtendedParams(size=np.exp(theta[:d]), controls_eta=cs[0],
                                  controls_omega=cs[1], rotation=rot, translation=tr)
        return ExtendedParams(size=np.exp(theta[:d]), controls=cs[0], rotation=rot,
                              translation=tr)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.dim
        nc = sum(self.counts)
        nr = 3 if d == 3 else 1
        lo = np.concatenate([np.full(d, np.log(TOL.size_min_rel)), np.full(nc, TOL.eps_min),
                             np.full(nr + d, -np.inf)])
        hi = np.concatenate([np.full(d, np.log(EXT.size_max)), np.full(nc, TOL.eps_max),
                             np.full(nr + d, np.inf)])
        return lo, hi

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        return self.evaluate(theta, jacobian=False)[0]

    def cost(self, theta: np.ndarray) -> float:
        r = self.residuals(theta)
        return float(r @ r)

    def evaluate(self, theta: np.ndarray, jacobian: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (N,) and, if asked, the analytic Jacobian (N, n).

        Runs the compiled kernel when the kernels are enabled, else :meth:`evaluate_numpy`
        (the two agree to rounding; the tests check it).
        """
        if not _kernels.enabled():
            return self.evaluate_numpy(theta, jacobian)
        theta = np.ascontiguousarray(theta, dtype=float)
        r = np.empty(len(self.x))
        jac_t = np.empty((self.n, len(self.x)))  # written only when ``jacobian``
        _kernels.ext_residuals_jacobian(self.xt, self.sw, theta, self.r0, self.code,
                                        self.kernel_spec, jacobian, r, jac_t)
        return r, (jac_t.T if jacobian else np.empty((0, self.n)))

    def evaluate_numpy(self, theta: np.ndarray, jacobian: bool = True
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The numpy reference implementation of :meth:`evaluate`."""
        theta = np.asarray(theta, dtype=float)
        d = self.dim
        sc, sr = self._slices()
        size = np.exp(theta[:d])
        rot = self.rotation(theta)
        y = self.x - theta[-d:]
        p = y @ rot
        jac = np.empty((0, self.n))
        if self.eof == "orthogonal":  # 2D only: signed distance to the nearest curve point
            o = orthogonal_residuals(p, size, theta[sc[0]], derivatives=jacobian)
            r = o.r
            if jacobian:
                d_rot, d_t = pose_derivatives(d, theta[sr], y, o.normal, rot, p)
                jac = np.hstack([o.d_lnsize, o.d_c, d_rot, d_t])
            if self.sqrt_w is not None:
                r = r * self.sqrt_w
                if jacobian:
                    jac = jac * self.sqrt_w[:, None]
            return r, jac
        li = log_implicit_ext(p, size, [theta[s] for s in sc], derivatives=jacobian)
        lf, e = li.lf, li.e
        if self.eof == "eof1":
            f = np.exp(np.minimum(lf, 700.0))
            r = 1.0 - f
            if jacobian:
                jac = self._assemble(theta, y, rot, p, li.d_p, li.d_lnsize, li.d_c, -f)
        elif self.eof in ("eof2", "eof3"):
            g = np.exp(np.minimum(e * lf, 700.0))
            r = 1.0 - g
            if jacobian:  # d(e lf) = e dlf + lf de
                gp, gl, gc = self._product(e, lf, li)
                jac = self._assemble(theta, y, rot, p, gp, gl, gc, -g)
            if self.eof == "eof3":
                r, jac = eof3_scale(theta, d, r, jac if jacobian else None)
        else:  # radial: |p| (1 - exp(-e lf / 2))
            rho = np.linalg.norm(p, axis=1)
            h = np.exp(-0.5 * e * lf)
            r = rho * (1.0 - h)
            if jacobian:
                gp, gl, gc = self._product(e, lf, li)
                coef = 0.5 * rho * h
                phat = p / np.maximum(rho, 1e-300)[:, None]
                gp = coef[:, None] * gp + (1.0 - h)[:, None] * phat
                jac = self._assemble(theta, y, rot, p, gp, coef[:, None] * gl,
                                     [coef[:, None] * c for c in gc], None)
        if self.sqrt_w is not None:
            r = r * self.sqrt_w
            if jacobian:
                jac = jac * self.sqrt_w[:, None]
        return r, jac

    @staticmethod
    def _product(e: np.ndarray, lf: np.ndarray, li) -> tuple[np.ndarray, np.ndarray, list]:
        """Derivatives of ``e * lf`` (object point, log sizes, controls)."""
        gp = e[:, None] * li.d_p + lf[:, None] * li.de_p
        gl = e[:, None] * li.d_lnsize + lf[:, None] * li.de_lnsize
        gc = [e[:, None] * c for c in li.d_c]
        gc[0] = gc[0] + lf[:, None] * li.de_c
        return gp, gl, gc

    def _assemble(self, theta: np.ndarray, y: np.ndarray, rot: np.ndarray, p: np.ndarray,
                  gp: np.ndarray, gl: np.ndarray, gc: list[np.ndarray],
                  scale: np.ndarray | None) -> np.ndarray:
        _, sr = self._slices()
        d_rot, d_t = pose_derivatives(self.dim, theta[sr], y, gp, rot, p)
        jac = np.hstack([gl, *gc, d_rot, d_t])
        return jac if scale is None else scale[:, None] * jac


def polish_ext(prob: ExtendedProblem, theta0: np.ndarray, max_nfev: int,
               rtol: float = EXT.lm_rtol) -> tuple[np.ndarray, int, bool, str]:
    """Bounded LM from ``theta0``; returns theta, nfev, success, message.

    With the compiled kernels: the projected Marquardt loop of the plain fit, until an accepted
    step lowers the EOF by less than ``rtol`` (relative; default ``EXT.lm_rtol``) or no damped
    step lowers it (at most ``max_nfev`` steps).  Without them:
    :func:`scipy.optimize.least_squares` (``trf``, ``ftol=rtol``).
    """
    th, _, nfev, ok, msg = polish_ext_cost(prob, theta0, max_nfev, rtol)
    return th, nfev, ok, msg


def polish_ext_cost(prob: ExtendedProblem, theta0: np.ndarray, max_nfev: int,
                    rtol: float = EXT.lm_rtol) -> tuple[np.ndarray, float, int, bool, str]:
    """:func:`polish_ext` that also returns the cost ``sum r^2`` at the returned theta:
    ``(theta, cost, nfev, success, message)``."""
    lo, hi = prob.bounds()
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    if _kernels.enabled() and len(prob.x) > prob.n:
        th, cost, nfev, status = _kernels.lm_ext(
            prob.xt, prob.sw, np.ascontiguousarray(theta0), prob.r0, prob.code,
            prob.kernel_spec, np.where(np.isfinite(lo), lo, -1e6),
            np.where(np.isfinite(hi), hi, 1e6), int(max_nfev), 1e-3, float(rtol))
        return th, float(cost), int(nfev), bool(status > 0), _POLISH_MESSAGES[int(status)]
    cache: dict[str, np.ndarray] = {}

    def fun(t: np.ndarray) -> np.ndarray:
        r, j = prob.evaluate(t)
        cache["t"], cache["j"] = t.copy(), j
        return r

    def jac(t: np.ndarray) -> np.ndarray:
        if "t" in cache and np.array_equal(cache["t"], t):
            return cache["j"]
        return prob.evaluate(t)[1]

    sol = least_squares(fun, theta0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        ftol=float(rtol), xtol=1e-10, gtol=1e-10, max_nfev=max_nfev)
    return (sol.x, float(2.0 * sol.cost), int(sol.nfev), bool(sol.status > 0),
            str(sol.message))


__all__ = ["EXT_EOF_NAMES", "ExtendedProblem", "check_ext_eof", "polish_ext", "polish_ext_cost",
           "pose_derivatives"]
