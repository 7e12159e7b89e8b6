"""Interpolating cubic splines of an angle, as linear maps of their control values.

An exponent function of an extended superquadric is a cubic spline through ``p`` control
values at equally spaced angles.  Interpolation is linear in the control values, so at any set
of angles ``t`` the spline is ``s(t) = B(t) @ c`` with a basis matrix ``B`` (N, p) that depends
on the angles only.  The Jacobian of anything built on ``s`` with respect to ``c`` is therefore
a matrix product, and ``ds/dt = B'(t) @ c`` gives the derivative through the angles.

Two kinds are used:

``periodic``
    Knots ``t_k = lo + k (hi - lo) / p`` (k = 0..p-1) on ``[lo, hi)``, periodic cubic spline
    (C2 across ``hi == lo``).  Longitude ``omega`` in 3D and ``theta`` in 2D.
``clamped``
    Knots ``t_k = lo + k (hi - lo) / (p - 1)`` including both ends, zero slope at both ends.
    Latitude ``eta`` over ``[-pi/2, pi/2]``: the zero slope at the poles makes the exponent a
    smooth function on the sphere across each pole.

``p = 1`` is the constant function for both kinds (a plain superquadric exponent); ``p = 2`` is
a cosine-like blend (periodic) or a smooth step between the poles (clamped).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .errors import InvalidParameterError

KINDS = ("periodic", "clamped")


@lru_cache(maxsize=128)
def _second_derivative_map(p: int, periodic: bool, h: float) -> np.ndarray:
    """Matrix (p, p) taking knot values ``c`` to knot second derivatives ``M``."""
    t = np.zeros((p, p))
    d = np.zeros((p, p))
    k6 = 6.0 / (h * h)
    if periodic:
        for i in range(p):
            im, ip = (i - 1) % p, (i + 1) % p
            t[i, im] += 1.0
            t[i, i] += 4.0
            t[i, ip] += 1.0
            d[i, im] += k6
            d[i, i] -= 2.0 * k6
            d[i, ip] += k6
    else:
        # interior: M_{i-1} + 4 M_i + M_{i+1} = 6/h^2 (c_{i-1} - 2 c_i + c_{i+1})
        for i in range(1, p - 1):
            t[i, i - 1], t[i, i], t[i, i + 1] = 1.0, 4.0, 1.0
            d[i, i - 1], d[i, i], d[i, i + 1] = k6, -2.0 * k6, k6
        # zero end slopes: 2 M_0 + M_1 = 6/h^2 (c_1 - c_0); M_{n-1} + 2 M_n = 6/h^2 (c_{n-1} - c_n)
        t[0, 0], t[0, 1] = 2.0, 1.0
        d[0, 0], d[0, 1] = -k6, k6
        n = p - 1
        t[n, n - 1], t[n, n] = 1.0, 2.0
        d[n, n - 1], d[n, n] = k6, -k6
    m = np.linalg.solve(t, d)
    m.setflags(write=False)
    return m


@dataclass(frozen=True)
class AngleSpline:
    """Cubic spline basis over an angle interval.

    Parameters
    ----------
    p : int >= 1
        Number of control values.
    kind : {"periodic", "clamped"}
    lo, hi : float
        Interval (radians), ``lo < hi``.
    """

    p: int
    kind: str
    lo: float
    hi: float
    knots: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.p, bool) or not isinstance(self.p, int | np.integer) or self.p < 1:
            raise InvalidParameterError(f"p (control points) must be an integer >= 1, got "
                                        f"{self.p!r}")
        if self.kind not in KINDS:
            raise InvalidParameterError(f"kind must be one of {', '.join(KINDS)}; got "
                                        f"{self.kind!r}")
        if not self.hi > self.lo:
            raise InvalidParameterError(f"need lo < hi, got [{self.lo}, {self.hi}]")
        object.__setattr__(self, "p", int(self.p))
        if self.p == 1:
            k = np.array([self.lo if self.periodic else 0.5 * (self.lo + self.hi)])
        else:
            k = self.lo + self.h * np.arange(self.p)
        k.setflags(write=False)
        object.__setattr__(self, "knots", k)

    @property
    def periodic(self) -> bool:
        return self.kind == "periodic"

    @property
    def h(self) -> float:
        """Knot spacing (radians); the whole interval when ``p == 1``."""
        span = self.hi - self.lo
        if self.p == 1:
            return span
        return span / self.p if self.periodic else span / (self.p - 1)

    @property
    def curvature_map(self) -> np.ndarray:
        """Read-only matrix (p, p) taking control values to the knot second derivatives
        (``p >= 2``; the compiled kernels evaluate the spline from it)."""
        return _second_derivative_map(self.p, self.periodic, self.h)

    def basis(self, t: np.ndarray, derivative: bool = True
              ) -> tuple[np.ndarray, np.ndarray]:
        """Basis matrices at angles ``t``.

        Parameters
        ----------
        t : (N,) float
            Angles; periodic splines wrap them into ``[lo, hi)``, clamped ones clip them.
        derivative : bool
            Also return ``dB/dt`` (else an empty (0, p) array).

        Returns
        -------
        B : (N, p) float
            ``s(t) = B @ c``.
        dB : (N, p) float
            ``s'(t) = dB @ c``.
        """
        t = np.asarray(t, dtype=float).ravel()
        n, p = t.size, self.p
        if p == 1:
            return np.ones((n, 1)), (np.zeros((n, 1)) if derivative else np.empty((0, 1)))
        i0, i1, tau, om = self._locate(t)
        h = self.h
        # s = om c0 + tau c1 + h^2/6 [(om^3 - om) M0 + (tau^3 - tau) M1],  M = S c
        s_map = _second_derivative_map(p, self.periodic, h)
        rows = np.arange(n)
        z = np.zeros((n, p))  # sparse weights of M; i0 != i1 on every row
        z[rows, i0] = (h * h / 6.0) * (om**3 - om)
        z[rows, i1] = (h * h / 6.0) * (tau**3 - tau)
        b = z @ s_map
        b[rows, i0] += om
        b[rows, i1] += tau
        if not derivative:
            return b, np.empty((0, p))
        # d/dt = (1/h) d/dtau;  d(om)/dtau = -1
        z[rows, i0] = (h / 6.0) * (1.0 - 3.0 * om**2)
        z[rows, i1] = (h / 6.0) * (3.0 * tau**2 - 1.0)
        db = z @ s_map
        db[rows, i0] -= 1.0 / h
        db[rows, i1] += 1.0 / h
        return b, db

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Interval indices ``i0, i1`` and local coordinates ``tau, 1 - tau`` of angles."""
        p, h = self.p, self.h
        if self.periodic:
            u = np.mod(t - self.lo, self.hi - self.lo) / h
            i0 = np.minimum(np.floor(u).astype(int), p - 1)
            i1 = (i0 + 1) % p
        else:
            u = np.clip(t - self.lo, 0.0, self.hi - self.lo) / h
            i0 = np.minimum(np.floor(u).astype(int), p - 2)
            i1 = i0 + 1
        tau = u - i0
        return i0, i1, tau, 1.0 - tau

    def values(self, c: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spline values and slopes (N,) at angles ``t`` without forming the basis."""
        c = np.asarray(c, float)
        t = np.asarray(t, dtype=float).ravel()
        if self.p == 1:
            return np.full(t.size, c[0]), np.zeros(t.size)
        h = self.h
        m = _second_derivative_map(self.p, self.periodic, h) @ c
        i0, i1, tau, om = self._locate(t)
        c0, c1, m0, m1 = c[i0], c[i1], m[i0], m[i1]
        s = om * c0 + tau * c1 + (h * h / 6.0) * ((om**3 - om) * m0 + (tau**3 - tau) * m1)
        ds = (c1 - c0) / h + (h / 6.0) * ((1.0 - 3.0 * om**2) * m0 + (3.0 * tau**2 - 1.0) * m1)
        return s, ds

    def __call__(self, c: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Spline values (N,) with control values ``c`` (p,) at angles ``t`` (N,)."""
        return self.values(c, t)[0]

    def resample(self, c: np.ndarray, p_new: int, samples: int = 720) -> np.ndarray:
        """Control values (p_new,) of the ``p_new``-knot spline closest (least squares over
        ``samples`` equally spaced angles) to this one's curve.

        Equally spaced knot sets are not nested, so no ``p_new`` spline reproduces the curve
        exactly; the least-squares projection is a closer warm start for the next level of a
        progressive fit than interpolating the curve at the new knots.
        """
        m = _resample_map(self.p, self.kind, self.lo, self.hi, int(p_new), int(samples))
        return m @ np.asarray(c, float)


@lru_cache(maxsize=256)
def _resample_map(p: int, kind: str, lo: float, hi: float, p_new: int, samples: int
                  ) -> np.ndarray:
    """Read-only (p_new, p) matrix of :meth:`AngleSpline.resample` (the projection is linear
    in the control values, and a progressive fit resamples the same sizes over and over)."""
    old, new = AngleSpline(p, kind, lo, hi), AngleSpline(p_new, kind, lo, hi)
    t = np.linspace(lo, hi, samples, endpoint=not old.periodic)
    b_new, _ = new.basis(t, derivative=False)
    b_old, _ = old.basis(t, derivative=False)
    m = np.linalg.lstsq(b_new, b_old, rcond=None)[0]
    m.setflags(write=False)
    return m


def positive(s: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Keep spline values positive: ``s`` above ``floor``, ``floor exp((s - floor)/floor)`` below.

    Control values are bounded in ``[eps_min, eps_max]`` but a cubic spline can overshoot between
    knots; this C1 map keeps every exponent > 0 without changing it where it is >= ``floor``.

    Returns
    -------
    e : (N,) float
    de_ds : (N,) float
    """
    s = np.asarray(s, float)
    below = s < floor
    if not below.any():
        return s, np.ones_like(s)
    ex = floor * np.exp(np.minimum(s - floor, 0.0) / floor)
    return np.where(below, ex, s), np.where(below, ex / floor, 1.0)


@lru_cache(maxsize=64)
def latitude_spline(p: int) -> AngleSpline:
    """Clamped spline over latitude ``eta`` in ``[-pi/2, pi/2]``."""
    return AngleSpline(p, "clamped", -np.pi / 2, np.pi / 2)


@lru_cache(maxsize=64)
def longitude_spline(p: int) -> AngleSpline:
    """Periodic spline over longitude ``omega`` (or 2D ``theta``) in ``[-pi, pi)``."""
    return AngleSpline(p, "periodic", -np.pi, np.pi)


__all__ = ["KINDS", "AngleSpline", "latitude_spline", "longitude_spline", "positive"]
