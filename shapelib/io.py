"""Reading and writing point clouds and meshes.

Meshes (PLY, STL, OBJ, OFF, GLB) are parsed by :mod:`trimesh` and turned into points by seeded,
area-weighted surface sampling; point files (XYZ, PTS, CSV, TSV, TXT, NPY) and face-less meshes
are returned point for point.  Every loaded array goes through
:func:`~shapelib.validate.check_points`.

Safety: the byte size is checked before parsing; every mesh format's decoded size (vertices and
faces, after GLB scene instancing) is counted from its header or bytes first
(:mod:`shapelib.mesh_limits`), and the NPY header read, so that a file claiming billions of
elements is refused without allocating; GLB textures are never decoded; parser failures become
:class:`~shapelib.errors.UnsupportedFormatError` naming the file.  NPY files are read with
``allow_pickle=False``.

Point-file columns: 2 columns are 2D points; 3 or more columns give 3D points from the first 3
(extra columns such as normals, intensity or colour are ignored).  Separators may be whitespace,
tabs, commas or semicolons; one non-numeric header line (or a PTS point-count line) is skipped,
as are blank lines and lines starting with ``#`` or ``//``.
"""

from __future__ import annotations

import io
import math
import os
import re
import stat
import struct
import tokenize
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .errors import (
    FileTooLargeError,
    InvalidParameterError,
    InvalidPointsError,
    ShapelibError,
    UnsupportedFormatError,
)
from .mesh_limits import (
    MAX_ELEMENTS,
    MAX_MESH_FACES,
    MAX_MESH_VERTICES,
    check_glb,
    check_obj,
    check_off,
    check_ply_header,
    check_stl,
)
from .mesh_limits import garbled as _garbled
from .validate import check_points

__all__ = [
    "MAX_BYTES",
    "MAX_CLOUD_POINTS",
    "MAX_ELEMENTS",
    "MAX_MESH_FACES",
    "MAX_MESH_VERTICES",
    "MAX_SAMPLES",
    "MESH_FORMATS",
    "POINT_FORMATS",
    "SAVE_FORMATS",
    "load_points",
    "load_points_bytes",
    "load_points_info",
    "save_points",
]

#: Default largest file accepted, in bytes (512 MiB).
MAX_BYTES = 512 * 2**20
#: Largest point cloud returned as is (face-less meshes and point files).
MAX_CLOUD_POINTS = 1_000_000
#: Largest ``n_samples`` accepted for surface sampling.
MAX_SAMPLES = 10_000_000

MESH_FORMATS = ("glb", "obj", "off", "ply", "stl")
POINT_FORMATS = ("csv", "npy", "pts", "tsv", "txt", "xyz")
SAVE_FORMATS = ("csv", "npy", "ply", "pts", "tsv", "txt", "xyz")
_SUPPORTED = tuple(sorted(MESH_FORMATS + POINT_FORMATS))

# Exceptions the parsers (trimesh, numpy, json, struct, zlib) raise on garbled input.  Anything
# else (MemoryError, KeyboardInterrupt, a bug of ours) is left to propagate.
_PARSE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,  # includes UnicodeDecodeError and json.JSONDecodeError
    TypeError,
    KeyError,
    IndexError,
    AttributeError,
    AssertionError,
    NotImplementedError,
    OverflowError,
    EOFError,
    SyntaxError,  # numpy's NPY header parser (ast.literal_eval)
    tokenize.TokenError,  # ... and its header tokenizer
    struct.error,
    zlib.error,
)



# --------------------------------------------------------------------------------------------
# public API


def load_points(
    path: str | os.PathLike[str],
    n_samples: int = 4096,
    seed: int = 0,
    *,
    max_bytes: int = MAX_BYTES,
) -> np.ndarray:
    """Load a point cloud from a mesh or point file.

    Parameters
    ----------
    path : str or path-like
        File to read; the format comes from the extension (case-insensitive), one of
        ``glb, obj, off, ply, stl`` (meshes) or ``csv, npy, pts, tsv, txt, xyz`` (points).
    n_samples : int
        Number of points sampled from a mesh surface (ignored for point clouds), >= 1.
    seed : int
        Seed of the sampler (``np.random.default_rng``), >= 0.
    max_bytes : int
        Largest file size accepted, in bytes.

    Returns
    -------
    (N, d) float64 ndarray
        Points in the file's length unit; ``d`` is 2 or 3.  ``N == n_samples`` for meshes.

    Raises
    ------
    UnsupportedFormatError
        Unknown extension, or a file that cannot be parsed.
    FileTooLargeError
        File larger than ``max_bytes``, or a header claiming too many elements.
    InvalidPointsError
        Empty file, NaN/inf, or a degenerate cloud (see :func:`~shapelib.validate.check_points`).
    InvalidParameterError
        Missing path, a directory, or a bad ``n_samples`` / ``seed``.
    """
    points, _ = load_points_info(path, n_samples, seed, max_bytes=max_bytes)
    return points


def load_points_info(
    path: str | os.PathLike[str],
    n_samples: int = 4096,
    seed: int = 0,
    *,
    max_bytes: int = MAX_BYTES,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Load a point cloud and describe where it came from.

    Parameters are those of :func:`load_points`.

    Returns
    -------
    points : (N, d) float64 ndarray
        As :func:`load_points`.
    info : dict
        Provenance: ``source`` (file base name), ``format`` (extension, lower case), ``kind``
        (``"mesh"`` or ``"points"``), ``n_samples`` (number of points returned), ``seed``,
        ``n_vertices`` and ``n_faces`` (as stored in the file; ``n_faces`` is 0 for point files),
        ``sampling`` (``"area-weighted"`` for meshes, ``"all-points"`` otherwise).

    Raises
    ------
    As :func:`load_points`.
    """
    _check_sampling_args(n_samples, seed, max_bytes)
    p = Path(os.fspath(path))
    name = p.name
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InvalidParameterError(f"file not found: {os.fspath(path)}") from None
    except OSError as exc:
        raise InvalidParameterError(f"cannot access {os.fspath(path)}: {exc.strerror}") from None
    if p.is_dir():
        raise InvalidParameterError(f"{os.fspath(path)} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):  # /dev/zero reads forever, a FIFO blocks the reader
        raise InvalidParameterError(f"{os.fspath(path)} is not a regular file (a device, "
                                    "FIFO or socket); give a file")
    ext = _extension(name)
    if st.st_size > max_bytes:
        raise FileTooLargeError(
            f"{name} is {st.st_size:,} bytes, more than the limit of {max_bytes:,} bytes"
        )
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InvalidParameterError(f"cannot read {os.fspath(path)}: {exc.strerror}") from None
    return _load(data, name, ext, n_samples, seed, max_bytes)


def load_points_bytes(
    data: bytes,
    filename: str,
    n_samples: int = 4096,
    seed: int = 0,
    *,
    max_bytes: int = MAX_BYTES,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Load a point cloud from file content held in memory (e.g. an HTTP upload).

    Parameters
    ----------
    data : bytes
        The file's content.
    filename : str
        Name of the upload; only its base name (for messages and ``info["source"]``) and its
        extension (the format) are used.  The filesystem is never touched.
    n_samples, seed, max_bytes
        As :func:`load_points`.

    Returns
    -------
    points, info
        As :func:`load_points_info`; the same content gives the same result.

    Raises
    ------
    As :func:`load_points`.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidParameterError(f"data must be bytes, got {type(data).__name__}")
    if not isinstance(filename, str):
        raise InvalidParameterError(f"filename must be a str, got {type(filename).__name__}")
    _check_sampling_args(n_samples, seed, max_bytes)
    name = re.split(r"[/\\]", filename)[-1]
    ext = _extension(name)
    if len(data) > max_bytes:
        raise FileTooLargeError(
            f"{name} is {len(data):,} bytes, more than the limit of {max_bytes:,} bytes"
        )
    return _load(bytes(data), name, ext, n_samples, seed, max_bytes)


def save_points(path: str | os.PathLike[str], points: Any) -> None:
    """Write a point cloud to a file that :func:`load_points` reads back exactly.

    Parameters
    ----------
    path : str or path-like
        Destination; the extension picks the format: ``xyz``/``txt`` (space separated),
        ``csv`` (comma, header ``x,y,z``), ``tsv`` (tab, header), ``pts`` (point count on the
        first line, then space separated), ``npy``, ``ply`` (binary little-endian, vertex-only,
        float64; 3D only).  Text formats use 17 significant digits (lossless for float64).
    points : (N, d) array_like of float
        Points with ``d`` in (2, 3), N >= 1.  Degenerate clouds may be saved.

    Raises
    ------
    UnsupportedFormatError
        Unknown extension.
    InvalidPointsError
        ``points`` is not an (N, 2) or (N, 3) numeric array.
    InvalidParameterError
        A 2D cloud saved as PLY.
    """
    p = Path(os.fspath(path))
    ext = p.suffix.lower().lstrip(".")
    if ext not in SAVE_FORMATS:
        raise UnsupportedFormatError(
            f"cannot save {p.name}: unknown extension {p.suffix or '(none)'}; "
            f"supported: {', '.join(SAVE_FORMATS)}"
        )
    try:
        arr = np.array(points, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidPointsError(f"points must be a numeric (N, d) array: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or arr.shape[0] == 0:
        raise InvalidPointsError(
            f"points must have shape (N, 2) or (N, 3) with N >= 1, got {arr.shape}"
        )
    n, d = arr.shape
    if ext == "npy":
        with p.open("wb") as fh:
            np.save(fh, arr, allow_pickle=False)
    elif ext == "ply":
        if d != 3:
            raise InvalidParameterError("PLY files hold 3D points; save 2D points as xyz or csv")
        header = (
            "ply\nformat binary_little_endian 1.0\ncomment written by shapelib\n"
            f"element vertex {n}\nproperty double x\nproperty double y\nproperty double z\n"
            "end_header\n"
        )
        p.write_bytes(header.encode("ascii") + arr.astype("<f8").tobytes())
    else:
        labels = "xyz"[:d]
        sep = {"csv": ",", "tsv": "\t"}.get(ext, " ")
        header = {"csv": ",".join(labels), "tsv": "\t".join(labels), "pts": str(n)}.get(ext, "")
        np.savetxt(p, arr, fmt="%.17g", delimiter=sep, header=header, comments="")


# --------------------------------------------------------------------------------------------
# dispatch


def _check_sampling_args(n_samples: Any, seed: Any, max_bytes: Any) -> None:
    for label, value, lo, hi in (
        ("n_samples", n_samples, 1, MAX_SAMPLES),
        ("seed", seed, 0, None),
        ("max_bytes", max_bytes, 1, None),
    ):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise InvalidParameterError(f"{label} must be an integer, got {value!r}")
        if value < lo or (hi is not None and value > hi):
            bound = f"between {lo} and {hi:,}" if hi is not None else f">= {lo}"
            raise InvalidParameterError(f"{label} must be {bound}, got {value}")


def _extension(name: str) -> str:
    ext = Path(name).suffix.lower().lstrip(".")
    if ext not in _SUPPORTED:
        what = f"extension .{ext}" if ext else "no extension"
        raise UnsupportedFormatError(
            f"cannot read {name or '(unnamed)'}: {what}; supported: {', '.join(_SUPPORTED)}"
        )
    return ext


def _load(
    data: bytes, name: str, ext: str, n_samples: int, seed: int, max_bytes: int
) -> tuple[np.ndarray, dict[str, Any]]:
    if not data.strip():
        raise InvalidPointsError(f"{name} is empty")
    if ext in MESH_FORMATS:
        points, n_vertices, n_faces = _load_mesh(data, name, ext, n_samples, seed)
        kind = "mesh" if n_faces else "points"
    elif ext == "npy":
        points = _load_npy(data, name)
        n_vertices, n_faces, kind = len(points), 0, "points"
    else:
        points = _load_text(data, name)
        n_vertices, n_faces, kind = len(points), 0, "points"
    points = _checked(points, name)
    info: dict[str, Any] = {
        "source": name,
        "format": ext,
        "kind": kind,
        "n_samples": int(points.shape[0]),
        "seed": int(seed),
        "n_vertices": int(n_vertices),
        "n_faces": int(n_faces),
        "sampling": "area-weighted" if kind == "mesh" else "all-points",
    }
    return points, info


def _checked(points: np.ndarray, name: str) -> np.ndarray:
    """check_points with the file name in front of the message; d may be 2 or 3."""
    try:
        return check_points(points)
    except InvalidPointsError as exc:
        raise InvalidPointsError(f"{name}: {exc}") from None


def _too_many_cloud_points(name: str, n: int) -> FileTooLargeError:
    return FileTooLargeError(
        f"{name} holds {n:,} points, more than the limit of {MAX_CLOUD_POINTS:,}"
    )


# --------------------------------------------------------------------------------------------
# meshes

_HEADER_CHECKS = {"glb": check_glb, "obj": check_obj, "off": check_off,
                  "ply": check_ply_header, "stl": check_stl}


def _load_mesh(
    data: bytes, name: str, ext: str, n_samples: int, seed: int
) -> tuple[np.ndarray, int, int]:
    """Parse a mesh; return (points, n_vertices, n_faces) with points sampled or all vertices."""
    _HEADER_CHECKS[ext](data, name)  # decoded size bounded before trimesh allocates

    import trimesh  # heavy import, only when a mesh is read

    # materials are skipped: shapes need no textures, and decoding them is unbounded work
    kwargs: dict[str, Any] = {"skip_materials": True} if ext == "glb" else {}
    try:
        geom = trimesh.load(io.BytesIO(data), file_type=ext, process=False, **kwargs)
        meshes, clouds = _split_geometry(geom, trimesh)
    except ShapelibError:
        raise
    except _PARSE_ERRORS as exc:
        raise _garbled(name, exc) from None

    if meshes:
        mesh: Any = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        n_faces = len(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise _garbled(name, "mesh vertices need 3 coordinates")
        if (
            faces.ndim != 2
            or faces.shape[1] != 3
            or faces.min() < 0
            or faces.max() >= len(vertices)
        ):
            raise _garbled(name, "face indices out of range")
        # the vertices the faces use must be fine, else the sampled points would not be
        # (a mask, not np.unique: the same rows in the same order, without the sort)
        in_use = np.zeros(len(vertices), dtype=bool)
        in_use[faces.ravel()] = True
        used = vertices[in_use]
        _checked(used, f"{name} (mesh vertices)")
        areas = np.asarray(mesh.area_faces, dtype=np.float64)
        total = float(areas.sum())
        if not math.isfinite(total) or total <= 0.0:
            raise InvalidPointsError(f"{name}: the mesh has zero surface area")
        points, _ = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
        return np.asarray(points, dtype=np.float64), len(vertices), n_faces

    if clouds:
        vertices = np.concatenate([np.asarray(c, dtype=np.float64) for c in clouds], axis=0)
        if len(vertices) > MAX_CLOUD_POINTS:
            raise _too_many_cloud_points(name, len(vertices))
        return vertices, len(vertices), 0
    raise InvalidPointsError(f"{name} contains no mesh faces and no points")


def _split_geometry(geom: Any, trimesh: Any) -> tuple[list[Any], list[np.ndarray]]:
    """Meshes with faces and vertex arrays of face-less geometry, scene transforms applied."""
    parts = geom.dump() if isinstance(geom, trimesh.Scene) else [geom]
    meshes: list[Any] = []
    clouds: list[np.ndarray] = []
    for part in parts:
        if isinstance(part, trimesh.Trimesh):
            if len(part.faces):
                meshes.append(part)
            elif len(part.vertices):
                clouds.append(np.asarray(part.vertices))
        elif isinstance(part, trimesh.PointCloud) and len(part.vertices):
            clouds.append(np.asarray(part.vertices))
    return meshes, clouds


# --------------------------------------------------------------------------------------------
# point files


def _load_npy(data: bytes, name: str) -> np.ndarray:
    """Read an NPY array: header first (shape, dtype, no objects), then the data."""
    fh = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise _garbled(name, f"unsupported NPY version {version}")
    except ShapelibError:
        raise
    except _PARSE_ERRORS as exc:
        raise _garbled(name, exc) from None
    if dtype.hasobject:
        raise UnsupportedFormatError(
            f"cannot read {name}: it holds a pickled object array; only numeric arrays are "
            "accepted (pickles can run code)"
        )
    if dtype.kind not in "iuf":
        raise UnsupportedFormatError(f"cannot read {name}: dtype {dtype} is not real numbers")
    if len(shape) == 2 and shape[0] > MAX_CLOUD_POINTS:
        raise _too_many_cloud_points(name, shape[0])
    n_items = int(np.prod(shape, dtype=np.float64)) if shape else 1
    if n_items * dtype.itemsize > len(data) - fh.tell():
        raise _garbled(name, f"truncated: header claims shape {shape} of {dtype}")
    try:
        fh.seek(0)
        arr = np.load(fh, allow_pickle=False)
    except _PARSE_ERRORS as exc:
        raise _garbled(name, exc) from None
    return np.asarray(arr)


_COMMENT = re.compile(r"^\s*(#|//|$)")


def _load_text(data: bytes, name: str) -> np.ndarray:
    """Read a delimited text point file (see the module docstring for the rules)."""
    n_lines = data.count(b"\n")
    if n_lines > MAX_CLOUD_POINTS + 1000:  # refuse before parsing; 1000 lines of slack
        raise FileTooLargeError(
            f"{name} has {n_lines:,} lines, more than the limit of {MAX_CLOUD_POINTS:,} points"
        )
    if b"\x00" in data:
        raise _garbled(name, "binary data in a text point file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise _garbled(name, "not UTF-8 text") from None
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if not _COMMENT.match(ln)), None)
    if first is None:
        raise InvalidPointsError(f"{name} holds no points")

    head = lines[first]
    delim = "," if "," in head else ";" if ";" in head else None
    fields = _fields(head, delim)
    if len(fields) <= 1 or not _all_numbers(fields):
        # a header: column names, or a PTS point count
        lines[first] = ""
        first = next(
            (i for i in range(first + 1, len(lines)) if not _COMMENT.match(lines[i])),
            None,
        )
        if first is None:
            raise InvalidPointsError(f"{name} holds no points (only a header line)")
        head = lines[first]
        delim = "," if "," in head else ";" if ";" in head else None
        fields = _fields(head, delim)
    if len(fields) < 2:
        raise _garbled(name, f"line {first + 1} has {len(fields)} column(s); need 2 or 3")
    k = 2 if len(fields) == 2 else 3
    # blank out comment lines ourselves: loadtxt's own comment handling is per-character
    body = "\n".join("" if _COMMENT.match(ln) else ln for ln in lines)
    try:
        arr = np.loadtxt(
            io.StringIO(body),
            delimiter=delim,
            usecols=range(k),
            ndmin=2,
            dtype=np.float64,
            comments=None,
        )
    except _PARSE_ERRORS as exc:
        raise _garbled(name, exc) from None
    if len(arr) > MAX_CLOUD_POINTS:
        raise _too_many_cloud_points(name, len(arr))
    return arr


def _fields(line: str, delim: str | None) -> list[str]:
    parts = line.split(delim)
    parts = [p.strip() for p in parts]
    while parts and not parts[-1]:  # trailing separator
        parts.pop()
    return parts


def _all_numbers(fields: list[str]) -> bool:
    try:
        for f in fields:
            float(f)
    except ValueError:
        return False
    return True
