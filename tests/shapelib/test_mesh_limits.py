"""Decoded-size limits of mesh files (issue 17): GLB instancing and texture bombs, PLY elements
without properties, counts over the limits of every mesh format; and a fuzz test of every
format's parser that accepts only one-line ShapelibErrors."""

from __future__ import annotations

import io
import json
import struct
import time
import tracemalloc
import zlib
from typing import Any

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shapelib import mesh_limits as ml
from shapelib.errors import FileTooLargeError, ShapelibError, UnsupportedFormatError
from shapelib.io import load_points_bytes


def glb(gltf: dict[str, Any], binary: bytes = b"") -> bytes:
    """A GLB container of a glTF JSON header and a binary chunk."""
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(js), b"JSON") + js
    if binary:
        chunks += struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def split_glb(data: bytes) -> tuple[dict[str, Any], bytes]:
    (n,) = struct.unpack_from("<I", data, 12)
    header = json.loads(data[20:20 + n])
    rest = data[20 + n:]
    (m,) = struct.unpack_from("<I", rest, 0)
    return header, rest[8:8 + m]


@pytest.fixture(scope="module")
def sphere_glb() -> tuple[dict[str, Any], bytes]:
    """The glTF header and binary chunk of a 642-vertex sphere."""
    data = trimesh.creation.icosphere(subdivisions=3).export(file_type="glb")
    return split_glb(bytes(data))


def instanced(sphere_glb: tuple[dict[str, Any], bytes], n: int) -> bytes:
    header, binary = sphere_glb
    g = dict(header)
    g["nodes"] = [{"mesh": 0, "translation": [3.0 * i, 0, 0]} for i in range(n)]
    g["scenes"] = [{"nodes": list(range(n))}]
    g["scene"] = 0
    return glb(g, binary)


def refused_fast(data: bytes, name: str, exc: type[Exception], match: str) -> None:
    """Refused with ``exc`` allocating < 5 MB (Python heap), so before any geometry is
    decoded.  How fast is measured by tests/bench/bench_faults.py, not here (CPU time under
    tracemalloc on a shared machine is no test)."""
    tracemalloc.start()
    try:
        with pytest.raises(exc, match=match) as info:
            load_points_bytes(data, name, n_samples=256)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5 * 2**20 + 3 * len(data), peak
    assert "\n" not in str(info.value)


def test_glb_instancing_bomb_is_refused_before_trimesh(sphere_glb: Any) -> None:
    data = instanced(sphere_glb, 5000)  # the reproduction: 5,000 nodes, one sphere
    assert len(data) < 400_000
    refused_fast(data, "bomb.glb", FileTooLargeError, "5,001 mesh parts, more than the limit")


def test_glb_instancing_is_counted_in_vertices(sphere_glb: Any,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ml, "MAX_MESH_VERTICES", 642 * 10)
    assert load_points_bytes(instanced(sphere_glb, 9), "ok.glb", n_samples=64)[0].shape == (64, 3)
    refused_fast(instanced(sphere_glb, 10), "big.glb", FileTooLargeError,
                 r"after instancing\) holds 7,062 vertices")


def test_glb_few_instances_are_sampled_over_every_copy(sphere_glb: Any) -> None:
    pts, info = load_points_bytes(instanced(sphere_glb, 3), "three.glb", n_samples=3000)
    # three unit spheres at x = 0, 3, 6: every copy gets about a third of the samples
    counts = np.bincount(np.round(pts[:, 0] / 3.0).astype(int), minlength=3)
    assert counts.min() > 800, counts
    assert info["n_vertices"] == 3 * 642


def test_glb_shared_children_multiply(sphere_glb: Any) -> None:
    """A node listed twice by each of 20 chained parents is reached by 2^20 paths."""
    header, binary = sphere_glb
    g = dict(header)
    g["nodes"] = [{"children": [i + 1, i + 1]} for i in range(20)] + [{"mesh": 0}]
    g["scenes"] = [{"nodes": [0]}]
    refused_fast(glb(g, binary), "dag.glb", FileTooLargeError, "mesh parts")


def test_glb_cycles_and_dangling_references(sphere_glb: Any) -> None:
    header, binary = sphere_glb
    cases = {
        "a cycle": {"nodes": [{"children": [1]}, {"children": [0], "mesh": 0}],
                    "scenes": [{"nodes": [0]}]},
        "does not exist": {"nodes": [{"mesh": 7}], "scenes": [{"nodes": [0]}]},
        "child": {"nodes": [{"children": [5]}], "scenes": [{"nodes": [0]}]},
        "scene root": {"nodes": [{"mesh": 0}], "scenes": [{"nodes": [3]}]},
    }
    for match, patch in cases.items():
        refused_fast(glb({**header, **patch}, binary), "g.glb", UnsupportedFormatError, match)


def test_glb_too_many_nodes(sphere_glb: Any) -> None:
    header, binary = sphere_glb
    n = ml.MAX_GLB_NODES + 1
    g = {**header, "nodes": [{}] * n, "scenes": [{"nodes": list(range(n))}]}
    refused_fast(glb(g, binary), "n.glb", FileTooLargeError, "nodes, more than the limit")


def test_glb_json_chunk_over_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ml, "MAX_GLB_JSON_BYTES", 1000)
    data = glb({"asset": {"version": "2.0"}, "pad": "x" * 1000})
    refused_fast(data, "j.glb", FileTooLargeError, "JSON chunk is 1,0.. bytes")


def test_glb_compressed_geometry_is_refused(sphere_glb: Any) -> None:
    header, binary = sphere_glb
    g = {**header, "extensionsUsed": ["KHR_draco_mesh_compression"]}
    refused_fast(glb(g, binary), "d.glb", UnsupportedFormatError, "compressed geometry")


def test_glb_deep_json_is_a_format_error() -> None:
    data = glb({"asset": {"version": "2.0"}}).replace(b"{", b"[" * 100_000 + b"{", 1)
    refused_fast(data, "deep.glb", UnsupportedFormatError, "cannot parse deep.glb")


def _png(width: int, height: int) -> bytes:
    """A valid grey PNG of ``width x height`` zero pixels, compressed in slices (small)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    comp = zlib.compressobj(9)
    row = b"\0" * (width + 1)
    idat = b"".join(comp.compress(row * 500) for _ in range(height // 500)) + comp.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_glb_texture_is_never_decoded(sphere_glb: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    import PIL.Image

    header, binary = sphere_glb
    png = _png(12000, 12000)
    assert len(png) < 600_000  # 144 megapixels
    binary = binary + b"\0" * (-len(binary) % 4)
    g = json.loads(json.dumps(header))
    g["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(png)})
    g["buffers"][0]["byteLength"] = len(binary) + len(png)
    g["images"] = [{"bufferView": len(g["bufferViews"]) - 1, "mimeType": "image/png"}]
    g["textures"] = [{"source": 0}]
    g["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    g["meshes"][0]["primitives"][0]["material"] = 0
    opened: list[Any] = []
    monkeypatch.setattr(PIL.Image, "open", lambda *a, **k: opened.append(a))
    t0 = time.process_time()
    pts, _ = load_points_bytes(glb(g, binary + png), "tex.glb", n_samples=128)
    assert pts.shape == (128, 3)
    assert opened == [] and time.process_time() - t0 < 0.5


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
@pytest.mark.parametrize("count", [0, 1])
def test_ply_element_without_properties(fmt: str, count: int) -> None:
    verts = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n" if fmt == "ascii" else ""
    body = verts.encode() if verts else np.eye(4, 3, dtype="<f4").tobytes()
    data = (f"ply\nformat {fmt} 1.0\nelement junk {count}\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n").encode() + body
    refused_fast(data, "junk.ply", UnsupportedFormatError, "'junk' has no properties")


def test_mesh_counts_over_the_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ml, "MAX_MESH_FACES", 100)
    monkeypatch.setattr(ml, "MAX_MESH_VERTICES", 60)
    sphere = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices, 320 faces
    for ext in ("ply", "stl", "off", "obj"):
        raw = sphere.export(file_type=ext)
        refused_fast(raw.encode() if isinstance(raw, str) else bytes(raw), f"s.{ext}",
                     FileTooLargeError, "more than the limit of")
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(sphere).encode()
    refused_fast(ascii_stl, "a.stl", FileTooLargeError, "320 faces, more than the limit of 100")


def test_obj_polygons_count_as_triangles(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ml, "MAX_MESH_FACES", 5)
    monkeypatch.setattr(ml, "MAX_MESH_VERTICES", 8)
    poly = "".join(f"v {np.cos(t):.6f} {np.sin(t):.6f} {0.1 * (i % 2)}\n"
                   for i, t in enumerate(np.linspace(0, 6, 8, endpoint=False)))
    data = (poly + "f " + " ".join(str(i) for i in range(1, 9)) + "\n").encode()
    refused_fast(data, "p.obj", FileTooLargeError, "6 faces")


def test_off_header_is_read() -> None:
    refused_fast(b"OFF\n3000000000 1 0\n0 0 0\n", "h.off", FileTooLargeError, "3,000,000,000")
    refused_fast(b"OFF\n", "e.off", UnsupportedFormatError, "no 'n_vertices n_faces")
    refused_fast(b"COFF 3 -1 0\n", "n.off", UnsupportedFormatError, "negative counts")


# ------------------------------------------------------------------------------------------
# fuzz: every format's parser, random and mutated files


def _seeds() -> dict[str, bytes]:
    s = trimesh.creation.icosphere(subdivisions=1)
    out: dict[str, bytes] = {}
    for ext in ("obj", "off", "glb"):
        raw = s.export(file_type=ext)
        out[ext] = raw.encode() if isinstance(raw, str) else bytes(raw)
    out["ply-ascii"] = trimesh.exchange.ply.export_ply(s, encoding="ascii")
    out["ply-binary"] = trimesh.exchange.ply.export_ply(s, encoding="binary")
    out["stl-ascii"] = trimesh.exchange.stl.export_stl_ascii(s).encode()
    out["stl-binary"] = trimesh.exchange.stl.export_stl(s)
    pts = np.random.default_rng(0).normal(size=(20, 3))
    out["xyz"] = "".join(f"{x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in pts).encode()
    out["csv"] = ("x,y,z\n" + "".join(f"{x:.5f},{y:.5f},{z:.5f}\n" for x, y, z in pts)).encode()
    buf = io.BytesIO()
    np.save(buf, pts)
    out["npy"] = buf.getvalue()
    return out


SEEDS = _seeds()


@st.composite
def fuzz_file(draw: st.DrawFn) -> tuple[bytes, str]:
    kind = draw(st.sampled_from(sorted(SEEDS)))
    name = "f." + kind.split("-")[0]
    how = draw(st.sampled_from(["random", "mutate", "splice"]))
    if how == "random":
        return draw(st.binary(max_size=600)), name
    data = bytearray(SEEDS[kind])
    if how == "splice":  # insert header-like tokens where parsers read counts
        i = draw(st.integers(0, min(len(data), 1500)))  # mostly in the header
        token = draw(st.sampled_from([b"element junk 1\n", b"element junk 0\n", b"4294967295",
                                      b"-1", b"\xff" * 8, b'"count": 1e400', b"[[[[[[", b"nan",
                                      b"\0"]))
        data[i:i] = token
    for _ in range(draw(st.integers(0 if how == "splice" else 1, 8))):
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data[:draw(st.integers(1, len(data)))]), name


@settings(max_examples=400, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(fuzz_file())
def test_fuzz_every_format_gives_only_shapelib_errors(case: tuple[bytes, str]) -> None:
    data, name = case
    try:
        pts, _ = load_points_bytes(data, name, n_samples=64)
    except ShapelibError as exc:
        assert "\n" not in str(exc) and 400 <= exc.status < 500
    else:
        assert pts.ndim == 2 and pts.shape[1] in (2, 3) and np.isfinite(pts).all()


def test_every_seed_loads() -> None:
    """The fuzz seeds are valid files (else the mutations start from garbage)."""
    for kind, data in SEEDS.items():
        pts, _ = load_points_bytes(data, "f." + kind.split("-")[0], n_samples=32)
        assert pts.shape[0] >= 20, kind


def test_devices_and_fifos_are_refused_without_reading(tmp_path: Any) -> None:
    """Issue 17: ``/dev/zero`` (read until MemoryError) and a FIFO (blocks forever)."""
    import os

    from shapelib.errors import InvalidParameterError
    from shapelib.io import load_points

    (tmp_path / "zero.ply").symlink_to("/dev/zero")
    os.mkfifo(tmp_path / "scan.ply")
    for name in ("zero.ply", "scan.ply"):
        t0 = time.perf_counter()
        with pytest.raises(InvalidParameterError, match="not a regular file"):
            load_points(tmp_path / name)
        assert time.perf_counter() - t0 < 1.0
