"""shapelib: superquadric and extended-superquadric shape descriptors.

The numerical core: models, fitting, canonical signatures, IO.  It imports no database or web
code.  The public API is :data:`__all__`; submodules hold one topic each.
"""

from __future__ import annotations

__version__ = "0.1.0"

from ._kernels import warmup  # noqa: E402
from .errors import (  # noqa: E402
    FileTooLargeError,
    InvalidParameterError,
    InvalidPointsError,
    ShapelibError,
    UnsupportedFormatError,
)
from .fit import fit  # noqa: E402
from .generate import generate, generate_with_truth  # noqa: E402
from .io import load_points, load_points_bytes, load_points_info, save_points  # noqa: E402
from .metrics import surface_distance  # noqa: E402
from .params import SuperquadricParams  # noqa: E402
from .result import FitResult  # noqa: E402

#: Names served lazily from modules that are heavier or arrive with later features.
_LAZY = {
    "signature_spaces": ".signature",
    "signature_vector": ".signature",
    "segment_fit": ".segment",
    "slice_fit": ".slices",
    "outline_from_image": ".image",
    "ExtendedParams": ".extended",
    "decompose": ".decomposition",
    "PartsResult": ".parts",
}


def __getattr__(name: str):  # PEP 562: import on first use, keeps `import shapelib` light
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'shapelib' has no attribute {name!r}")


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
