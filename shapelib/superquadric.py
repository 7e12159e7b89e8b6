"""Superellipsoids (3D) and superellipses (2D): implicit function, surface, volume, meshes.

Definitions (object frame, signed powers ``C^e = sign(cos) |cos|^e``):

3D superellipsoid, ``eta`` in [-pi/2, pi/2] (latitude), ``omega`` in [-pi, pi) (longitude)::

    x(eta, omega) = [a1 C(eta)^e1 C(omega)^e2,  a2 C(eta)^e1 S(omega)^e2,  a3 S(eta)^e1]
    F(x, y, z)    = (|x/a1|^(2/e2) + |y/a2|^(2/e2))^(e2/e1) + |z/a3|^(2/e1)

2D superellipse, ``theta`` in [-pi, pi)::

    x(theta) = [a1 C(theta)^e,  a2 S(theta)^e]
    F(x, y)  = |x/a1|^(2/e) + |y/a2|^(2/e)

``F < 1`` inside, ``= 1`` on, ``> 1`` outside.  ``e1`` is the latitude (z) exponent and ``e2`` the
longitude (x-y) exponent.  Everything is evaluated in log space (``log F`` by log-sum-exp), so
points far outside and exponents near 0.1 do not overflow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.special import beta, gammaln

from .defaults import TOL
from .params import SuperquadricParams


@dataclass(frozen=True)
class LogImplicit:
    """``log F`` at object-frame points and its partial derivatives.

    Attributes
    ----------
    lf : (N,) float
        ``log F``.
    d_p : (N, d) float
        ``d log F / d p`` (object-frame coordinates).
    d_lnsize : (N, d) float
        ``d log F / d log a_i``.
    d_eps : (N, k) float
        ``d log F / d eps_j`` (k = 2 in 3D, 1 in 2D).
    """

    lf: np.ndarray
    d_p: np.ndarray
    d_lnsize: np.ndarray
    d_eps: np.ndarray


def log_implicit(p: np.ndarray, size: np.ndarray, eps: np.ndarray,
                 derivatives: bool = True) -> LogImplicit:
    """``log F`` of a superquadric at object-frame points, with analytic derivatives.

    Leading batch dimensions broadcast: ``p`` (..., N, d) with ``size`` (..., d) and ``eps``
    (..., k) evaluates several models at once (the multi-start probes use K models).

    Parameters
    ----------
    p : (..., N, d) float
        Points in the object frame, d = 2 or 3.
    size : (..., d) float
        Semi-axes (> 0).
    eps : (..., 2) or (..., 1) float
        Exponents (3D: e1, e2; 2D: e).
    derivatives : bool
        Skip the derivatives (then ``d_*`` are empty arrays) when False.

    Returns
    -------
    LogImplicit
        ``lf`` (..., N); ``d_p``, ``d_lnsize`` (..., N, d); ``d_eps`` (..., N, k).
    """
    d = p.shape[-1]
    ap = np.maximum(np.abs(p), TOL.tiny)  # |p| floored so points on a symmetry plane are finite
    la = np.log(ap) - np.log(size)[..., None, :]  # log|p_i / a_i|
    if d == 3:
        e1, e2 = eps[..., 0:1], eps[..., 1:2]
        lx = (2.0 / e2) * la[..., 0]
        ly = (2.0 / e2) * la[..., 1]
        lz = (2.0 / e1) * la[..., 2]
        la_xy = np.logaddexp(lx, ly)
        lt = la_xy * (e2 / e1)
        lf = np.logaddexp(lt, lz)
        if not derivatives:
            return LogImplicit(lf, np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 2)))
        sx = np.exp(lx - la_xy)
        sy = 1.0 - sx
        qt = np.exp(lt - lf)
        qz = 1.0 - qt
        k = 2.0 / e1
        pd = np.empty_like(p)  # p_i * dlogF/dp_i
        kq = k * qt
        pd[..., 0] = kq * sx
        pd[..., 1] = kq * sy
        pd[..., 2] = k * qz
        d_eps = np.empty(p.shape[:-1] + (2,))
        d_eps[..., 0] = -(qt * lt + qz * lz) / e1
        d_eps[..., 1] = (qt / e1) * (la_xy - (sx * lx + sy * ly))
    else:
        e = eps[..., 0:1]
        lx = (2.0 / e) * la[..., 0]
        ly = (2.0 / e) * la[..., 1]
        lf = np.logaddexp(lx, ly)
        if not derivatives:
            return LogImplicit(lf, np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 1)))
        sx = np.exp(lx - lf)
        sy = 1.0 - sx
        k = 2.0 / e
        pd = np.empty_like(p)
        pd[..., 0] = k * sx
        pd[..., 1] = k * sy
        d_eps = (-(sx * lx + sy * ly) / e)[..., None]
    return LogImplicit(lf=lf, d_p=pd / np.copysign(ap, p), d_lnsize=-pd, d_eps=d_eps)


def to_object(params: SuperquadricParams, x: np.ndarray) -> np.ndarray:
    """World points (N, d) -> object frame (N, d): ``R^T (x - t)``."""
    return (np.asarray(x, float) - params.translation) @ params.rotation


def to_world(params: SuperquadricParams, p: np.ndarray) -> np.ndarray:
    """Object-frame points (N, d) -> world (N, d): ``R p + t``."""
    return np.asarray(p, float) @ params.rotation.T + params.translation


def inside_outside(params: SuperquadricParams, x: np.ndarray) -> np.ndarray:
    """Inside-outside function ``F`` at world points ``x`` (N, d); <1 inside, 1 on, >1 outside."""
    p = to_object(params, np.atleast_2d(x))
    return np.exp(log_implicit(p, params.size, params.eps, derivatives=False).lf)


def radial_distance(params: SuperquadricParams, x: np.ndarray) -> np.ndarray:
    """Signed radial Euclidean distance (N,) from world points to the surface (+ outside).

    The distance along the ray from the centre through the point: ``|p| (1 - F^(-e/2))`` where
    ``e`` is ``e1`` (3D) or ``e`` (2D).  It equals the true distance for spheres and is a close,
    cheap stand-in elsewhere (Jaklic, Leonardis & Solina 2000).
    """
    from . import _kernels

    x = np.atleast_2d(np.asarray(x, dtype=float))
    if _kernels.enabled() and x.ndim == 2 and x.shape[1] == params.dim:
        out = np.empty(len(x))
        _kernels.radial_distance(np.ascontiguousarray(x.T), np.array(params.size),
                                 np.array(params.eps), np.array(params.rotation),
                                 np.array(params.translation), out)
        return out
    p = to_object(params, x)
    lf = log_implicit(p, params.size, params.eps, derivatives=False).lf
    return np.linalg.norm(p, axis=1) * (1.0 - np.exp(-0.5 * params.eps[0] * lf))


def normals(params: SuperquadricParams, x: np.ndarray) -> np.ndarray:
    """Unit outward normals (N, d) of the level set of ``F`` through world points ``x``."""
    p = to_object(params, np.atleast_2d(x))
    g = log_implicit(p, params.size, params.eps).d_p  # parallel to grad F
    n = g @ params.rotation.T
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _spow(c: np.ndarray, e: float | np.ndarray) -> np.ndarray:
    """Signed power ``sign(c) |c|^e``."""
    return np.sign(c) * np.abs(c) ** e


def surface_points(params: SuperquadricParams, *angles: np.ndarray) -> np.ndarray:
    """Points of the parametric surface, world coordinates.

    Parameters
    ----------
    *angles : arrays of equal shape S
        3D: ``eta`` (latitude, [-pi/2, pi/2]) and ``omega`` (longitude, [-pi, pi)).
        2D: ``theta`` ([-pi, pi)).

    Returns
    -------
    (*S, d) float
    """
    a = params.size
    if params.dim == 3:
        eta, omega = (np.asarray(t, float) for t in angles)
        e1, e2 = params.eps
        ce = _spow(np.cos(eta), e1)
        p = np.stack(
            [a[0] * ce * _spow(np.cos(omega), e2), a[1] * ce * _spow(np.sin(omega), e2),
             a[2] * _spow(np.sin(eta), e1)], axis=-1)
    else:
        (theta,) = (np.asarray(t, float) for t in angles)
        e = params.eps[0]
        p = np.stack([a[0] * _spow(np.cos(theta), e), a[1] * _spow(np.sin(theta), e)], axis=-1)
    return p @ params.rotation.T + params.translation


def volume(params: SuperquadricParams) -> float:
    """Closed-form volume (3D) or area (2D) in world units^d.

    3D: ``V = 2 a1 a2 a3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2)``;
    2D: ``A = 4 a1 a2 Gamma(1 + e/2)^2 / Gamma(1 + e)``.
    """
    a = params.size
    if params.dim == 3:
        e1, e2 = params.eps
        return float(2.0 * np.prod(a) * e1 * e2 * beta(e1 / 2 + 1, e1) * beta(e2 / 2, e2 / 2))
    e = params.eps[0]
    return float(4.0 * a[0] * a[1] * np.exp(2 * gammaln(1 + e / 2) - gammaln(1 + e)))


def _grid_angles(n: int, lo: float, hi: float, endpoint: bool) -> np.ndarray:
    return np.linspace(lo, hi, n, endpoint=endpoint)


def mesh(params: SuperquadricParams, resolution: int = 64) -> trimesh.Trimesh:
    """Closed triangle mesh of a 3D superellipsoid, world coordinates.

    Parameters
    ----------
    resolution : int
        Number of latitude steps; longitude uses twice as many.  The mesh is watertight: one
        vertex at each pole and rings that wrap around in longitude.
    """
    verts, faces = _mesh_arrays(params, resolution)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def _mesh_arrays(params: SuperquadricParams, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and outward-oriented faces (F, 3) of :func:`mesh`, without building a
    ``Trimesh`` (whose construction and volume dominate :func:`sample_surface`'s cost)."""
    if params.dim != 3:
        raise ValueError("mesh() is for 3D models; use polyline() in 2D")
    n_eta = max(int(resolution), 4)
    n_om = 2 * n_eta
    eta = _grid_angles(n_eta + 1, -np.pi / 2, np.pi / 2, endpoint=True)[1:-1]
    om = _grid_angles(n_om, -np.pi, np.pi, endpoint=False)
    ee, oo = np.meshgrid(eta, om, indexing="ij")
    ring = surface_points(params, ee, oo).reshape(-1, 3)
    poles = surface_points(params, np.array([-np.pi / 2, np.pi / 2]), np.zeros(2))
    verts = np.vstack([ring, poles])
    south, north = len(ring), len(ring) + 1
    idx = np.arange(len(ring)).reshape(len(eta), n_om)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], nxt[:-1], nxt[1:]], axis=-1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], idx[1:]], axis=-1).reshape(-1, 3)
    cap_s = np.stack([np.full(n_om, south), nxt[0], idx[0]], axis=-1)
    cap_n = np.stack([np.full(n_om, north), idx[-1], nxt[-1]], axis=-1)
    faces = np.vstack([quads_a, quads_b, cap_s, cap_n])
    tri = verts[faces]
    # signed volume (divergence theorem): keep outward orientation whatever the handedness
    if np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) < 0:
        faces = np.ascontiguousarray(np.fliplr(faces))
    return verts, faces


def polyline(params: SuperquadricParams, n: int = 256) -> np.ndarray:
    """Closed polyline (n, 2) of a 2D superellipse, world coordinates (first point not repeated)."""
    if params.dim != 2:
        raise ValueError("polyline() is for 2D models; use mesh() in 3D")
    theta = _grid_angles(int(n), -np.pi, np.pi, endpoint=False)
    return surface_points(params, theta)


def sample_surface(params: SuperquadricParams, n: int, seed: int = 0,
                   resolution: int = 96) -> np.ndarray:
    """``n`` points spread evenly (area-weighted) over the surface, world coordinates.

    A fine mesh (3D) or polyline (2D) is sampled uniformly by area (length); the chord error of
    the default resolution is below 1e-4 of the size for exponents >= 0.2.

    Returns
    -------
    (n, d) float
    """
    rng = np.random.default_rng(seed)
    if params.dim == 3:
        verts, faces = _mesh_arrays(params, resolution)
        tri = verts[faces]
        e = tri[:, 1:, :] - tri[:, :2, :]  # the face areas exactly as trimesh computes them
        area = np.sqrt((np.cross(e[:, 0], e[:, 1]) ** 2).sum(axis=1)) / 2.0
        face = rng.choice(len(area), size=n, p=area / area.sum())
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = tri[face]
        return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    line = polyline(params, 16 * resolution)
    seg = np.roll(line, -1, axis=0) - line
    length = np.linalg.norm(seg, axis=1)
    k = rng.choice(len(length), size=n, p=length / length.sum())
    u = rng.random(n)
    return line[k] + u[:, None] * seg[k]
