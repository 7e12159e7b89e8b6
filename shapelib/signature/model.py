"""What a signature is of: fit results and parameter sets, and the extended ``model`` level."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..params import SuperquadricParams
from .constants import _ETA_SAMPLES, _OMEGA_SAMPLES, _THETA_SAMPLES


def _unpack(obj: Any) -> tuple[Any, Any | None]:
    """(params, result-or-None) of a FitResult, SuperquadricParams or ExtendedParams."""
    if hasattr(obj, "params") and hasattr(obj, "model"):
        return obj.params, obj
    if isinstance(obj, SuperquadricParams) or _is_extended(obj):
        return obj, None
    raise InvalidParameterError(
        "expected a FitResult, SuperquadricParams or ExtendedParams, got "
        f"{type(obj).__name__}")


def _is_extended(params: Any) -> bool:
    if isinstance(params, SuperquadricParams):
        return False
    return callable(getattr(params, "eps_theta", None)) or callable(
        getattr(params, "eps_eta", None))


def representative(params: Any) -> SuperquadricParams:
    """The plain superquadric standing for an extended model (itself for a plain one).

    Same sizes and pose; exponents the means of the exponent functions over their domains
    (65 equally spaced samples of ``eta`` in [-pi/2, pi/2], 128 of ``omega`` / ``theta``
    in [-pi, pi)), clipped to [0.1, 1.9].
    """
    if isinstance(params, SuperquadricParams):
        return params
    eta = np.linspace(-np.pi / 2, np.pi / 2, 65)
    om = np.linspace(-np.pi, np.pi, 128, endpoint=False)
    if params.dim == 3:
        eps = [float(np.mean(params.eps_eta(eta))), float(np.mean(params.eps_omega(om)))]
    else:
        eps = [float(np.mean(params.eps_theta(om)))]
    return SuperquadricParams(size=params.size, eps=np.clip(eps, 0.1, 1.9),
                              rotation=params.rotation, translation=params.translation)


def _model_level(params: Any) -> np.ndarray:
    """Exponent functions minus their mean at fixed folded angles, flip-group averaged.

    The canonical frame leaves the flips ``eta -> -eta``, ``omega -> -omega``,
    ``omega -> pi - omega`` (and their products) free, so each sample is the mean over that
    orbit; when ``a1 == a2`` the swap ``omega -> pi/2 - omega`` is free too and is averaged in.
    """
    rep = representative(params)
    size = np.asarray(params.size, float)
    swap = abs(size[0] - size[1]) <= 1e-6 * max(size[0], size[1])
    if params.dim == 3:
        fe = (params.eps_eta(_ETA_SAMPLES) + params.eps_eta(-_ETA_SAMPLES)) / 2 - rep.eps[0]
        g, om = params.eps_omega, _OMEGA_SAMPLES
        base = rep.eps[1]
    else:
        fe = np.zeros(0)
        g, om = params.eps_theta, _THETA_SAMPLES
        base = rep.eps[0]
    orbit = [om, -om, np.pi - om, om - np.pi]
    if swap:
        orbit += [np.pi / 2 - t for t in list(orbit)]
    wrapped = [np.mod(t + np.pi, 2 * np.pi) - np.pi for t in orbit]
    gs = np.mean([np.asarray(g(t), float) for t in wrapped], axis=0) - base
    return np.concatenate([np.asarray(fe, float), gs])
