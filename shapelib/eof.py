"""Error-of-fit (EOF) functions of a superquadric and their analytic Jacobians.

Each EOF is a sum of squared residuals ``sum_i w_i r_i^2`` over the data points (``w_i`` are the
inlier weights of a robust fit, 1 otherwise).  With ``F`` the inside-outside function at a point
and ``e`` the exponent used for the correction (``e1`` in 3D, ``e`` in 2D):

========  ==========================================  ===========================================
name      residual ``r_i``                            what is minimised
========  ==========================================  ===========================================
eof1      ``1 - F``                                   the raw algebraic distance; biased towards
                                                      large, blunt shapes because ``F`` grows as
                                                      ``|x|^(2/e)``
eof2      ``1 - F^e``                                 exponent-corrected: ``F^e`` grows like the
                                                      distance ratio ``(|x|/|x_s|)^2`` for every
                                                      exponent, so all shapes are judged alike
eof3      ``(a1 a2 a3)^(1/4) (1 - F^e)``              ``sqrt(a1 a2 a3) * EOF2``: the minimum-volume
                                                      form; among fits that explain the data
                                                      equally well the smaller one wins, which
                                                      also removes parameter ambiguity
radial    ``|p| (1 - F^(-e/2))``                      the radial Euclidean distance (world units)
                                                      from each point to the surface along the
                                                      ray through the centre
========  ==========================================  ===========================================

The parameter vector ``theta`` is, in 3D,
``[ln a1, ln a2, ln a3, e1, e2, v1, v2, v3, t1, t2, t3]`` (11 numbers; the rotation is
``R0 @ exp_so3(v)`` about a fixed reference ``R0``) and, in 2D, ``[ln a1, ln a2, e, phi, t1, t2]``
(6 numbers, rotation ``rot2d(phi)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _kernels
from .errors import InvalidParameterError
from .params import SuperquadricParams
from .rotation import (
    angle2d,
    d_rot2d,
    exp_so3,
    exp_so3_batch,
    log_so3,
    right_jacobian_so3,
    rot2d,
)
from .superquadric import log_implicit

EOF_NAMES = ("eof1", "eof2", "eof3", "radial")
_EMPTY = np.empty(0)
_NO_JAC = {2: np.empty((0, 6)), 3: np.empty((0, 11))}


def check_eof(name: str) -> str:
    """Validate an EOF name; returns it lower-cased."""
    key = str(name).lower()
    if key not in EOF_NAMES:
        raise InvalidParameterError(f"eof must be one of {', '.join(EOF_NAMES)}; got {name!r}")
    return key


def n_params(dim: int) -> int:
    """Number of parameters of the plain model: 11 in 3D, 6 in 2D."""
    return 11 if dim == 3 else 6


def eof3_scale(theta: np.ndarray, d: int, r: np.ndarray, jac: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray]:
    """EOF2 residuals (N,) and Jacobian (N, n) (or None) times EOF3's volume factor
    ``(a1 ... ad)^(1/4)`` (log sizes ``theta[:d]``), with the factor's own derivative."""
    s = float(np.exp(np.sum(theta[:d]) / 4.0))
    if jac is None:
        return s * r, np.empty((0, len(theta)))
    jac = s * jac
    jac[:, :d] += (0.25 * s) * r[:, None]
    return s * r, jac


class KernelArrays:
    """Points, reference rotation and weights in the compiled kernels' layout: the part the
    plain and extended EOF problems (:class:`Problem`,
    :class:`~shapelib.extended_problem.ExtendedProblem`) share."""

    x: np.ndarray
    r0: np.ndarray
    sqrt_w: np.ndarray | None

    def __post_init__(self) -> None:
        # contiguous float64 copies (views of them when they already are) for the kernels
        self.x = np.ascontiguousarray(self.x, dtype=float)
        self.xt = np.ascontiguousarray(self.x.T)  # (d, N), the kernels' layout
        self.r0 = np.array(self.r0, dtype=float, order="C")  # writable: one kernel signature
        if self.sqrt_w is not None:
            self.sqrt_w = np.ascontiguousarray(self.sqrt_w, dtype=float)

    @property
    def sw(self) -> np.ndarray:
        """``sqrt_w``, or an empty array for unit weights (the kernels' convention)."""
        return _EMPTY if self.sqrt_w is None else self.sqrt_w

    @property
    def dim(self) -> int:
        return int(self.x.shape[1])


@dataclass
class Problem(KernelArrays):
    """A superquadric least-squares problem on fixed data.

    Parameters
    ----------
    x : (N, d) float
        Data points (the fitter passes normalised coordinates).
    eof : str
        One of :data:`EOF_NAMES`.
    r0 : (3, 3) float, optional
        Reference rotation (3D only) about which ``v`` is measured.
    sqrt_w : (N,) float, optional
        Square roots of per-point weights.
    """

    x: np.ndarray
    eof: str
    r0: np.ndarray = field(default_factory=lambda: np.eye(3))
    sqrt_w: np.ndarray | None = None

    @property
    def code(self) -> int:
        """The EOF's code in :mod:`shapelib._kernels`."""
        return _kernels.EOF_CODES[self.eof]

    @property
    def n(self) -> int:
        return n_params(self.dim)

    # slices into theta
    @property
    def i_eps(self) -> slice:
        return slice(3, 5) if self.dim == 3 else slice(2, 3)

    # ------------------------------------------------------------------ packing
    def pack(self, params: SuperquadricParams) -> np.ndarray:
        """Parameter vector of ``params`` (3D: ``v`` is measured from ``r0``)."""
        return pack_theta(params, self.r0)

    def rotation(self, theta: np.ndarray) -> np.ndarray:
        if self.dim == 3:
            return self.r0 @ exp_so3(theta[5:8])
        return rot2d(theta[3])

    def unpack(self, theta: np.ndarray) -> SuperquadricParams:
        return unpack_theta(theta, self.r0)

    # ------------------------------------------------------------------ evaluation
    def _pose_derivs(self, theta: np.ndarray, y: np.ndarray, g: np.ndarray,
                     rot: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d(scalar)/d(rotation params) and d/d(translation), given ``g = d scalar / d p``.

        3D: with ``R = R0 exp(v)``, ``d exp(v) / d v_i = exp(v) [J_r(v) e_i]x`` (``J_r`` the
        right Jacobian of SO(3)), so ``d p / d v_i = p x (J_r e_i)`` and
        ``d s / d v = J_r^T (g x p)``.
        """
        if self.dim == 3:
            c = np.empty_like(g)  # g x p, written out (np.cross is slow on small arrays)
            c[:, 0] = g[:, 1] * p[:, 2] - g[:, 2] * p[:, 1]
            c[:, 1] = g[:, 2] * p[:, 0] - g[:, 0] * p[:, 2]
            c[:, 2] = g[:, 0] * p[:, 1] - g[:, 1] * p[:, 0]
            d_rot = c @ right_jacobian_so3(theta[5:8])
        else:
            d_rot = np.einsum("nj,jk,nk->n", y, d_rot2d(theta[3]), g)[:, None]
        d_t = -(g @ rot.T)
        return d_rot, d_t

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """Residuals (N,) at ``theta``."""
        return self.evaluate(theta, jacobian=False)[0]

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """Analytic Jacobian (N, n) at ``theta``."""
        return self.evaluate(theta, jacobian=True)[1]

    def evaluate(self, theta: np.ndarray, jacobian: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (N,) and, if asked, the Jacobian (N, n) at ``theta``.

        Runs the compiled kernel of :mod:`shapelib._kernels` when it is enabled, else
        :meth:`evaluate_numpy` (the two agree to rounding; the tests check it).
        """
        if not _kernels.enabled():
            return self.evaluate_numpy(theta, jacobian)
        theta = np.ascontiguousarray(theta, dtype=float)
        r = np.empty(len(self.x))
        jac_t = np.empty((self.n, len(self.x)))  # written only when ``jacobian``
        _kernels.residuals_jacobian(self.xt, self.sw, theta, self.r0, self.code, jacobian, r,
                                    jac_t)
        return r, (jac_t.T if jacobian else _NO_JAC[self.dim])

    def evaluate_numpy(self, theta: np.ndarray, jacobian: bool = True
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The numpy reference implementation of :meth:`evaluate`."""
        theta = np.asarray(theta, dtype=float)
        d = self.dim
        size = np.exp(theta[:d])
        eps = theta[self.i_eps]
        rot = self.rotation(theta)
        t = theta[-d:]
        y = self.x - t
        p = y @ rot
        li = log_implicit(p, size, eps, derivatives=jacobian)
        lf = li.lf
        e = float(eps[0])
        ie = self.i_eps.start  # index of the correction exponent in theta
        jac = np.empty((0, self.n))
        if self.eof == "eof1":
            f = np.exp(np.minimum(lf, 700.0))
            r = 1.0 - f
            if jacobian:
                dlf = self._dlf(theta, y, li, rot, p)
                jac = -f[:, None] * dlf
        elif self.eof in ("eof2", "eof3"):
            g = np.exp(np.minimum(e * lf, 700.0))
            r = 1.0 - g
            if jacobian:
                dlf = self._dlf(theta, y, li, rot, p)
                dge = e * dlf
                dge[:, ie] += lf
                jac = -g[:, None] * dge
            if self.eof == "eof3":
                r, jac = eof3_scale(theta, d, r, jac if jacobian else None)
        else:  # radial
            rho = np.linalg.norm(p, axis=1)
            h = np.exp(-0.5 * e * lf)
            r = rho * (1.0 - h)
            if jacobian:
                dlf = self._dlf(theta, y, li, rot, p)
                dhe = e * dlf
                dhe[:, ie] += lf
                jac = (0.5 * rho * h)[:, None] * dhe
                phat = p / np.maximum(rho, 1e-300)[:, None]
                d_rot, d_t = self._pose_derivs(theta, y, phat, rot, p)
                k = d + len(eps)
                jac[:, k:k + d_rot.shape[1]] += (1.0 - h)[:, None] * d_rot
                jac[:, -d:] += (1.0 - h)[:, None] * d_t
        if self.sqrt_w is not None:
            r = r * self.sqrt_w
            if jacobian:
                jac = jac * self.sqrt_w[:, None]
        return r, jac

    def _dlf(self, theta: np.ndarray, y: np.ndarray, li, rot: np.ndarray,
             p: np.ndarray) -> np.ndarray:
        d_rot, d_t = self._pose_derivs(theta, y, li.d_p, rot, p)
        return np.hstack([li.d_lnsize, li.d_eps, d_rot, d_t])

    def cost(self, theta: np.ndarray) -> float:
        """``sum r^2`` at ``theta`` (the EOF value)."""
        r = self.residuals(theta)
        return float(r @ r)


def pack_theta(params: SuperquadricParams, r0: np.ndarray) -> np.ndarray:
    """Parameter vector (11,) or (6,) of ``params``; in 3D ``v`` is measured from ``r0``."""
    if params.dim == 3:
        v = log_so3(r0.T @ params.rotation)
        return np.concatenate([np.log(params.size), params.eps, v, params.translation])
    return np.concatenate([np.log(params.size), params.eps,
                           [angle2d(params.rotation)], params.translation])


def unpack_theta(theta: np.ndarray, r0: np.ndarray) -> SuperquadricParams:
    """The model of parameter vector ``theta`` (inverse of :func:`pack_theta`)."""
    theta = np.asarray(theta, dtype=float)
    d = 3 if len(theta) == 11 else 2
    rot = r0 @ exp_so3(theta[5:8]) if d == 3 else rot2d(theta[3])
    return SuperquadricParams(size=np.exp(theta[:d]), eps=theta[d:d + (2 if d == 3 else 1)],
                              rotation=rot, translation=theta[-d:])


def eof_value(params: SuperquadricParams, x: np.ndarray, eof: str,
              weights: np.ndarray | None = None) -> float:
    """The EOF of ``params`` on world points ``x`` (N, d): ``sum_i w_i r_i^2``."""
    prob = Problem(x=np.asarray(x, float), eof=check_eof(eof),
                   r0=params.rotation if params.dim == 3 else np.eye(3),
                   sqrt_w=None if weights is None else np.sqrt(weights))
    return prob.cost(prob.pack(params))


def evaluate_batch(x: np.ndarray, eof: str, thetas: np.ndarray, r0s: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Residuals and Jacobians of K parameter vectors on the same points at once.

    The multi-start probes rank several starts on one subsample; evaluating them together
    amortises numpy's per-call overhead, which dominates at a few hundred points.

    Parameters
    ----------
    x : (N, d) float
    eof : str
    thetas : (K, n) float
        Parameter vectors, laid out as for :class:`Problem`.
    r0s : (K, 3, 3) float, optional
        Reference rotations (3D).

    Returns
    -------
    r : (K, N) float
    jac : (K, N, n) float
        Identical, row by row, to :meth:`Problem.evaluate` with the matching ``r0``.
    """
    thetas = np.atleast_2d(np.asarray(thetas, float))
    kk = len(thetas)
    d = x.shape[1]
    n = n_params(d)
    size = np.exp(thetas[:, :d])
    ne = 2 if d == 3 else 1
    eps = thetas[:, d:d + ne]
    t = thetas[:, -d:]
    if d == 3:
        ex, jr = exp_so3_batch(thetas[:, 5:8])
        rot = ex if r0s is None else r0s @ ex
    else:
        rot = np.stack([rot2d(th[3]) for th in thetas])
        drot = np.stack([d_rot2d(th[3]) for th in thetas])
    y = x[None, :, :] - t[:, None, :]
    p = y @ rot
    li = log_implicit(p, size, eps)
    lf = li.lf
    e = eps[:, 0:1]

    def pose(g: np.ndarray) -> np.ndarray:
        if d == 3:
            c = np.empty_like(g)
            c[..., 0] = g[..., 1] * p[..., 2] - g[..., 2] * p[..., 1]
            c[..., 1] = g[..., 2] * p[..., 0] - g[..., 0] * p[..., 2]
            c[..., 2] = g[..., 0] * p[..., 1] - g[..., 1] * p[..., 0]
            d_rot = c @ jr
        else:
            d_rot = np.einsum("knj,kjl,knl->kn", y, drot, g)[..., None]
        return np.concatenate([d_rot, -(g @ rot.transpose(0, 2, 1))], axis=-1)

    dlf = np.concatenate([li.d_lnsize, li.d_eps, pose(li.d_p)], axis=-1)
    ie = d
    if eof == "eof1":
        f = np.exp(np.minimum(lf, 700.0))
        return 1.0 - f, -f[..., None] * dlf
    if eof in ("eof2", "eof3"):
        g = np.exp(np.minimum(e * lf, 700.0))
        r = 1.0 - g
        dge = e[..., None] * dlf
        dge[..., ie] += lf
        jac = -g[..., None] * dge
        if eof == "eof3":
            s = np.exp(np.sum(thetas[:, :d], axis=1) / 4.0)[:, None]
            jac = s[..., None] * jac
            jac[..., :d] += (0.25 * s * r)[..., None]
            r = s * r
        return r, jac
    rho = np.linalg.norm(p, axis=-1)
    h = np.exp(-0.5 * e * lf)
    r = rho * (1.0 - h)
    dhe = e[..., None] * dlf
    dhe[..., ie] += lf
    jac = (0.5 * rho * h)[..., None] * dhe
    phat = p / np.maximum(rho, 1e-300)[..., None]
    jac[..., d + ne:] += (1.0 - h)[..., None] * pose(phat)
    assert jac.shape == (kk, len(x), n)
    return r, jac
