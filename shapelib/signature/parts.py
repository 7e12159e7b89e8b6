"""Signatures of multi-part fits (:func:`shapelib.decompose`): the ``superquadric-parts`` spaces.

Computed from the fitted parts alone (no statistic of the data points enters):

``model``
    The shape of the fitted abstraction itself.  The union of the parts is sampled
    (:data:`MODEL_SAMPLES` points, seed 0, in the whole's canonical frame and canonical part
    order, so the same parts always give the same samples) and described by the
    pose-invariant cloud descriptors of :mod:`shapelib.descriptors`, standardised and
    projected exactly as the data level of ``superquadric-3d-v2``.  These are functions of
    the parameters: two scans are compared through their fitted models, and a surface that
    two decompositions draw alike (one part or two, split here or there) gets alike
    components, with no part matching.
``parts`` (3D and 2D)
    The part set: the effective number of parts (``exp`` of the volume shares' entropy, as a
    log), the four largest volume shares, and volume-weighted means of each part's log
    elongations, exponents, and of the distance of its centre from the union's centroid
    (in units of the union's RMS radius).  Permutation-invariant by construction.

Both blocks are rotation, translation, scale and point-order invariant.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidParameterError

#: Samples of the union surface behind the ``model`` level (its sampling noise is the only
#: thing that moves it for fixed parts; 8192 keeps that well below the between-shape spread).
MODEL_SAMPLES = 8192
#: Volume shares listed in the ``parts`` level (padded with zeros).
N_SHARES = 4

#: Fixed units of the ``parts`` level (a change of one is of the order of a visible
#: difference): log part count, volume share, log elongation, exponent, centre distance.
_UNIT_LOG_COUNT = 0.5
_UNIT_SHARE = 0.25
_UNIT_ELONG = 0.5
_UNIT_EPS = 0.5
_UNIT_DIST = 0.3


def part_names(dim: int) -> list[str]:
    """Component names of the ``parts`` level."""
    elong = ["elong_21", "elong_31"] if dim == 3 else ["elong_21"]
    eps = ["eps1", "eps2"] if dim == 3 else ["eps"]
    return (["log_effective_parts"] + [f"share_{k + 1}" for k in range(N_SHARES)]
            + [f"mean_{n}" for n in elong + eps] + ["mean_centre_distance"])


def part_units(dim: int) -> np.ndarray:
    """Spreads of the ``parts`` level (see the ``_UNIT_*`` constants)."""
    n_el = 2 if dim == 3 else 1
    n_ep = 2 if dim == 3 else 1
    return np.concatenate([[_UNIT_LOG_COUNT], np.full(N_SHARES, _UNIT_SHARE),
                           np.full(n_el, _UNIT_ELONG), np.full(n_ep, _UNIT_EPS), [_UNIT_DIST]])


def is_parts(obj: Any) -> bool:
    """Whether ``obj`` is a multi-part fit (a :class:`~shapelib.parts.PartsResult`)."""
    return getattr(obj, "model", None) == "parts" and hasattr(obj, "parts")


def _plain(params: Any) -> Any:
    from .model import representative

    return representative(params)


def model_samples(canon: Any) -> np.ndarray:
    """(MODEL_SAMPLES, d) samples of the union of a canonical multi-part fit's parts."""
    return canon.sample_surface(MODEL_SAMPLES, seed=0)


def parts_level(res: Any, samples: np.ndarray) -> np.ndarray:
    """The raw ``parts`` level of a multi-part fit (see the module docstring); ``samples``
    are :func:`model_samples` of the same parts, in the same frame."""
    shares = np.array([float(p.volume_share) for p in res.parts])
    total = shares.sum()
    if not np.isfinite(total) or total <= 0:
        raise InvalidParameterError("the parts' volume shares do not sum to a positive number")
    w = shares / total
    nz = w[w > 0]
    log_count = float(-(nz * np.log(nz)).sum())  # log of exp(entropy)
    top = np.zeros(N_SHARES)
    s = np.sort(w)[::-1][:N_SHARES]
    top[: len(s)] = s
    centre = samples.mean(axis=0)
    rms = float(np.sqrt(np.mean(np.sum((samples - centre) ** 2, axis=1))))
    elong, eps, dist = [], [], []
    for p in res.parts:
        q = _plain(p.params)
        a = np.sort(np.asarray(q.size, float))[::-1]
        elong.append(np.log(a[1:] / a[0]))
        eps.append(np.asarray(q.eps, float))
        dist.append(float(np.linalg.norm(np.asarray(q.translation) - centre)) / rms)
    return np.concatenate([[log_count], top, w @ np.array(elong), w @ np.array(eps),
                           [w @ np.array(dist)]])


def model_level(samples: np.ndarray) -> np.ndarray:
    """The raw ``model`` level: descriptors of the union's samples (3D only)."""
    from .. import _signature_v2 as c
    from ..descriptors import cloud_descriptors

    return ((cloud_descriptors(samples) - c.MEAN) / c.SPREAD) @ c.PROJECTION


__all__ = ["MODEL_SAMPLES", "N_SHARES", "is_parts", "model_level", "model_samples",
           "part_names", "part_units", "parts_level"]
