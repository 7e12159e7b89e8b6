"""Surface-noise and stray-point estimates of a cloud: what a fit compares its residuals to."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import _kernels


def sparse_points(x: np.ndarray, k: int = 8, ratio: float = 2.0,
                  dk: np.ndarray | None = None) -> np.ndarray:
    """Points in sparse neighbourhoods: stray points off a sampled surface, (N,) bool.

    A surface sample's k-th neighbour lies within a distance that scales like the square
    root of k / (surface density); a stray point in the surrounding volume is several times
    farther from its k-th neighbour.  Points farther than ``ratio`` times the median are
    flagged.
    """
    if dk is None:  # else: the k-th neighbour distances (N,), already computed
        dk = cKDTree(x).query(x, k + 1)[0][:, -1]
    return dk > ratio * np.median(dk)


def heavy_tailed(d: np.ndarray) -> bool:
    """True when residuals ``d`` (N,) have more far points than Gaussian noise would explain:
    over 0.5% beyond 6 robust standard deviations (MAD)."""
    mad = 1.4826 * np.median(np.abs(d - np.median(d)))
    scale = max(mad, 1e-4)
    return float(np.mean(np.abs(d) > 6.0 * scale)) > 0.005


def local_noise(x: np.ndarray, rng: np.random.Generator, k: int = 12, m: int = 150,
                nb: np.ndarray | None = None) -> float:
    """Robust estimate of the surface noise: distances of points to their neighbours' plane.

    For ``m`` seeded sample points, the RMS distance of the ``k`` nearest neighbours to their
    best-fit plane (line in 2D); the median over the samples.  Curvature adds a little, which
    only makes the estimate conservative.
    """
    if len(x) <= k:  # too few points for a neighbourhood: no evidence of low noise
        return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1)))) if len(x) else 1.0
    idx = np.arange(len(x)) if len(x) <= m else rng.choice(len(x), m, replace=False)
    if nb is None:  # else: the k nearest neighbours (self first) of every point, (N, >= k)
        _, nb_pick = cKDTree(x).query(x[idx], k)
    else:
        nb_pick = nb[idx, :k]
    lam = _plane_variance(x, nb_pick)
    return float(np.sqrt(np.median(np.maximum(lam, 0.0))))


def _plane_variance(x: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """Smallest covariance eigenvalue (M,) of each neighbourhood ``x[nb[i]]``, nb (M, k)."""
    if nb.size and (nb.min() < 0 or nb.max() >= len(x)):  # the kernel does not bounds-check
        raise IndexError(f"neighbour indices must lie in [0, {len(x)}), got "
                         f"{int(nb.min())}..{int(nb.max())}")
    if _kernels.enabled() and x.shape[1] in (2, 3):  # one compiled pass, closed-form roots
        out = np.empty(len(nb))
        _kernels.plane_variance(np.ascontiguousarray(x, dtype=float),
                                np.ascontiguousarray(nb, dtype=np.intp), out)
        return out
    nbr = x[nb]
    nbr = nbr - nbr.mean(axis=1, keepdims=True)
    cov = (nbr.transpose(0, 2, 1) @ nbr) / nbr.shape[1]  # (m, d, d); matmul, not einsum
    return np.linalg.eigvalsh(cov)[:, 0]



__all__ = ["heavy_tailed", "local_noise", "sparse_points"]
