"""Byte encodings of stored arrays: point hashes, compressed points, signature vectors.

No pickle anywhere: points are zlib-compressed little-endian float64 bytes, signatures raw
little-endian float32 bytes.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from typing import Any

import numpy as np

from .errors import BadRequest

#: Codec name stored in ``scans.points_codec``.
POINTS_CODEC = "zlib-f8le"


def canonical_points(points: Any) -> np.ndarray:
    """``points`` as a C-contiguous little-endian float64 ``(n, d)`` array (``d`` in 2, 3)."""
    a = np.ascontiguousarray(np.asarray(points, dtype="<f8"))
    if a.ndim != 2 or a.shape[1] not in (2, 3) or a.shape[0] == 0:
        raise BadRequest(f"points must be an (n, 2) or (n, 3) array, got shape {a.shape}")
    return a


def points_sha256(points: np.ndarray) -> str:
    """SHA-256 hex of ``b"f8le:<n>x<d>\\n"`` followed by the array's float64 C-order bytes."""
    a = canonical_points(points)
    h = hashlib.sha256(f"f8le:{a.shape[0]}x{a.shape[1]}\n".encode())
    h.update(a.tobytes())
    return h.hexdigest()


#: zlib level of stored points (every upload pays it; any level decompresses the same way).
#: Per 2,048-point scan, level 1 against 6: 1.2 against 1.45 ms of CPU and +0.4% bytes for
#: an XYZ upload (parsed text: full float64 mantissas, nearly incompressible at any level),
#: 0.8 against 4.1 ms and +7.5% for float32 coordinates widened to float64 (the PSB arrays).
POINTS_ZLIB_LEVEL = 1


def compress_points(points: np.ndarray) -> bytes:
    """Compressed bytes of the float64 array (shape stored separately)."""
    return zlib.compress(canonical_points(points).tobytes(), POINTS_ZLIB_LEVEL)


def decompress_points(
    blob: bytes, n_points: int, dim: int, codec: str = POINTS_CODEC
) -> np.ndarray:
    """Inverse of :func:`compress_points`; ``(n_points, dim)`` float64."""
    if codec != POINTS_CODEC:
        raise BadRequest(f"unknown points codec {codec!r}")
    a = np.frombuffer(zlib.decompress(blob), dtype="<f8")
    return a.reshape(n_points, dim).astype(np.float64)


def signature_bytes(signature: Any) -> bytes:
    """Little-endian float32 bytes of a 1-D signature."""
    return np.ascontiguousarray(np.asarray(signature, dtype="<f4").ravel()).tobytes()


def signature_array(blob: bytes) -> np.ndarray:
    """Inverse of :func:`signature_bytes`: ``(dim,)`` float32."""
    return np.frombuffer(blob, dtype="<f4").astype(np.float32)


def json_key(obj: Any) -> str:
    """SHA-256 hex of canonical JSON of ``obj`` (sorted keys, no spaces)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple | set):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays/scalars and tuples turned into plain JSON types."""
    return json.loads(json.dumps(obj, default=_json_default))
