"""One octant of a superellipsoid's surface as flat triangles (a fixed, deterministic grid).

Shared by the surface area moments of the signatures (:mod:`shapelib.signature.moments`) and
the model side of the two-sided surface distance (:mod:`shapelib.fit_criterion`).
"""

from __future__ import annotations

import numpy as np


def octant_triangles(size: np.ndarray, eps: np.ndarray, n: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the first octant of a superellipsoid in its own frame.

    The grid is ``n`` x ``n`` in ``eta``, ``omega`` over [0, pi/2], each cell split into two
    triangles; the other octants are the axis sign flips of this one.

    Parameters
    ----------
    size : (3,) float
        Semi-axes ``a1, a2, a3`` (any length unit).
    eps : (2,) float
        Exponents ``eps1, eps2``.
    n : int >= 1
        Grid cells per angle.

    Returns
    -------
    tri : (2 * n**2, 3, 3) float
        Vertices of each triangle (same unit as ``size``).
    area : (2 * n**2,) float
        Their areas (unit squared).
    """
    a, e = np.asarray(size, float), np.asarray(eps, float)
    t = np.linspace(0.0, np.pi / 2, n + 1)
    cos, sin = np.cos(t), np.sin(t)
    cos[-1] = 0.0  # exactly: cos(pi/2) ** 0.1 would be 0.02, not 0
    ce, se = cos ** e[0], sin ** e[0]
    co, so = cos ** e[1], sin ** e[1]
    v = np.stack([a[0] * np.outer(ce, co), a[1] * np.outer(ce, so),
                  a[2] * np.outer(se, np.ones(n + 1))], axis=-1)  # (n+1, n+1, 3)
    p00, p01, p10, p11 = v[:-1, :-1], v[:-1, 1:], v[1:, :-1], v[1:, 1:]
    tri = np.concatenate([np.stack([p00, p01, p11], axis=-2).reshape(-1, 3, 3),
                          np.stack([p00, p11, p10], axis=-2).reshape(-1, 3, 3)])
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return tri, area
