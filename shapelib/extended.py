"""Extended superquadrics: exponents that are smooth functions of the angles.

A plain superquadric is symmetric about its three axes.  The extended model (after Zhou &
Kambhamettu, "Extending superquadrics with exponent functions") lets the exponents vary with
latitude and longitude: ``e1 = f(eta)`` and ``e2 = g(omega)`` in 3D, ``e = f(theta)`` in 2D, each
an interpolating cubic spline through ``p`` equally spaced control values
(:mod:`shapelib.spline`: ``f`` clamped over ``eta`` in [-pi/2, pi/2], ``g`` and the 2D ``f``
periodic over [-pi, pi)).

Angles and the inside-outside function (object frame, ``u = p / a`` the point scaled by the
semi-axes)::

    omega = atan2(u_y, u_x),   eta = atan2(u_z, hypot(u_x, u_y))            (3D)
    F(p)  = (|u_x|^(2/g) + |u_y|^(2/g))^(g/f) + |u_z|^(2/f),  f = f(eta), g = g(omega)
    theta = atan2(u_y, u_x),   F(p) = |u_x|^(2/e) + |u_y|^(2/e),  e = f(theta)   (2D)

The angles are the spherical (polar) angles of the scaled point, so they are constant along every
ray from the centre and ``F`` is homogeneous there: ``F(t p) = t^(2/f) F(p)``.  The surface
``F = 1`` is therefore star-shaped, and its parametric form in the same angles is exact::

    d(eta, omega) = [cos eta cos omega, cos eta sin omega, sin eta]
    x(eta, omega) = a * d * F(a * d)^(-f(eta)/2)

With constant exponents this is the superellipsoid itself (re-parameterised by direction), and
``F = 1`` holds exactly on every sampled point (a test).  The classical parameterisation with
``f(eta)`` substituted cannot be inverted in closed form and folds over when the spline slope is
steep; the direction form never does.  There is no seam: ``g`` is periodic in ``omega`` and
every ray through a pole gives the same point ``(0, 0, +-a3)``.

Parameters: 3 sizes + 3 rotation + 3 translation + ``p_eta`` + ``p_omega`` control values,
``9 + 2p`` in 3D with ``p`` values per exponent function (the method counts the closing knot of
each spline, ``p' = p + 1``, hence its ``9 + 2(p' - 1)``); in 2D ``5 + p``.  ``p = 1`` is the
plain superquadric (11 and 6 parameters).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .defaults import TOL
from .errors import InvalidParameterError
from .params import SuperquadricParams, _ro
from .spline import latitude_spline, longitude_spline, positive

#: Exponent values below this are mapped smoothly to stay positive (spline overshoot between
#: knots, see :func:`shapelib.spline.positive`).
EPS_FLOOR = 0.5 * TOL.eps_min


@dataclass(frozen=True)
class ExtLogImplicit:
    """``log F`` of an extended model at object-frame points, and its partial derivatives.

    Attributes
    ----------
    lf : (N,) float
        ``log F``.
    e : (N,) float
        Latitude exponent ``f`` at each point's own angle (3D ``f(eta)``, 2D ``f(theta)``); the
        EOFs use it for the exponent correction.
    d_p, d_lnsize : (N, d) float
        ``d log F / d p`` and ``d log F / d log a`` (total, through the angles).
    d_c : list of (N, p_k) float
        ``d log F / d c_k`` for each spline (3D: latitude then longitude; 2D: one).
    de_p, de_lnsize : (N, d) float
        Derivatives of ``e``.
    de_c : (N, p_0) float
        ``d e / d c_0`` (``e`` depends on the first spline only).
    """

    lf: np.ndarray
    e: np.ndarray
    d_p: np.ndarray = field(repr=False)
    d_lnsize: np.ndarray = field(repr=False)
    d_c: list[np.ndarray] = field(repr=False)
    de_p: np.ndarray = field(repr=False)
    de_lnsize: np.ndarray = field(repr=False)
    de_c: np.ndarray = field(repr=False)


def _safe(p: np.ndarray) -> np.ndarray:
    return np.where(np.abs(p) < TOL.tiny, np.where(p < 0, -TOL.tiny, TOL.tiny), p)


def _exponent(spline, c: np.ndarray, t: np.ndarray, derivatives: bool
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exponent values (N,), d/dt (N,) and d/dc (N, p) at angles ``t``."""
    if not derivatives:
        return positive(spline.values(c, t)[0], EPS_FLOOR)[0], np.empty(0), np.empty((0, len(c)))
    b, db = spline.basis(t, derivative=False)
    s, ds = spline.values(c, t)
    e, de_ds = positive(s, EPS_FLOOR)
    return e, de_ds * ds, de_ds[:, None] * b


def log_implicit_ext(p: np.ndarray, size: np.ndarray, controls: list[np.ndarray],
                     derivatives: bool = True) -> ExtLogImplicit:
    """``log F`` of an extended superquadric (3D) or superellipse (2D), with derivatives.

    Parameters
    ----------
    p : (N, d) float
        Object-frame points.
    size : (d,) float
        Semi-axes.
    controls : list of arrays
        3D: ``[controls_eta, controls_omega]``; 2D: ``[controls]``.
    derivatives : bool
        Skip derivatives (the ``d*`` fields are then empty) when False.
    """
    d = p.shape[1]
    ps = _safe(p)
    u = ps / size
    la = np.log(np.abs(u))
    n = len(p)
    if d == 3:
        cf, cg = (np.asarray(c, float) for c in controls)
        rho2 = u[:, 0] ** 2 + u[:, 1] ** 2
        rho = np.sqrt(rho2)
        om = np.arctan2(u[:, 1], u[:, 0])
        eta = np.arctan2(u[:, 2], rho)
        f, f_t, f_c = _exponent(latitude_spline(len(cf)), cf, eta, derivatives)
        g, g_t, g_c = _exponent(longitude_spline(len(cg)), cg, om, derivatives)
        lx = 2.0 * la[:, 0] / g
        ly = 2.0 * la[:, 1] / g
        lz = 2.0 * la[:, 2] / f
        lxy = np.logaddexp(lx, ly)
        lt = lxy * (g / f)
        lf = np.logaddexp(lt, lz)
        if not derivatives:
            z = np.empty((0, 3))
            return ExtLogImplicit(lf, f, z, z, [], z, z, np.empty((0, len(cf))))
        sx = np.exp(lx - lxy)
        sy = 1.0 - sx
        qt = np.exp(lt - lf)
        qz = 1.0 - qt
        k = 2.0 / f
        dl = np.empty((n, 3))  # d log F / d log|u_i| with the exponents held
        dl[:, 0] = k * qt * sx
        dl[:, 1] = k * qt * sy
        dl[:, 2] = k * qz
        l_f = -(qt * lt + qz * lz) / f
        l_g = (qt / f) * (lxy - (sx * lx + sy * ly))
        # angles' derivatives w.r.t. log|u_i| (u_i scaled by a positive factor keeps its sign)
        r2 = rho2 + u[:, 2] ** 2
        xy = u[:, 0] * u[:, 1] / rho2
        dom = np.stack([-xy, xy, np.zeros(n)], axis=1)
        zr = u[:, 2] / (rho * r2)
        deta = np.stack([-zr * u[:, 0] ** 2, -zr * u[:, 1] ** 2, u[:, 2] * rho / r2], axis=1)
        de_la = f_t[:, None] * deta
        dtot = dl + l_f[:, None] * de_la + (l_g * g_t)[:, None] * dom
        d_c = [l_f[:, None] * f_c, l_g[:, None] * g_c]
        e, de_c = f, f_c
    else:
        (cf,) = (np.asarray(c, float) for c in controls)
        rho2 = u[:, 0] ** 2 + u[:, 1] ** 2
        th = np.arctan2(u[:, 1], u[:, 0])
        e, e_t, de_c = _exponent(longitude_spline(len(cf)), cf, th, derivatives)
        lx = 2.0 * la[:, 0] / e
        ly = 2.0 * la[:, 1] / e
        lf = np.logaddexp(lx, ly)
        if not derivatives:
            z = np.empty((0, 2))
            return ExtLogImplicit(lf, e, z, z, [], z, z, np.empty((0, len(cf))))
        sx = np.exp(lx - lf)
        sy = 1.0 - sx
        dl = np.stack([(2.0 / e) * sx, (2.0 / e) * sy], axis=1)
        l_e = -(sx * lx + sy * ly) / e
        xy = u[:, 0] * u[:, 1] / rho2
        dth = np.stack([-xy, xy], axis=1)
        de_la = e_t[:, None] * dth
        dtot = dl + l_e[:, None] * de_la
        d_c = [l_e[:, None] * de_c]
    return ExtLogImplicit(lf=lf, e=e, d_p=dtot / ps, d_lnsize=-dtot, d_c=d_c,
                          de_p=de_la / ps, de_lnsize=-de_la, de_c=de_c)


def _check_controls(name: str, c: Any) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(c, dtype=float)).ravel()
    if arr.size < 1:
        raise InvalidParameterError(f"{name} needs at least one control value")
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise InvalidParameterError(f"{name} must be finite and > 0, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class ExtendedParams:
    """An extended superquadric (3D) or extended superellipse (2D) in general position.

    Attributes
    ----------
    size : (d,) float
        Semi-axes ``a1, a2[, a3]`` (> 0), world units.
    controls_eta : (p_eta,) float
        3D: control values of the latitude exponent ``f(eta)`` at ``eta_k = -pi/2 + k pi /
        (p_eta - 1)`` (a constant when ``p_eta = 1``).  Empty in 2D.
    controls_omega : (p_omega,) float
        3D: control values of the longitude exponent ``g(omega)`` at ``omega_k = -pi + 2 pi k /
        p_omega``.  Empty in 2D.
    controls : (p,) float
        2D: control values of ``f(theta)`` at ``theta_k = -pi + 2 pi k / p``.  Empty in 3D.
    rotation : (d, d) float
        Object -> world rotation.
    translation : (d,) float
        Centre, world coordinates.
    """

    size: np.ndarray
    controls_eta: np.ndarray = field(default=None)  # type: ignore[assignment]
    controls_omega: np.ndarray = field(default=None)  # type: ignore[assignment]
    controls: np.ndarray = field(default=None)  # type: ignore[assignment]
    rotation: np.ndarray = field(default=None)  # type: ignore[assignment]
    translation: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        size = np.asarray(self.size, dtype=float).ravel()
        d = size.size
        if d not in (2, 3):
            raise InvalidParameterError(f"size must have 2 or 3 entries, got {d}")
        if not (np.all(np.isfinite(size)) and np.all(size > 0)):
            raise InvalidParameterError(f"size must be finite and > 0, got {size.tolist()}")
        empty = np.empty(0)
        if d == 3:
            if self.controls_eta is None or self.controls_omega is None:
                raise InvalidParameterError("a 3D extended model needs controls_eta and "
                                            "controls_omega")
            if self.controls is not None and np.size(self.controls):
                raise InvalidParameterError("controls is for 2D models; use controls_eta and "
                                            "controls_omega in 3D")
            ce = _check_controls("controls_eta", self.controls_eta)
            co = _check_controls("controls_omega", self.controls_omega)
            c2 = empty
        else:
            if self.controls is None:
                raise InvalidParameterError("a 2D extended model needs controls")
            for nm in ("controls_eta", "controls_omega"):
                if getattr(self, nm) is not None and np.size(getattr(self, nm)):
                    raise InvalidParameterError(f"{nm} is for 3D models; use controls in 2D")
            c2 = _check_controls("controls", self.controls)
            ce = co = empty
        rot = np.eye(d) if self.rotation is None else np.asarray(self.rotation, dtype=float)
        tr = np.zeros(d) if self.translation is None else np.asarray(self.translation, float)
        if rot.shape != (d, d):
            raise InvalidParameterError(f"rotation must be {d}x{d}, got {rot.shape}")
        if tr.shape != (d,):
            raise InvalidParameterError(f"translation must have {d} entries, got {tr.shape}")
        for nm, v in (("size", size), ("controls_eta", ce), ("controls_omega", co),
                      ("controls", c2), ("rotation", rot), ("translation", tr)):
            object.__setattr__(self, nm, _ro(v))

    # ------------------------------------------------------------------ structure
    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return int(self.size.size)

    @property
    def control_lists(self) -> list[np.ndarray]:
        """Control arrays in parameter order: 3D ``[eta, omega]``, 2D ``[controls]``."""
        if self.dim == 3:
            return [self.controls_eta, self.controls_omega]
        return [self.controls]

    @property
    def n_params(self) -> int:
        """Number of parameters: ``9 + p_eta + p_omega`` (3D) or ``5 + p`` (2D)."""
        return (9 if self.dim == 3 else 5) + sum(len(c) for c in self.control_lists)

    def eps_eta(self, eta: Any) -> np.ndarray:
        """Latitude exponent ``f(eta)`` (3D), same shape as ``eta`` (radians)."""
        self._need(3, "eps_eta")
        return self._eval(latitude_spline(len(self.controls_eta)), self.controls_eta, eta)

    def eps_omega(self, omega: Any) -> np.ndarray:
        """Longitude exponent ``g(omega)`` (3D), same shape as ``omega`` (radians)."""
        self._need(3, "eps_omega")
        return self._eval(longitude_spline(len(self.controls_omega)), self.controls_omega, omega)

    def eps_theta(self, theta: Any) -> np.ndarray:
        """Exponent ``f(theta)`` (2D), same shape as ``theta`` (radians)."""
        self._need(2, "eps_theta")
        return self._eval(longitude_spline(len(self.controls)), self.controls, theta)

    def _need(self, dim: int, what: str) -> None:
        if self.dim != dim:
            raise InvalidParameterError(f"{what} is defined for {dim}D models only")

    @staticmethod
    def _eval(spline, c: np.ndarray, t: Any) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return positive(spline(c, t.ravel()), EPS_FLOOR)[0].reshape(t.shape)

    @classmethod
    def from_plain(cls, params: SuperquadricParams, p: int = 1,
                   p_omega: int | None = None) -> ExtendedParams:
        """The same surface as a plain superquadric, with constant splines of ``p`` values."""
        if params.dim == 3:
            return cls(size=params.size, controls_eta=np.full(p, params.eps[0]),
                       controls_omega=np.full(p if p_omega is None else p_omega, params.eps[1]),
                       rotation=params.rotation, translation=params.translation)
        return cls(size=params.size, controls=np.full(p, params.eps[0]),
                   rotation=params.rotation, translation=params.translation)

    def with_controls(self, p: int, p_omega: int | None = None) -> ExtendedParams:
        """The spline(s) resampled to ``p`` control values (a progressive-fit warm start)."""
        if self.dim == 3:
            ce = latitude_spline(len(self.controls_eta)).resample(self.controls_eta, p)
            co = longitude_spline(len(self.controls_omega)).resample(
                self.controls_omega, p if p_omega is None else p_omega)
            return self.replace(controls_eta=np.maximum(ce, TOL.eps_min),
                                controls_omega=np.maximum(co, TOL.eps_min))
        c = longitude_spline(len(self.controls)).resample(self.controls, p)
        return self.replace(controls=np.maximum(c, TOL.eps_min))

    def replace(self, **changes: Any) -> ExtendedParams:
        """A copy with some fields replaced."""
        base = {"size": self.size, "rotation": self.rotation, "translation": self.translation}
        if self.dim == 3:
            base.update(controls_eta=self.controls_eta, controls_omega=self.controls_omega)
        else:
            base["controls"] = self.controls
        base.update(changes)
        return ExtendedParams(**base)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: ``size``, ``controls_eta`` + ``controls_omega`` (3D) or
        ``controls`` (2D), ``rotation``, ``translation``."""
        out: dict[str, Any] = {"size": self.size.tolist()}
        if self.dim == 3:
            out["controls_eta"] = self.controls_eta.tolist()
            out["controls_omega"] = self.controls_omega.tolist()
        else:
            out["controls"] = self.controls.tolist()
        out["rotation"] = self.rotation.tolist()
        out["translation"] = self.translation.tolist()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ExtendedParams:
        """Inverse of :meth:`to_dict`."""
        return cls(size=d["size"], controls_eta=d.get("controls_eta"),
                   controls_omega=d.get("controls_omega"), controls=d.get("controls"),
                   rotation=d.get("rotation"), translation=d.get("translation"))

    # ------------------------------------------------------------------ geometry
    def to_object(self, x: np.ndarray) -> np.ndarray:
        """World points (N, d) -> object frame."""
        return (np.asarray(x, float) - self.translation) @ self.rotation

    def log_implicit(self, x: np.ndarray, derivatives: bool = False) -> ExtLogImplicit:
        """:func:`log_implicit_ext` at world points ``x`` (N, d)."""
        return log_implicit_ext(self.to_object(np.atleast_2d(x)), self.size,
                                self.control_lists, derivatives)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        """``F`` (N,) at world points: < 1 inside, 1 on, > 1 outside."""
        return np.exp(self.log_implicit(x).lf)

    def radial_distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (N,) along the ray from the centre to the surface (+ outside); exact
        for this model because ``F`` is homogeneous along rays: ``|p| (1 - F^(-f/2))``."""
        p = self.to_object(np.atleast_2d(x))
        li = log_implicit_ext(p, self.size, self.control_lists, derivatives=False)
        return np.linalg.norm(p, axis=1) * (1.0 - np.exp(-0.5 * li.e * li.lf))

    def project(self, x: np.ndarray) -> np.ndarray:
        """World points moved along their rays from the centre onto the surface."""
        p = self.to_object(np.atleast_2d(x))
        li = log_implicit_ext(p, self.size, self.control_lists, derivatives=False)
        q = p * np.exp(-0.5 * li.e * li.lf)[:, None]
        return q @ self.rotation.T + self.translation

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Unit outward normals (N, d) of the level set of ``F`` through world points."""
        g = self.log_implicit(x, derivatives=True).d_p @ self.rotation.T
        return g / np.linalg.norm(g, axis=1, keepdims=True)

    def surface_points(self, *angles: np.ndarray) -> np.ndarray:
        """Surface points (*S, d), world coordinates, at direction angles (see module doc).

        3D: ``eta`` (latitude) and ``omega`` (longitude) of the scaled direction; 2D:
        ``theta``.  Arrays of equal shape S.
        """
        if self.dim == 3:
            eta, om = (np.asarray(t, float) for t in angles)
            dirs = np.stack([np.cos(eta) * np.cos(om), np.cos(eta) * np.sin(om), np.sin(eta)],
                            axis=-1)
        else:
            (th,) = (np.asarray(t, float) for t in angles)
            dirs = np.stack([np.cos(th), np.sin(th)], axis=-1)
        return self._on_rays(dirs.reshape(-1, self.dim)).reshape(dirs.shape)

    def _on_rays(self, q: np.ndarray) -> np.ndarray:
        """Object-frame scaled directions (M, d) -> world surface points (M, d)."""
        p = q * self.size
        li = log_implicit_ext(p, self.size, self.control_lists, derivatives=False)
        s = p * np.exp(-0.5 * li.e * li.lf)[:, None]
        return s @ self.rotation.T + self.translation

    def _mean_exponents(self) -> tuple[float, float]:
        if self.dim == 3:
            return float(np.mean(self.controls_eta)), float(np.mean(self.controls_omega))
        m = float(np.mean(self.controls))
        return m, m

    def mesh(self, resolution: int = 64):
        """Closed, watertight ``trimesh.Trimesh`` (3D), world coordinates; in 2D the closed
        polyline ``polyline(4 * resolution)`` (as :meth:`shapelib.FitResult.mesh`).

        Vertices lie on the surface.  The grid is the classical superellipsoid parameter grid
        with the mean exponents, mapped to rays, so vertices crowd where a blunt or pinched
        shape bends (the same topology as :func:`shapelib.superquadric.mesh`: one vertex per
        pole and rings that wrap in longitude).
        """
        import trimesh

        if self.dim == 2:
            return self.polyline(4 * int(resolution))
        from .superquadric import _spow

        n_eta = max(int(resolution), 4)
        n_om = 2 * n_eta
        fm, gm = self._mean_exponents()
        eta = np.linspace(-np.pi / 2, np.pi / 2, n_eta + 1)[1:-1]
        om = np.linspace(-np.pi, np.pi, n_om, endpoint=False)
        ee, oo = np.meshgrid(eta, om, indexing="ij")
        ce = _spow(np.cos(ee), fm)
        q = np.stack([ce * _spow(np.cos(oo), gm), ce * _spow(np.sin(oo), gm),
                      _spow(np.sin(ee), fm)], axis=-1).reshape(-1, 3)
        q = np.vstack([q, [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])
        verts = self._on_rays(q)
        n_ring = len(q) - 2
        south, north = n_ring, n_ring + 1
        idx = np.arange(n_ring).reshape(len(eta), n_om)
        nxt = np.roll(idx, -1, axis=1)
        faces = np.vstack([
            np.stack([idx[:-1], nxt[:-1], nxt[1:]], axis=-1).reshape(-1, 3),
            np.stack([idx[:-1], nxt[1:], idx[1:]], axis=-1).reshape(-1, 3),
            np.stack([np.full(n_om, south), nxt[0], idx[0]], axis=-1),
            np.stack([np.full(n_om, north), idx[-1], nxt[-1]], axis=-1),
        ])
        m = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
        if m.volume < 0:
            m.invert()
        return m

    def polyline(self, n: int = 256) -> np.ndarray:
        """Closed polyline (n, 2) of a 2D model, world coordinates (first point not repeated)."""
        self._need(2, "polyline")
        from .superquadric import _spow

        em, _ = self._mean_exponents()
        t = np.linspace(-np.pi, np.pi, int(n), endpoint=False)
        q = np.stack([_spow(np.cos(t), em), _spow(np.sin(t), em)], axis=-1)
        return self._on_rays(q)

    @property
    def volume(self) -> float:
        """Volume (3D, from a fine mesh) or area (2D, from a fine polygon), world units^d."""
        if self.dim == 3:
            return float(self.mesh(96).volume)
        xy = self.polyline(4096)
        return float(0.5 * abs(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1)
                                      - np.roll(xy[:, 0], -1) * xy[:, 1])))

    def sample_surface(self, n: int, seed: int = 0, resolution: int = 96) -> np.ndarray:
        """``n`` points (n, d) spread evenly (area-weighted) over the surface, world coordinates.

        Points are drawn uniformly on a fine mesh (polyline in 2D) and moved along their rays
        onto the surface, so ``F = 1`` holds to rounding.
        """
        rng = np.random.default_rng(seed)
        n = int(n)
        if self.dim == 3:
            m = self.mesh(resolution)
            area = m.area_faces
            face = rng.choice(len(area), size=n, p=area / area.sum())
            u, v = rng.random(n), rng.random(n)
            flip = u + v > 1
            u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
            t = m.triangles[face]
            pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
        else:
            line = self.polyline(16 * resolution)
            seg = np.roll(line, -1, axis=0) - line
            length = np.linalg.norm(seg, axis=1)
            k = rng.choice(len(length), size=n, p=length / length.sum())
            pts = line[k] + rng.random(n)[:, None] * seg[k]
        return self.project(pts)


def generate_extended(size: Any = (1.0, 0.7, 0.5), controls_eta: Any = (0.4, 1.0, 1.6),
                      controls_omega: Any = (0.5, 1.2, 0.8, 1.5), n: int = 4000,
                      noise: float = 0.0, pose: str = "random", seed: int = 0, *,
                      controls: Any = None, outliers: float = 0.0
                      ) -> tuple[np.ndarray, ExtendedParams]:
    """A synthetic cloud of an asymmetric (extended) shape and the true model behind it.

    Parameters
    ----------
    size : (3,) or (2,) float
        Semi-axes; their count selects 3D or 2D.
    controls_eta, controls_omega : sequences of float
        3D control values of ``f(eta)`` and ``g(omega)`` (see :class:`ExtendedParams`).
    n : int
        Number of points.
    noise : float
        Gaussian noise, fraction of the largest semi-axis.
    pose : {"random", "identity"}
    seed : int
    controls : sequence of float, optional
        2D control values of ``f(theta)`` (default: ``controls_omega``).
    outliers : float in [0, 1)
        Fraction of points replaced by uniform strays (see :func:`shapelib.generate.corrupt`).

    Returns
    -------
    points : (n, d) float
    truth : ExtendedParams
    """
    from .generate import corrupt, random_pose

    size = np.asarray(size, float).ravel()
    dim = size.size
    if dim not in (2, 3):
        raise InvalidParameterError(f"size must have 2 or 3 entries, got {dim}")
    if pose not in ("random", "identity"):
        raise InvalidParameterError(f"pose must be 'random' or 'identity', got {pose!r}")
    if noise < 0:
        raise InvalidParameterError(f"noise must be >= 0, got {noise}")
    if not 0 <= outliers < 1:
        raise InvalidParameterError(f"outliers must be in [0, 1), got {outliers}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise InvalidParameterError(f"n must be an integer >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    rot, tr = random_pose(rng, dim) if pose == "random" else (np.eye(dim), np.zeros(dim))
    if dim == 3:
        truth = ExtendedParams(size=size, controls_eta=controls_eta,
                               controls_omega=controls_omega, rotation=rot, translation=tr)
    else:
        truth = ExtendedParams(size=size, controls=controls_omega if controls is None
                               else controls, rotation=rot, translation=tr)
    pts = truth.sample_surface(int(n), seed=int(rng.integers(2**31)))
    pts = corrupt(pts, rng, noise=noise, outliers=outliers, scale=float(size.max()))
    return pts, truth


__all__ = ["EPS_FLOOR", "ExtLogImplicit", "ExtendedParams", "generate_extended",
           "log_implicit_ext"]
