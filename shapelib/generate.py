"""Synthetic specimens: the method's "random curve generator", in 2D and 3D."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InvalidParameterError
from .params import SuperquadricParams
from .rotation import random_rotation
from .superquadric import sample_surface


def random_pose(rng: np.random.Generator, dim: int, spread: float = 1.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """A uniformly random rotation (dim, dim) and a translation (dim,) ~ N(0, spread^2)."""
    return random_rotation(rng, dim), rng.normal(0.0, spread, dim)


def corrupt(points: np.ndarray, rng: np.random.Generator, *, noise: float, outliers: float,
            scale: float) -> np.ndarray:
    """Add Gaussian noise and replace a fraction of points by uniform outliers.

    Parameters
    ----------
    points : (N, d) float
    noise : float
        Gaussian standard deviation as a fraction of ``scale``.
    outliers : float in [0, 1)
        Fraction of the N points replaced by points uniform in a box 1.5x the clean cloud's
        axis-aligned bounding box (same centre).
    scale : float
        Length that ``noise`` is relative to (the largest semi-axis).
    """
    out = points + rng.normal(0.0, noise * scale, points.shape) if noise > 0 else points.copy()
    k = int(round(outliers * len(points)))
    if k:
        lo, hi = points.min(axis=0), points.max(axis=0)
        mid, half = (lo + hi) / 2, 0.75 * (hi - lo)
        idx = rng.choice(len(points), k, replace=False)
        out[idx] = rng.uniform(mid - half, mid + half, (k, points.shape[1]))
    return out


def generate_with_truth(model: str = "superquadric", *, size: Any = (1.0, 0.7, 0.5),
                        eps: Any = (1.0, 1.0), n: int = 2000, noise: float = 0.0,
                        outliers: float = 0.0, partial: bool = False, pose: str = "random",
                        seed: int = 0) -> tuple[np.ndarray, SuperquadricParams]:
    """A synthetic cloud and the true model behind it.

    Parameters
    ----------
    model : {"superquadric", "superellipse"}
        3D or 2D (``size`` must then have 3 or 2 entries).
    size, eps : sequences
        Semi-axes and exponents of the true model.
    n : int
        Number of points returned.
    noise, outliers : float
        See :func:`corrupt`; noise is relative to the largest semi-axis.
    partial : bool
        Keep only the half of the surface on one side of a random plane through the centre
        (a half-cut partial view); still ``n`` points.
    pose : {"random", "identity"}
        Random rotation and translation, or the object frame.
    seed : int
        Seed of every random choice.

    Returns
    -------
    points : (n, d) float
    truth : SuperquadricParams
    """
    if model not in ("superquadric", "superellipse"):
        raise InvalidParameterError(
            f"model must be 'superquadric' or 'superellipse', got {model!r}")
    dim = 3 if model == "superquadric" else 2
    size = np.asarray(size, float).ravel()
    eps = np.atleast_1d(np.asarray(eps, float)).ravel()
    if size.size != dim:
        raise InvalidParameterError(f"size needs {dim} values for model {model!r}, got {size.size}")
    if pose not in ("random", "identity"):
        raise InvalidParameterError(f"pose must be 'random' or 'identity', got {pose!r}")
    if not 0 <= outliers < 1:
        raise InvalidParameterError(f"outliers must be in [0, 1), got {outliers}")
    if noise < 0:
        raise InvalidParameterError(f"noise must be >= 0, got {noise}")
    if n < 1:
        raise InvalidParameterError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    rot, tr = random_pose(rng, dim) if pose == "random" else (np.eye(dim), np.zeros(dim))
    truth = SuperquadricParams(size=size, eps=eps, rotation=rot, translation=tr)
    if partial:
        normal = rng.normal(size=dim)
        normal /= np.linalg.norm(normal)
        pts = sample_surface(truth, 3 * n, seed=int(rng.integers(2**31)))
        keep = (pts - tr) @ normal > 0
        pts = pts[keep][:n]
        while len(pts) < n:  # pragma: no cover - only for extreme seeds
            more = sample_surface(truth, 3 * n, seed=int(rng.integers(2**31)))
            pts = np.vstack([pts, more[(more - tr) @ normal > 0]])[:n]
    else:
        pts = sample_surface(truth, n, seed=int(rng.integers(2**31)))
    pts = corrupt(pts, rng, noise=noise, outliers=outliers, scale=float(size.max()))
    return pts, truth


def generate(model: str = "superquadric", **kwargs: Any) -> np.ndarray:
    """A synthetic cloud (n, d); see :func:`generate_with_truth` for the arguments."""
    return generate_with_truth(model, **kwargs)[0]
