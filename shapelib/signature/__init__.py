"""Pose-invariant, multi-resolution shape signatures: the vectors the index stores.

A signature is a 1-D float32 vector of fixed length per *signature space*; plain Euclidean
distance between two signatures of one space is the shape distance (every offset and weight is
built into the vector and fixed by the space's version).  Signatures are invariant to rotation,
translation, point order and sampling density, and to scale by default (the sizes are kept
apart in :func:`scale_features`).

Levels (coarse to fine)
-----------------------
Each space's vector is a sequence of levels, each a leading part of the next
(``signature_spaces()[name]["levels"]`` gives their end offsets):

``coarse``
    The plain superquadric *shape*: rotation invariants of the closed-form solid moments of
    the fitted model (orders 2 and 4).  Invariants of the surface itself, not of its
    parameters, so two parameter sets that draw (nearly) the same surface -- axis swaps,
    permutations at equal exponents, the square/diamond pi/4 pair (see
    :mod:`shapelib.canonical`) -- get (nearly) the same components, with no frame choice.
    The coarse block of every space of one dimension is the same function, so a coarse query
    matches fine entries on their leading components (for extended models it is computed from
    the representative superquadric: same sizes, exponents the mean of the exponent functions)
    -- except ``combined-3d-v2`` (the 3D default), whose coarse block is the same seven
    invariants of the fitted model's *surface* (area moments, integrated exactly over a fixed
    triangulation): on shapes that are no superquadric, fits of resampled copies land in
    different basins whose solids differ more than their surfaces, which the data pin down
    (bench_real's two-halves stability: within/between 0.085 against 0.140 for the solid).
``model`` (extended spaces only)
    The exponent functions resampled at fixed angles in the canonical frame and symmetrised
    over the frame's flip group, so fits with different numbers of control points compare.
``fine``
    The residual profile: how the data deviate from the fitted model.  With
    ``lr = log(|p| / r_model(p/|p|))`` the log radial ratio of each point (``(e1/2) log F``):
    4 quantiles of ``lr`` (5, 25, 75, 95 %), then per direction region the fraction of points
    (3D only), the mean and the RMS of ``lr``.  Regions are taken in the model frame, folded
    by the axis sign flips (the model's own symmetry): 3D has 7 (caps within 30 degrees of
    each size-sorted axis, three edge bands, the corner), 2D 6 sectors of 15 degrees.  Region
    statistics are blended smoothly across frame ambiguities (near-equal sizes, the pi/4
    square/diamond pair) so they stay continuous.  It needs the data:
    :func:`attach_residuals` (or ``signature(..., points=...)``) computes it and stores it in
    ``result.metrics["residual_profile"]``; a bare parameter set has residual zero (the model
    *is* the surface) and the model's own area fractions.

``exponent`` and ``curve`` (``extended-2d-v2``)
    Computed from the fitted parameters only (:mod:`.outline`): the log radius change the
    exponent function makes off the axes, and the normalised elliptic Fourier descriptors of
    the model's own curve.

``data`` (``superquadric-3d-v2``) and ``combined`` (``combined-3d-v1``, the 3D default)
    Fixed linear projections calibrated without labels on PSB training models: v2's of the
    41 cloud descriptors of :mod:`shapelib.descriptors`; the combined level's of everything
    at once (:func:`combined_raw`: the coarse invariants, the residual profile, the cloud
    descriptors and the D2 distance moments), on the directions that best separate
    different shapes from two fitted, posed, noisy halves of one shape
    (``tests/bench/calibrate_combined.py``).

``surface`` (``extended-3d-v2``)
    From the fitted parameters only: the cloud descriptors and distance moments of an
    area-weighted quadrature of the fitted model's own surface and the exponent functions at
    fixed angles, projected on the directions that are reproducible between extended fits of
    two halves of one shape (:mod:`.surface`, ``tests/bench/calibrate_extended3d.py``).

Standardisation: every component is ``weight * (raw - offset) / spread`` with constants of the
space version: coarse offsets and spreads are the mean and standard deviation over random
shapes (semi-axes log-uniform over a 4:1 range, exponents uniform in [0.1, 1.9]); fine ones
over reference collections of fits (3D: the PSB training split; 2D: the Momocs outlines; no
labels used).  The fine block has weight 1 in 3D and 0.5 in 2D.

Modules
-------
:mod:`.spaces` the registry (:class:`SignatureSpace`, :func:`get_space`,
:func:`signature_spaces`, :data:`DEFAULT_SPACES`, :func:`space_for`); :mod:`.outline` the
``extended-2d-v2`` levels; :mod:`.constants` the
names and standardisation constants of every space version; :mod:`.moments` the coarse level;
:mod:`.residuals` the fine level (:func:`residual_profile`); :mod:`.model` the dispatch on
fits and parameter sets and the extended model level (:func:`representative`).  This module
assembles the vectors; every public name is importable from ``shapelib.signature``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..params import SuperquadricParams
from .constants import (
    _FINE_KEEP,
    RESIDUAL_QUANTILES,
    _fine_names,
    _n_before_distances,
    _n_residual,
)
from .constants import DATA_WEIGHT as DATA_WEIGHT  # importable from here, as before the split
from .model import _is_extended, _model_level, _unpack, representative
from .moments import _coarse_raw_2d, _coarse_raw_3d, _surface_raw_3d
from .parts import is_parts as _is_parts
from .residuals import _model_profile, residual_profile
from .spaces import (
    DEFAULT_SPACES,
    SignatureSpace,
    get_space,
    signature_spaces,
    space_for,
)


def _fine_raw(params: SuperquadricParams, res: Any | None, points: Any | None,
              need: int = 0) -> np.ndarray:
    """The raw profile (residual entries, then in 3D the cloud descriptors and distances).

    A stored profile may end after the residual entries or after the cloud descriptors (fits
    stored before the later entries existed): ``need`` is how many leading entries the space
    reads (0: the residual entries).
    """
    if points is not None:
        return residual_profile(params, points)
    if res is not None:
        stored = res.metrics.get("residual_profile") if isinstance(res.metrics, dict) else None
        if stored is None and getattr(res, "points", None) is not None:
            # a plain fit keeps its points (and computes their profile once)
            memo = getattr(res, "profile_of_points", None)
            return memo(params) if memo is not None else residual_profile(params, res.points)
        if stored is not None:
            prof = np.asarray(stored, float)
            dim = params.dim
            sizes = {len(_fine_names(dim)), _n_before_distances(dim), _n_residual(dim)}
            least = max(need, _n_residual(dim))
            if prof.ndim != 1 or prof.size not in sizes or prof.size < least:
                raise InvalidParameterError(
                    f"metrics['residual_profile'] has {prof.size} entries; this space needs "
                    f"{least} (re-run attach_residuals with the points)")
            return prof
    return _model_profile(params)


def signature(obj: Any, space: str | None = None, *, points: Any = None) -> np.ndarray:
    """The signature vector of a fit (or of a parameter set) in a signature space.

    Parameters
    ----------
    obj : FitResult, SuperquadricParams or ExtendedParams
    space : str, optional
        Default :func:`space_for` ``(obj)``.  A plain space may be asked of an extended model
        (it then describes the representative superquadric), and an extended space of a
        plain one (constant exponent functions: the ``model`` level is zero).
    points : (N, d) array_like, optional
        The data the model was fitted to; the ``fine`` level (residual profile) is computed
        from them.  Without them a FitResult's stored ``metrics["residual_profile"]`` (see
        :func:`attach_residuals`) is used, and failing that the model's own surface (zero
        residual).  ``extended-3d-v2`` is a function of the parameters alone and does not
        read them.

    Returns
    -------
    (space dim,) float32
    """
    try:
        return _signature(obj, space, points)
    except np.linalg.LinAlgError as exc:  # a degenerate model (sizes spanning 1e300, ...)
        raise InvalidParameterError(
            f"signature of {type(obj).__name__}: the model is degenerate ({exc})") from None


def _signature(obj: Any, space: str | None, points: Any) -> np.ndarray:
    if _is_parts(obj):
        return _parts_signature(obj, space)
    params, res = _unpack(obj)
    name = space if space is not None else space_for(obj)
    spec = get_space(name)
    if spec.model == "parts":
        raise InvalidParameterError(
            f"space {name!r} describes multi-part fits (shapelib.decompose); got a "
            f"{type(obj).__name__}")
    if spec.spatial_dim != params.dim:
        raise InvalidParameterError(
            f"space {name!r} is {spec.spatial_dim}D but the model is {params.dim}D")
    rep = representative(params)
    dim = rep.dim
    coarse = _coarse_raw_3d(rep.size, rep.eps) if dim == 3 else _coarse_raw_2d(rep.size, rep.eps)
    if spec.name == "extended-2d-v2":  # parameters only: the model's own curve
        from .outline import outline_raw

        return _finish(spec, np.concatenate([coarse, outline_raw(params)]), obj)
    if spec.projection == "extended-3d-v2":  # the fitted surface only: points are not read
        from .surface import surface_level, surface_raw

        raw = np.concatenate([coarse, surface_level(surface_raw(params))])
        return _finish(spec, raw, obj)
    head = _surface_raw_3d(rep.size, rep.eps) if spec.coarse == "surface" else coarse
    if spec.projection == "combined-3d-v1":  # its combined level reads the solid invariants
        prof = _fine_raw(rep, res, points, need=len(_fine_names(dim)))
        raw = np.concatenate([head, _combined_level(_combined_input(coarse, prof))])
        return _finish(spec, raw, obj)
    if spec.projection is not None:
        prof = _fine_raw(rep, res, points, need=_n_before_distances(dim))
        raw = np.concatenate([coarse, _data_level(prof[_n_residual(dim):
                                                       _n_before_distances(dim)])])
        return _finish(spec, raw, obj)
    fine = _fine_raw(rep, res, points)[_FINE_KEEP[dim]]
    parts = [coarse]
    if spec.model == "extended":
        if _is_extended(params):
            parts.append(_model_level(params) + 0.0)
        else:
            parts.append(np.zeros(spec.levels["model"] - spec.levels["coarse"]))
    parts.append(fine)
    return _finish(spec, np.concatenate(parts), obj)


def _parts_signature(res: Any, space: str | None) -> np.ndarray:
    """The signature of a multi-part fit (:mod:`.parts`) in its ``superquadric-parts``
    space."""
    from .parts import model_level, model_samples, parts_level

    name = space if space is not None else space_for(res)
    spec = get_space(name)
    if spec.model != "parts" or spec.spatial_dim != res.dim:
        raise InvalidParameterError(
            f"a {res.dim}D multi-part fit has signatures in "
            f"superquadric-parts-{res.dim}d-v1 only, not {name!r}")
    canon = res.canonical()
    samples = model_samples(canon)
    blocks = [model_level(samples)] if "model" in spec.levels else []
    blocks.append(parts_level(canon, samples))
    return _finish(spec, np.concatenate(blocks), res)


def _data_level(desc: np.ndarray) -> np.ndarray:
    """The ``superquadric-3d-v2`` data level (25,): projected standardised descriptors."""
    from .. import _signature_v2 as c

    return ((desc - c.MEAN) / c.SPREAD) @ c.PROJECTION


def combined_raw(obj: Any, *, points: Any = None) -> np.ndarray:
    """The raw vector the ``combined-3d-v1`` level projects (3D; for its calibration).

    Returns
    -------
    (7 + 25 + 41 + 5,) float
        The coarse invariants, the residual profile, the cloud descriptors and the distance
        moments of the (representative) model and its data, unstandardised; the corner
        region's point fraction is left out (the seven fractions sum to 1, so it would make
        the within-shape covariance singular).
    """
    params, res = _unpack(obj)
    if params.dim != 3:
        raise InvalidParameterError(f"combined_raw needs a 3D model, got {params.dim}D")
    rep = representative(params)
    prof = _fine_raw(rep, res, points, need=len(_fine_names(3)))
    return _combined_input(_coarse_raw_3d(rep.size, rep.eps), prof)


def _combined_input(coarse: np.ndarray, prof: np.ndarray) -> np.ndarray:
    keep = np.array([n != "frac_corner" for n in _fine_names(3)])
    return np.concatenate([coarse, prof[keep]])


def _combined_level(raw: np.ndarray) -> np.ndarray:
    """The ``combined-3d-v1`` combined level: the whole raw vector (coarse invariants,
    residual profile, cloud descriptors, distance moments), standardised and projected."""
    from .. import _signature_combined as c

    return (((raw - c.MEAN) / c.SPREAD) @ c.PROJECTION) * c.WEIGHT


def _finish(spec: SignatureSpace, raw: np.ndarray, obj: Any) -> np.ndarray:
    vec = spec.weight * (raw - spec.offset) / spec.spread
    if not np.all(np.isfinite(vec)):
        raise InvalidParameterError(f"signature of {type(obj).__name__} is not finite")
    return vec.astype(np.float32)


#: The public name of :func:`signature` at the package level (``shapelib.signature`` is this
#: package): ``shapelib.signature_vector(result, space="superquadric-3d-v1")``.
signature_vector = signature


def attach_residuals(result: Any, points: Any) -> Any:
    """A copy of a FitResult whose ``metrics["residual_profile"]`` holds the raw profile.

    ``result.signature`` then includes the data's residual level without the points.
    """
    from dataclasses import replace

    params, res = _unpack(result)
    if res is None:
        raise InvalidParameterError("attach_residuals needs a FitResult")
    prof = residual_profile(representative(params), points)
    return replace(res, metrics={**res.metrics, "residual_profile": prof.tolist(),
                                 "residual_profile_version": 1})


def scale_features(obj: Any) -> dict[str, Any]:
    """Size information left out of the scale-invariant signature.

    Returns
    -------
    dict
        ``log_size``: (d,) float, log semi-axes sorted in decreasing order (world units);
        ``log_volume_root``: ``log(V^(1/d))`` of the (representative) model, world units.
    """
    from ..superquadric import volume

    params, _ = _unpack(obj)
    rep = representative(params)
    return {"log_size": np.sort(np.log(rep.size))[::-1].tolist(),
            "log_volume_root": float(np.log(volume(rep)) / rep.dim)}


def coarse(sig: np.ndarray, space: str) -> np.ndarray:
    """The coarse (plain superquadric shape) leading part of a signature of ``space``."""
    return np.asarray(sig)[: get_space(space).levels["coarse"]]


__all__ = [
    "DEFAULT_SPACES",
    "RESIDUAL_QUANTILES",
    "SignatureSpace",
    "attach_residuals",
    "coarse",
    "combined_raw",
    "get_space",
    "representative",
    "residual_profile",
    "scale_features",
    "signature",
    "signature_spaces",
    "signature_vector",
    "space_for",
]
