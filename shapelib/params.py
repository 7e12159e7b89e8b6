"""Parameter containers for fitted and generated models.

All containers are frozen dataclasses holding numpy arrays (made read-only on creation).  The
pose convention everywhere is ``x_world = rotation @ x_object + translation``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidParameterError


def _ro(a: Any, dtype: type = float) -> np.ndarray:
    arr: np.ndarray = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SuperquadricParams:
    """A superellipsoid (3D) or superellipse (2D) in general position.

    Attributes
    ----------
    size : (d,) float
        Semi-axes ``a1, a2[, a3]`` in world units (> 0).
    eps : (2,) float in 3D, (1,) float in 2D
        Exponents.  3D: ``eps[0]`` = eps1 (latitude, along z), ``eps[1]`` = eps2 (longitude,
        in the x-y plane).  2D: ``eps[0]`` = eps.
    rotation : (d, d) float
        Proper rotation matrix, object -> world.
    translation : (d,) float
        Centre in world coordinates.
    """

    size: np.ndarray
    eps: np.ndarray
    rotation: np.ndarray = field(default=None)  # type: ignore[assignment]
    translation: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        # Built many times per fit: one copy per field and the value checks on Python floats
        # (numpy's reductions cost microseconds each on 3-element arrays); same checks.
        size = np.array(self.size, dtype=float).ravel()
        d = size.size
        if d not in (2, 3):
            raise InvalidParameterError(f"size must have 2 or 3 entries, got {d}")
        eps = np.array(self.eps, dtype=float).ravel()
        if eps.size != (2 if d == 3 else 1):
            raise InvalidParameterError(
                f"eps must have {2 if d == 3 else 1} entries for a {d}D model, got {eps.size}"
            )
        rot = np.eye(d) if self.rotation is None else np.array(self.rotation, dtype=float)
        tr = np.zeros(d) if self.translation is None else np.array(self.translation, float)
        if rot.shape != (d, d):
            raise InvalidParameterError(f"rotation must be {d}x{d}, got {rot.shape}")
        if tr.shape != (d,):
            raise InvalidParameterError(f"translation must have {d} entries, got {tr.shape}")
        if not all(math.isfinite(v) and v > 0 for v in size.tolist()):
            raise InvalidParameterError(f"size must be finite and > 0, got {size.tolist()}")
        if not all(math.isfinite(v) and v > 0 for v in eps.tolist()):
            raise InvalidParameterError(f"eps must be finite and > 0, got {eps.tolist()}")
        for name, arr in (("size", size), ("eps", eps), ("rotation", rot),
                          ("translation", tr)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return int(self.size.size)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with keys ``size``, ``eps``, ``rotation``, ``translation``."""
        return {
            "size": self.size.tolist(),
            "eps": self.eps.tolist(),
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SuperquadricParams:
        """Inverse of :meth:`to_dict`."""
        return cls(
            size=d["size"], eps=d["eps"], rotation=d.get("rotation"),
            translation=d.get("translation"),
        )

    def replace(self, **changes: Any) -> SuperquadricParams:
        """A copy with some fields replaced."""
        base = {
            "size": self.size, "eps": self.eps, "rotation": self.rotation,
            "translation": self.translation,
        }
        base.update(changes)
        return SuperquadricParams(**base)
