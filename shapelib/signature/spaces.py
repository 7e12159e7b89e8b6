"""The registry of signature spaces: their names, versions, components and standardisation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from .constants import (
    _COARSE_NAMES,
    _COARSE_OFFSET,
    _COARSE_SPREAD,
    _ETA_SAMPLES,
    _EXPONENT_UNIT,
    _FINE_KEEP,
    _FINE_OFFSET,
    _FINE_SPREAD,
    _FINE_WEIGHT,
    _N_DATA,
    _OMEGA_SAMPLES,
    _THETA_SAMPLES,
    DATA_WEIGHT,
    EXTENDED_V2_COARSE_WEIGHT,
    PARTS_WEIGHT,
    _fine_names,
)
from .model import _is_extended, _unpack


@dataclass(frozen=True)
class SignatureSpace:
    """A named, versioned signature space.

    Attributes
    ----------
    name : str
        E.g. ``"superquadric-3d-v1"``.
    version : int
    model : str
        ``"superquadric"``, ``"superellipse"`` or ``"extended"``.
    spatial_dim : int
    components : tuple of str
        One name per vector component.
    description : str
    levels : dict of str -> int
        End offset of each level (``coarse``, [``model``,] ``fine``).
    offset, spread, weight : (dim,) float
        Standardisation ``weight * (raw - offset) / spread``.
    projection : str, optional
        Name of the fixed linear map that makes the level after ``coarse``: the cloud
        descriptors' ``data`` level (``"superquadric-3d-v2"``: :mod:`shapelib._signature_v2`)
        or the ``combined`` level of everything (``"combined-3d-v1"``:
        :mod:`shapelib._signature_combined`).
    coarse : {"solid", "surface"}
        What the coarse invariants are of: the fitted model's solid (v1 spaces) or its
        surface (area moments, ``combined-3d-v2``: see
        :func:`shapelib.signature.moments._surface_raw_3d`).
    """

    name: str
    version: int
    model: str
    spatial_dim: int
    components: tuple[str, ...]
    description: str
    levels: dict[str, int]
    offset: np.ndarray = field(repr=False)
    spread: np.ndarray = field(repr=False)
    weight: np.ndarray = field(repr=False)
    projection: str | None = None
    coarse: str = "solid"

    @property
    def dim(self) -> int:
        """Vector length."""
        return len(self.components)

    def public(self) -> dict[str, Any]:
        """The JSON-ready description listed by :func:`signature_spaces`."""
        return {"name": self.name, "dim": self.dim, "version": self.version,
                "model": self.model, "spatial_dim": self.spatial_dim,
                "components": list(self.components), "description": self.description,
                "levels": dict(self.levels)}


def _build_spaces() -> dict[str, SignatureSpace]:
    spaces: dict[str, SignatureSpace] = {}
    for dim, model in ((3, "superquadric"), (2, "superellipse")):
        cn = _COARSE_NAMES[dim]
        keep = _FINE_KEEP[dim]
        fn = [_fine_names(dim)[i] for i in keep]
        k0 = len(cn)
        off = np.concatenate([_COARSE_OFFSET[dim], _FINE_OFFSET[dim][keep]])
        spr = np.concatenate([_COARSE_SPREAD[dim], _FINE_SPREAD[dim][keep]])
        wt = np.concatenate([np.ones(k0), np.full(len(fn), _FINE_WEIGHT[dim])])
        plain = SignatureSpace(
            name=f"{model}-{dim}d-v1", version=1, model=model, spatial_dim=dim,
            components=tuple(cn + fn),
            description=(
                f"Plain {model} ({dim}D). coarse: {k0} rotation invariants of the fitted "
                "model's solid moments (scale-free); fine: the residual profile of the data "
                "about the model (quantiles of the log radial ratio, and "
                + ("the fraction of points, " if dim == 3 else "")
                + "the mean and RMS log radial ratio per direction region). Each component "
                "standardised; Euclidean distance is the shape distance."),
            levels={"coarse": k0, "fine": k0 + len(fn)}, offset=off, spread=spr, weight=wt)
        spaces[plain.name] = plain
        if dim == 3:
            mn = ([f"f_eta_{int(round(np.degrees(t)))}" for t in _ETA_SAMPLES]
                  + [f"g_omega_{int(round(np.degrees(t)))}" for t in _OMEGA_SAMPLES])
        else:
            mn = [f"g_theta_{int(round(np.degrees(t)))}" for t in _THETA_SAMPLES]
        km = len(mn)
        ext = SignatureSpace(
            name=f"extended-{dim}d-v1", version=1, model="extended", spatial_dim=dim,
            components=tuple(cn + mn + fn),
            description=(
                f"Extended superquadric ({dim}D). coarse: as {plain.name}, computed from the "
                "representative superquadric (the fit's sizes, exponents the mean of the "
                "exponent functions); model: the exponent functions minus their mean, "
                "resampled at fixed folded angles and averaged over the frame's flip group, "
                f"in units of {_EXPONENT_UNIT}; fine: as {plain.name}, about the "
                "representative superquadric."),
            levels={"coarse": k0, "model": k0 + km, "fine": k0 + km + len(fn)},
            offset=np.concatenate([_COARSE_OFFSET[dim], np.zeros(km), off[k0:]]),
            spread=np.concatenate([_COARSE_SPREAD[dim], np.full(km, _EXPONENT_UNIT),
                                   spr[k0:]]),
            weight=np.concatenate([np.ones(k0 + km), wt[k0:]]))
        spaces[ext.name] = ext
    for extra in (_build_v2(), _build_combined(), _build_combined_v2(), _build_parts(3),
                  _build_parts(2), _build_extended_v2()):
        spaces[extra.name] = extra
    from .outline import build_space  # extended-2d-v2: the fitted curve's own descriptors

    v2d = build_space(SignatureSpace, _COARSE_NAMES[2], _COARSE_OFFSET[2], _COARSE_SPREAD[2])
    spaces[v2d.name] = v2d
    for s in spaces.values():
        for arr in (s.offset, s.spread, s.weight):
            arr.setflags(write=False)
    return spaces


def _build_v2() -> SignatureSpace:
    """``superquadric-3d-v2``: the v1 coarse level, then the projected cloud descriptors."""
    cn = _COARSE_NAMES[3]
    k0 = len(cn)
    dn = [f"shape_{k:02d}" for k in range(_N_DATA)]
    return SignatureSpace(
        name="superquadric-3d-v2", version=2, model="superquadric", spatial_dim=3,
        components=tuple(cn + dn),
        description=(
            f"Plain superquadric (3D). coarse: the {k0} rotation invariants of the fitted "
            "model's solid moments, exactly as superquadric-3d-v1; data: "
            f"{_N_DATA} linear combinations of 41 pose-invariant descriptors of the points "
            "themselves (moment invariants of orders 2-4, spherical-harmonic energies of "
            "the directions from the centroid, radial moments; shapelib.descriptors), "
            "standardised and projected on the directions that best separate different "
            "shapes from resampled copies of one shape (no labels used), ordered by that "
            f"ratio and weighted {DATA_WEIGHT:g}. The residual profile is not used: on "
            "real collections the fit's basin, hence the profile, moves with the input's "
            "orientation and sampling."),
        levels={"coarse": k0, "data": k0 + _N_DATA},
        offset=np.concatenate([_COARSE_OFFSET[3], np.zeros(_N_DATA)]),
        spread=np.concatenate([_COARSE_SPREAD[3], np.ones(_N_DATA)]),
        weight=np.concatenate([np.ones(k0), np.full(_N_DATA, DATA_WEIGHT)]),
        projection="superquadric-3d-v2")


def _build_extended_v2() -> SignatureSpace:
    """``extended-3d-v2``: the v1 coarse level, then the fitted surface's projected
    descriptors (:mod:`.surface`)."""
    from .. import _signature_extended3d as c

    cn = _COARSE_NAMES[3]
    k0, ks = len(cn), int(c.PROJECTION.shape[1])
    return SignatureSpace(
        name="extended-3d-v2", version=2, model="extended", spatial_dim=3,
        components=tuple(cn + [f"surface_{k:02d}" for k in range(ks)]),
        description=(
            "Extended superquadric (3D), from the fitted parameters only. coarse: the "
            f"{k0} rotation invariants of the representative superquadric, as "
            "extended-3d-v1; surface: "
            f"{ks} linear combinations of {c.PROJECTION.shape[0]} raw entries (the 41 cloud "
            "descriptors and 5 distance moments of an area-weighted quadrature of the fitted "
            "model's own surface, and the exponent functions at fixed folded angles; "
            "shapelib.signature.surface), standardised and projected on the directions that "
            "best separate different PSB models from extended fits of two posed, noisy "
            "halves of one model (no labels used; tests/bench/calibrate_extended3d.py)."),
        levels={"coarse": k0, "surface": k0 + ks},
        offset=np.concatenate([_COARSE_OFFSET[3], np.zeros(ks)]),
        spread=np.concatenate([_COARSE_SPREAD[3], np.ones(ks)]),
        weight=np.concatenate([np.full(k0, EXTENDED_V2_COARSE_WEIGHT), np.ones(ks)]),
        projection="extended-3d-v2")


def _build_parts(dim: int) -> SignatureSpace:
    """``superquadric-parts-{dim}d-v1``: multi-part fits (:mod:`.parts`)."""
    from .parts import part_names, part_units

    pn = part_names(dim)
    kp = len(pn)
    if dim == 3:
        mn = [f"model_{k:02d}" for k in range(_N_DATA)]
        km = len(mn)
        return SignatureSpace(
            name="superquadric-parts-3d-v1", version=1, model="parts", spatial_dim=3,
            components=tuple(mn + pn),
            description=(
                "Multi-part fit (shapelib.decompose), from the fitted parts only. model: "
                f"the {km} projected cloud descriptors of superquadric-3d-v2's data level, "
                "computed on samples of the union of the fitted parts (not of the data); "
                "parts: the effective number of parts, the largest volume shares and "
                "volume-weighted part elongations, exponents and centre distances."),
            levels={"model": km, "parts": km + kp},
            offset=np.zeros(km + kp),
            spread=np.concatenate([np.ones(km), part_units(3)]),
            weight=np.concatenate([np.full(km, DATA_WEIGHT), np.full(kp, PARTS_WEIGHT)]))
    return SignatureSpace(
        name="superquadric-parts-2d-v1", version=1, model="parts", spatial_dim=2,
        components=tuple(pn),
        description=(
            "Multi-part fit (shapelib.decompose) of an outline, from the fitted parts only: "
            "the effective number of parts, the largest volume shares and volume-weighted "
            "part elongations, exponents and centre distances."),
        levels={"parts": kp}, offset=np.zeros(kp), spread=part_units(2),
        weight=np.full(kp, PARTS_WEIGHT))


def _build_combined() -> SignatureSpace:
    """``combined-3d-v1``: the v1 coarse level, then one projection of everything."""
    from .. import _signature_combined as c

    cn = _COARSE_NAMES[3]
    k0, km = len(cn), int(c.PROJECTION.shape[1])
    return SignatureSpace(
        name="combined-3d-v1", version=1, model="superquadric", spatial_dim=3,
        components=tuple(cn + [f"mix_{k:02d}" for k in range(km)]),
        description=(
            f"Plain superquadric (3D), fitted parameters and point-cloud descriptors together. "
            f"coarse: the {k0} rotation invariants of the fitted model's solid moments, "
            "exactly as superquadric-3d-v1; combined: "
            f"{km} linear combinations of {c.PROJECTION.shape[0]} raw entries (those "
            "coarse invariants, the residual profile of the data about the fitted model "
            "less the corner's point fraction), the 41 cloud descriptors of "
            "superquadric-3d-v2 and 5 moments of the pairwise "
            "distances; shapelib.signature.combined_raw), standardised over the PSB "
            "training models and projected on the directions that best separate different "
            "shapes from two posed, noisy halves of one shape, each half fitted on its own "
            "(no labels used), ordered by that ratio, unit within-shape variance, weighted "
            "(ratio / ratio_1) ** -0.125 (tests/bench/calibrate_combined.py)."),
        levels={"coarse": k0, "combined": k0 + km},
        offset=np.concatenate([_COARSE_OFFSET[3], np.zeros(km)]),
        spread=np.concatenate([_COARSE_SPREAD[3], np.ones(km)]),
        weight=np.ones(k0 + km),
        projection="combined-3d-v1")


def _build_combined_v2() -> SignatureSpace:
    """``combined-3d-v2``: surface-moment coarse level, then combined-3d-v1's combined level."""
    from .. import _signature_surface as s

    v1 = _build_combined()
    k0 = int(v1.levels["coarse"])
    km = v1.dim - k0
    return SignatureSpace(
        name="combined-3d-v2", version=2, model="superquadric", spatial_dim=3,
        components=tuple([f"surface_{n}" for n in _COARSE_NAMES[3]]
                         + list(v1.components[k0:])),
        description=(
            f"Plain superquadric (3D). coarse: the {k0} rotation invariants of "
            "combined-3d-v1's coarse level, of the fitted model's surface (area moments, "
            "orders 2 and 4) instead of its solid: still a function of the fitted parameters "
            "only, but one the data pin down wherever the model fits them (the data's own "
            "samples have the same expectations), so near-tied fits of a shape that is no "
            "superquadric get near-equal coarse vectors; standardised over random "
            "superquadrics (tests/bench/calibrate_surface_coarse.py). combined: "
            f"combined-3d-v1's {km} components, unchanged."),
        levels={"coarse": k0, "combined": k0 + km},
        offset=np.concatenate([s.OFFSET, np.zeros(km)]),
        spread=np.concatenate([s.SPREAD, np.ones(km)]),
        weight=np.ones(k0 + km),
        projection="combined-3d-v1", coarse="surface")


_SPACES: dict[str, SignatureSpace] | None = None


def _spaces() -> dict[str, SignatureSpace]:
    global _SPACES
    if _SPACES is None:
        _SPACES = _build_spaces()
    return _SPACES


def signature_spaces() -> dict[str, dict[str, Any]]:
    """Every signature space: name -> {"name", "dim", "version", "model", "spatial_dim",
    "components", "description", "levels"}."""
    return {name: s.public() for name, s in sorted(_spaces().items())}


def get_space(name: str) -> SignatureSpace:
    """The :class:`SignatureSpace` called ``name``."""
    try:
        return _spaces()[name]
    except KeyError:
        raise InvalidParameterError(
            f"space must be one of {', '.join(sorted(_spaces()))}; got {name!r}") from None


#: Default space of plain fits per dimension: the one that scores best on real specimens.
#: 3D: combined-3d-v2, combined-3d-v1 with the coarse level of the fitted surface instead of
#: the solid (v1: 59 primate molars, leave-one-out genus NN 0.949 against 0.881 for
#: superquadric-3d-v2 and 0.847 for -v1; PSB train NN 0.579; bench_signature's molars and psb
#: sections, tests/bench/results/signature.json); v2's coarse level is the more stable under
#: resampling (bench_real's stability section).
DEFAULT_SPACES = {3: "combined-3d-v2", 2: "superellipse-2d-v1"}


def space_for(obj: Any) -> str:
    """Name of the default signature space of a fit result or parameter set."""
    from .parts import is_parts

    if is_parts(obj):
        return f"superquadric-parts-{int(obj.dim)}d-v1"
    params, res = _unpack(obj)
    extended = _is_extended(params) or (res is not None and res.model == "extended")
    dim = int(params.dim)
    if extended:
        return f"extended-{dim}d-v1"
    return DEFAULT_SPACES[dim]
