"""Synthetic unions of known superquadrics for the decomposition tests."""

from __future__ import annotations

import numpy as np

from shapelib import superquadric as sq
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation


def _p(size, eps, centre, rot=None) -> SuperquadricParams:
    d = len(size)
    return SuperquadricParams(size=size, eps=eps, rotation=np.eye(d) if rot is None else rot,
                              translation=centre)


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Unions of 2-5 parts (object frame): well separated, touching or slightly overlapping.
UNIONS_3D: dict[str, list[SuperquadricParams]] = {
    "snowman": [_p((1.0, 1.0, 1.0), (1.0, 1.0), (0, 0, 0)),
                _p((0.6, 0.6, 0.6), (1.0, 1.0), (0, 0, 1.5))],
    "hammer": [_p((0.25, 0.25, 1.6), (1.0, 1.0), (0, 0, 0)),
               _p((1.0, 0.35, 0.35), (0.2, 0.2), (0, 0, 1.85))],
    "tee3": [_p((1.5, 0.4, 0.4), (0.3, 0.3), (0, 0, 0)),
             _p((0.4, 0.4, 1.2), (0.3, 1.0), (-1.1, 0, -1.55)),
             _p((0.4, 0.4, 1.2), (0.3, 1.0), (1.1, 0, -1.55))],
    "star4": [_p((0.8, 0.8, 0.8), (0.4, 0.4), (0, 0, 0)),
              _p((1.0, 0.3, 0.3), (1.0, 1.0), (1.7, 0, 0)),
              _p((0.3, 1.0, 0.3), (1.0, 1.0), (0, 1.7, 0)),
              _p((0.3, 0.3, 1.0), (1.0, 1.0), (0, 0, 1.7))],
    "table5": [_p((1.6, 1.0, 0.15), (0.2, 0.2), (0, 0, 0)),
               _p((0.15, 0.15, 0.8), (0.5, 1.0), (1.3, 0.75, -0.9)),
               _p((0.15, 0.15, 0.8), (0.5, 1.0), (-1.3, 0.75, -0.9)),
               _p((0.15, 0.15, 0.8), (0.5, 1.0), (1.3, -0.75, -0.9)),
               _p((0.15, 0.15, 0.8), (0.5, 1.0), (-1.3, -0.75, -0.9))],
}

UNIONS_2D: dict[str, list[SuperquadricParams]] = {
    "ell2": [_p((1.5, 0.4), (0.5,), (0, 0)), _p((0.4, 1.2), (0.5,), (1.1, 1.55))],
    "tee3": [_p((1.5, 0.4), (0.3,), (0, 0)), _p((0.4, 1.2), (1.0,), (-1.1, -1.55)),
             _p((0.4, 1.2), (1.0,), (1.1, -1.55))],
}


def union_cloud(parts: list[SuperquadricParams], n: int, seed: int, noise: float = 0.0
                ) -> tuple[np.ndarray, list[SuperquadricParams]]:
    """``n`` points on the boundary of the union in a random pose, and the posed parts.

    Each part's surface is sampled in proportion to its area (perimeter in 2D); samples
    inside another part are dropped.  ``noise`` is Gaussian, a fraction of the largest size.
    """
    rng = np.random.default_rng(seed)
    d = parts[0].dim
    rot = random_rotation(rng, d)
    shift = rng.normal(0.0, 1.0, d)
    posed = [p.replace(rotation=rot @ p.rotation, translation=rot @ p.translation + shift)
             for p in parts]
    pools = []
    for k, p in enumerate(posed):
        s = sq.sample_surface(p, 4 * n, seed=int(rng.integers(2**31)))
        keep = np.ones(len(s), bool)
        for j, q in enumerate(posed):
            if j != k:
                keep &= sq.inside_outside(q, s) >= 1.0
        pools.append(s[keep])
    sizes = np.array([len(s) for s in pools], float)
    share = sizes / sizes.sum()
    counts = np.floor(share * n).astype(int)
    counts[np.argmax(counts)] += n - counts.sum()
    pts = np.vstack([s[rng.choice(len(s), c, replace=False)] for s, c in zip(pools, counts,
                                                                             strict=True)])
    if noise:
        scale = max(float(np.max(p.size)) for p in parts)
        pts = pts + rng.normal(0.0, noise * scale, pts.shape)
    return pts[rng.permutation(n)], posed
