"""The result of an extended fit, and model parameters back from a result's dict."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .extended import ExtendedParams
from .params import SuperquadricParams
from .result import FitResult, _jsonable


@dataclass(frozen=True)
class ExtendedFitResult(FitResult):
    """Outcome of :func:`fit_extended`: the :class:`~shapelib.result.FitResult` interface with
    :class:`~shapelib.extended.ExtendedParams` and a per-level ``history``.

    ``history`` holds one dict per level: ``control_points``, ``n_params``, ``size``,
    ``controls_eta`` / ``controls_omega`` (3D) or ``controls`` (2D), ``eof`` (world units,
    weighted), ``rms_radial``, ``nfev``, ``time_s`` and ``accepted``.
    """

    params: ExtendedParams  # type: ignore[assignment]

    @property
    def volume(self) -> float:
        return self.params.volume

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        return self.params.sample_surface(int(n), seed=seed)

    def mesh(self, resolution: int = 64):
        return self.params.mesh(resolution)

    def inside_outside(self, x: np.ndarray) -> np.ndarray:
        return self.params.inside_outside(x)

    def normals(self, x: np.ndarray) -> np.ndarray:
        return self.params.normals(x)

    def radial_distance(self, x: np.ndarray) -> np.ndarray:
        return self.params.radial_distance(x)

    @property
    def n_params(self) -> int:
        """Number of model parameters (``9 + 2p`` in 3D, ``5 + p`` in 2D)."""
        return self.params.n_params

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["n_params"] = self.n_params
        out["history"] = [_jsonable(h) for h in self.history]
        return out


def result_from_dict(d: dict[str, Any]) -> ExtendedParams | SuperquadricParams:
    """Model parameters from a result's :meth:`to_dict` (plain or extended)."""
    pd = d["params"] if "params" in d else d
    if "controls_eta" in pd or "controls" in pd:
        return ExtendedParams.from_dict(pd)
    return SuperquadricParams.from_dict(pd)


__all__ = ["ExtendedFitResult", "result_from_dict"]
