"""Decoded-size checks of mesh files, run on the raw bytes before any parser allocates.

Each format's header (or a cheap count over the bytes) says how many vertices and faces the
parser would build; a file over :data:`MAX_MESH_VERTICES` / :data:`MAX_MESH_FACES` is refused
with :class:`~shapelib.errors.FileTooLargeError` before :mod:`trimesh` sees it.  For GLB the
count is taken *after scene instancing*: every path from a scene root to a node that holds a
mesh adds a copy of that mesh's primitives (trimesh's ``Scene.dump`` materialises each copy),
so a small file naming one sphere from 5,000 nodes claims 5,000 spheres.  Textures are never
decoded (the loader asks trimesh to skip materials), so image pixels need no bound.

These are counts, not parses: a file that passes may still be garbled, which the parser then
reports.  Functions raise :class:`~shapelib.errors.UnsupportedFormatError` for a header that
cannot be read and :class:`~shapelib.errors.FileTooLargeError` for a claim over a limit.
"""

from __future__ import annotations

import json
import re
import struct
from typing import Any

from .errors import FileTooLargeError, UnsupportedFormatError

__all__ = [
    "MAX_ELEMENTS",
    "MAX_GLB_JSON_BYTES",
    "MAX_GLB_NODES",
    "MAX_GLB_PARTS",
    "MAX_MESH_FACES",
    "MAX_MESH_VERTICES",
    "check_glb",
    "check_obj",
    "check_off",
    "check_ply_header",
    "check_stl",
    "garbled",
]

#: Largest element count (of any element) a PLY header may claim.
MAX_ELEMENTS = 50_000_000
#: Largest number of vertices a mesh may decode to (after GLB instancing).  Loading and
#: sampling hold ~170 bytes per vertex or face in one mesh (~210 spread over GLB instances,
#: measured with trimesh 5.2), so with :data:`MAX_MESH_FACES` one request decodes at most
#: ~1 GB; the largest scans we know (PSB, MorphoSource) have well under 1 M vertices.
MAX_MESH_VERTICES = 2_000_000
#: Largest number of faces (triangles after triangulation) a mesh may decode to.
MAX_MESH_FACES = 4_000_000
#: Largest JSON chunk of a GLB, bytes: parsing costs ~35 ms of CPU per MB, and a real scene
#: description (the geometry is in the binary chunk) is a few kB to 1 MB.
MAX_GLB_JSON_BYTES = 4 * 2**20
#: Largest number of nodes of a GLB scene graph (trimesh adds each to a graph).
MAX_GLB_NODES = 10_000
#: Largest number of mesh instances (primitive x scene path) of a GLB: trimesh builds one
#: object per instance, ~1.3 ms of CPU each whatever its size.
MAX_GLB_PARTS = 1_000

_PLY_HEADER_MAX = 64 * 1024
_PLY_TYPE_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1,
    "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
# glTF accessor component sizes (componentType -> bytes) and element widths (type -> count)
_GLTF_COMPONENT = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# compressed geometry would decode to sizes the accessors do not state
_GLTF_COMPRESSED = ("KHR_draco_mesh_compression", "EXT_meshopt_compression",
                    "KHR_meshopt_compression")


def garbled(name: str, exc: BaseException | str) -> UnsupportedFormatError:
    """The one-line format error of a file that cannot be parsed (reason cut to 160 chars)."""
    reason = exc if isinstance(exc, str) else (str(exc).splitlines() or [""])[0].strip()
    if not isinstance(exc, str):
        reason = f"{type(exc).__name__}: {reason}" if reason else type(exc).__name__
    if len(reason) > 160:
        reason = reason[:157] + "..."
    return UnsupportedFormatError(f"cannot parse {name}: {reason}")


def _check_counts(name: str, n_vertices: int, n_faces: int, what: str = "") -> None:
    for count, limit, label in ((n_vertices, MAX_MESH_VERTICES, "vertices"),
                                (n_faces, MAX_MESH_FACES, "faces")):
        if count > limit:
            raise FileTooLargeError(
                f"{name}: {what or 'the file'} holds {count:,} {label}, more than the limit "
                f"of {limit:,}")


# --------------------------------------------------------------------------------------------
# PLY, STL, OBJ, OFF


def check_ply_header(data: bytes, name: str) -> dict[str, int]:
    """Refuse a PLY whose header claims more elements than allowed or than the file can hold,
    or an element without properties (trimesh's binary reader fails on one).

    Returns the element counts by name.  Only the header is read.
    """
    if not data.startswith(b"ply"):
        raise garbled(name, "not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header", 0, _PLY_HEADER_MAX)
    if end < 0:
        raise garbled(name, "no end_header in the first 64 KiB")
    body_start = data.find(b"\n", end)
    body = len(data) - (body_start + 1 if body_start >= 0 else len(data))
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise garbled(name, "non-ASCII bytes in the header") from None

    fmt = None
    elements: list[tuple[str, int, int, int]] = []  # name, count, min bytes each, properties
    for line in lines[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            try:
                count = int(tok[2])
            except ValueError:
                raise garbled(name, f"bad element count {tok[2][:20]!r}") from None
            if count < 0:
                raise garbled(name, f"negative element count {count}")
            elements.append((tok[1], count, 0, 0))
        elif tok[0] == "property" and elements:
            # binary: the scalar's size, or the list-length field's (a list may be empty);
            # ascii: at least one digit and one separator
            if len(tok) >= 5 and tok[1] == "list":
                size = _PLY_TYPE_SIZES.get(tok[2])
            elif len(tok) >= 3:
                size = _PLY_TYPE_SIZES.get(tok[1])
            else:
                size = None
            if size is None:
                raise garbled(name, f"bad property line {line[:40]!r}")
            el, count, per, n_props = elements[-1]
            elements[-1] = (el, count, per + (size if fmt != "ascii" else 2), n_props + 1)
        else:
            raise garbled(name, f"unexpected header line {line[:40]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise garbled(name, f"unknown PLY format {fmt!r}")

    for el, count, _, n_props in elements:
        if count > MAX_ELEMENTS:
            raise FileTooLargeError(
                f"{name}: header claims {count:,} {el} elements, more than the limit "
                f"of {MAX_ELEMENTS:,}"
            )
        if not n_props:  # even with a count of 0: trimesh's binary reader fails on it
            raise garbled(name, f"element {el[:40]!r} has no properties")
    needed = sum(count * per for _, count, per, _ in elements)
    if needed > body:
        what = ", ".join(f"{count:,} {el}" for el, count, _, _ in elements)
        raise FileTooLargeError(
            f"{name}: header claims {what} elements, which need at least {needed:,} bytes, "
            f"but the file holds only {body:,} bytes of data"
        )
    counts = {el: count for el, count, _, _ in elements}
    _check_counts(name, counts.get("vertex", 0), counts.get("face", 0), "the header")
    return counts


def check_stl(data: bytes, name: str) -> None:
    """Refuse a binary STL whose triangle count disagrees with its size (truncated or garbled)
    or is over the limit, and an ASCII STL with too many facets.

    ASCII STL starts with ``solid``; some binary files do too, so those are left to the parser
    when their size is consistent with the count.
    """
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:
            _check_counts(name, 0, count, "the header")
            return
    if data.lstrip()[:5].lower() == b"solid":
        _check_counts(name, 0, data.count(b"facet") // 2, "the text")  # facet + endfacet
        return
    if len(data) < 84:
        raise garbled(name, f"binary STL needs at least 84 bytes, got {len(data)}")
    raise garbled(
        name,
        f"binary STL header claims {count:,} triangles ({84 + 50 * count:,} bytes) "
        f"but the file has {len(data):,} bytes",
    )


_OBJ_VERTEX = re.compile(rb"(?m)^[ \t]*v[ \t]")
_OBJ_FACE = re.compile(rb"(?m)^[ \t]*f[ \t]+([^\r\n]*)")


def check_obj(data: bytes, name: str) -> None:
    """Count OBJ vertices (``v`` lines) and triangles (a k-gon gives k - 2)."""
    # every triangle needs a separator, so a file with few separators needs no exact count
    if data.count(b"\n") <= MAX_MESH_VERTICES and (
            data.count(b" ") + data.count(b"\t") <= MAX_MESH_FACES):
        return
    n_v = sum(1 for _ in _OBJ_VERTEX.finditer(data))
    n_f = sum(max(len(m.group(1).split()) - 2, 0) for m in _OBJ_FACE.finditer(data))
    _check_counts(name, n_v, n_f, "the text")


def check_off(data: bytes, name: str) -> None:
    """Read the OFF counts line (``n_vertices n_faces n_edges``) and check it."""
    lines = (ln.split(b"#")[0].strip() for ln in data[:_PLY_HEADER_MAX].splitlines())
    lines = (ln for ln in lines if ln)
    head = next(lines, b"")
    if not head.upper().endswith(b"OFF"):
        toks = head.split()  # "OFF 8 6 0" on one line
        if not toks or not toks[0].upper().endswith(b"OFF"):
            raise garbled(name, "not an OFF file (no 'OFF' line)")
        counts = toks[1:]
    else:
        counts = next(lines, b"").split()
    try:
        n_v, n_f = int(counts[0]), int(counts[1])
    except (IndexError, ValueError):
        raise garbled(name, "no 'n_vertices n_faces n_edges' line after OFF") from None
    if n_v < 0 or n_f < 0:
        raise garbled(name, f"negative counts {n_v} {n_f}")
    _check_counts(name, n_v, n_f, "the header")


# --------------------------------------------------------------------------------------------
# GLB


def check_glb(data: bytes, name: str) -> tuple[int, int]:
    """Count a GLB's vertices and faces after scene instancing; refuse it over the limits.

    Reads the JSON chunk only.  Returns ``(n_vertices, n_faces)`` summed over every instance.
    """
    header = _glb_json(data, name)
    accessors = _list(header, "accessors", name)
    meshes = _list(header, "meshes", name)
    nodes = _list(header, "nodes", name)
    used = set(_list(header, "extensionsUsed", name)) | set(
        _list(header, "extensionsRequired", name))
    compressed = used.intersection(_GLTF_COMPRESSED)
    if compressed:
        raise garbled(name, f"compressed geometry ({sorted(compressed)[0]}) is not supported")

    per_mesh: list[tuple[int, int, int]] = []  # vertices, faces, primitives of one instance
    for mesh in meshes:
        prims = _list(mesh, "primitives", name) if isinstance(mesh, dict) else []
        n_v = n_f = 0
        for prim in prims:
            if not isinstance(prim, dict):
                raise garbled(name, "a mesh primitive is not an object")
            if any(e in _GLTF_COMPRESSED for e in (prim.get("extensions") or {})):
                raise garbled(name, "compressed geometry is not supported")
            attrs = prim.get("attributes") or {}
            if not isinstance(attrs, dict):
                raise garbled(name, "primitive attributes are not an object")
            v = _accessor_count(accessors, attrs.get("POSITION"), name)
            idx = prim.get("indices")
            n_v += v
            n_f += _accessor_count(accessors, idx, name) // 3 if idx is not None else v // 3
        per_mesh.append((n_v, n_f, len(prims)))

    if len(nodes) > MAX_GLB_NODES:
        raise FileTooLargeError(
            f"{name}: the scene has {len(nodes):,} nodes, more than the limit of "
            f"{MAX_GLB_NODES:,}")
    mult = _instances(header, nodes, name)
    # every mesh is decoded once, then copied for each instance
    n_vertices = sum(v for v, _, _ in per_mesh)
    n_faces = sum(f for _, f, _ in per_mesh)
    n_parts = sum(p for _, _, p in per_mesh)
    for i, m in mult.items():
        mesh_i = nodes[i].get("mesh") if isinstance(nodes[i], dict) else None
        if mesh_i is None:
            continue
        if not isinstance(mesh_i, int) or not 0 <= mesh_i < len(per_mesh):
            raise garbled(name, f"node {i} names mesh {mesh_i!r}, which does not exist")
        v, f, p = per_mesh[mesh_i]
        n_vertices += m * v
        n_faces += m * f
        n_parts += m * p
    if n_parts > MAX_GLB_PARTS:
        raise FileTooLargeError(
            f"{name}: the scene instances {n_parts:,} mesh parts, more than the limit of "
            f"{MAX_GLB_PARTS:,}")
    _check_counts(name, n_vertices, n_faces, "the scene (after instancing)")
    return n_vertices, n_faces


def _glb_json(data: bytes, name: str) -> dict[str, Any]:
    if len(data) < 20 or data[:4] != b"glTF":
        raise garbled(name, "not a GLB file (no 'glTF' magic or shorter than 20 bytes)")
    _, version, _ = struct.unpack_from("<4sII", data, 0)
    length, kind = struct.unpack_from("<I4s", data, 12)
    if version != 2:
        raise garbled(name, f"GLB version {version} is not supported (need 2)")
    if kind != b"JSON" or 20 + length > len(data):
        raise garbled(name, "the first chunk is not a JSON chunk inside the file")
    if length > MAX_GLB_JSON_BYTES:
        raise FileTooLargeError(f"{name}: the JSON chunk is {length:,} bytes, more than the "
                                f"limit of {MAX_GLB_JSON_BYTES:,}")
    try:
        header = json.loads(data[20:20 + length])
    except RecursionError:
        raise garbled(name, "the JSON chunk is nested too deeply") from None
    except ValueError as exc:  # includes UnicodeDecodeError
        raise garbled(name, exc) from None
    if not isinstance(header, dict):
        raise garbled(name, "the JSON chunk is not an object")
    return header


def _list(obj: dict[str, Any], key: str, name: str) -> list[Any]:
    val = obj.get(key, [])
    if not isinstance(val, list):
        raise garbled(name, f"{key!r} is not a list")
    return val


def _accessor_count(accessors: list[Any], index: Any, name: str) -> int:
    if index is None:
        return 0
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(accessors):
        raise garbled(name, f"accessor {index!r} does not exist")
    acc = accessors[index]
    count = acc.get("count") if isinstance(acc, dict) else None
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise garbled(name, f"accessor {index} has no valid count")
    if (acc.get("componentType") not in _GLTF_COMPONENT
            or acc.get("type") not in _GLTF_WIDTH):
        raise garbled(name, f"accessor {index} has an unknown componentType or type")
    return count


def _instances(header: dict[str, Any], nodes: list[Any], name: str) -> dict[int, int]:
    """How many scene paths reach each node (a node listed twice, or under two parents, is
    drawn twice); refuses cycles.  Counts every scene: trimesh draws one, so this bounds it."""
    roots: list[Any] = []
    for scene in _list(header, "scenes", name):
        if isinstance(scene, dict):
            roots.extend(_list(scene, "nodes", name))
    children: list[list[int]] = []
    for i, node in enumerate(nodes):
        kids = _list(node, "children", name) if isinstance(node, dict) else []
        for k in kids:
            if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < len(nodes):
                raise garbled(name, f"node {i} has a child {k!r} that does not exist")
        children.append(kids)
    for r in roots:
        if not isinstance(r, int) or isinstance(r, bool) or not 0 <= r < len(nodes):
            raise garbled(name, f"scene root {r!r} does not exist")

    # reachable nodes, then path counts in topological order (Kahn); leftovers = a cycle
    reach, stack = set(roots), list(roots)
    while stack:
        for k in children[stack.pop()]:
            if k not in reach:
                reach.add(k)
                stack.append(k)
    indeg = dict.fromkeys(reach, 0)
    for i in reach:
        for k in children[i]:
            indeg[k] += 1
    mult = dict.fromkeys(reach, 0)
    for r in roots:
        mult[r] += 1
    ready = [i for i in reach if indeg[i] == 0]
    done = 0
    cap = MAX_GLB_PARTS + 1  # a count past this is refused anyway (keeps the ints small)
    while ready:
        i = ready.pop()
        done += 1
        for k in children[i]:
            mult[k] = min(mult[k] + mult[i], cap)
            indeg[k] -= 1
            if indeg[k] == 0:
                ready.append(k)
    if done != len(reach):
        raise garbled(name, "the scene graph has a cycle")
    return mult
