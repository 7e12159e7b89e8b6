"""shapelib: superquadric and extended-superquadric shape descriptors.

The numerical core: models, fitting, canonical signatures, IO.  It imports no database or web
code.  The public API is :data:`__all__`; submodules hold one topic each.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Public names and the submodule each is served from, imported on first use (PEP 562), so
#: that ``import shapelib`` (and the CLI's start-up) loads no numba, scipy or trimesh.
_LAZY = {
    "ExtendedParams": ".extended",
    "FileTooLargeError": ".errors",
    "FitResult": ".result",
    "InvalidParameterError": ".errors",
    "InvalidPointsError": ".errors",
    "ShapelibError": ".errors",
    "SuperquadricParams": ".params",
    "UnsupportedFormatError": ".errors",
    "fit": ".fit",
    "generate": ".generate",
    "generate_with_truth": ".generate",
    "load_points": ".io",
    "load_points_bytes": ".io",
    "load_points_info": ".io",
    "outline_from_image": ".image",
    "save_points": ".io",
    "segment_fit": ".segment",
    "signature_spaces": ".signature",
    "signature_vector": ".signature",
    "slice_fit": ".slices",
    "decompose": ".decomposition",
    "PartsResult": ".parts",
    "surface_distance": ".metrics",
    "warmup": "._kernels",
}


def __getattr__(name: str) -> Any:
    """Serve the public names of :data:`_LAZY` from their submodules."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value  # later look-ups skip this hook
        return value
    raise AttributeError(f"module 'shapelib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


class _Package(ModuleType):
    """The package module: ``fit`` and ``generate`` name both a function and a submodule.

    Loading a submodule binds it on its package; with lazy imports that would replace the
    function ``shapelib.fit`` by the module ``shapelib.fit`` whenever another import loads
    the submodule first, so the package keeps the functions under those names (the
    submodules stay in :data:`sys.modules`).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _LAZY and isinstance(value, ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

if TYPE_CHECKING:  # the real names, for type checkers
    from ._kernels.warmup import warmup
    from .errors import (
        FileTooLargeError,
        InvalidParameterError,
        InvalidPointsError,
        ShapelibError,
        UnsupportedFormatError,
    )
    from .extended import ExtendedParams
    from .fit import fit
    from .generate import generate, generate_with_truth
    from .image import outline_from_image
    from .io import load_points, load_points_bytes, load_points_info, save_points
    from .metrics import surface_distance
    from .params import SuperquadricParams
    from .result import FitResult
    from .segment import segment_fit
    from .signature import signature_spaces, signature_vector
    from .slices import slice_fit


__all__ = [
    "ExtendedParams",
    "FileTooLargeError",
    "FitResult",
    "InvalidParameterError",
    "InvalidPointsError",
    "PartsResult",
    "ShapelibError",
    "SuperquadricParams",
    "UnsupportedFormatError",
    "__version__",
    "decompose",
    "fit",
    "generate",
    "generate_with_truth",
    "load_points",
    "outline_from_image",
    "segment_fit",
    "signature_spaces",
    "signature_vector",
    "slice_fit",
    "load_points_bytes",
    "load_points_info",
    "save_points",
    "surface_distance",
    "warmup",
]
