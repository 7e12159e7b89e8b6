"""Hostile uploads to ``POST /specimens`` (issue 7): every one is refused with a 4xx error in
the common JSON shape, quickly, and stores nothing; file names never reach the filesystem."""

from __future__ import annotations

import io
import json
import os
import struct
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")

SLOW = 5.0  # seconds; every hostile request must be answered well within this


def count(client: Any) -> int:
    r = client.get("/specimens", params={"limit": 1000})
    assert r.status_code == 200, r.text
    return len(r.json()["specimens"])


def post(client: Any, filename: str, content: bytes, **data: Any) -> tuple[Any, float]:
    t = time.perf_counter()
    r = client.post("/specimens", files={"file": (filename, content)},
                    data={k: str(v) for k, v in data.items()})
    return r, time.perf_counter() - t


def refused(h: Any, client: Any, r: Any, dt: float, status: int | tuple[int, ...],
            before: int = 0) -> dict[str, Any]:
    """A 4xx in the error shape (one of ``status``), fast, nothing stored, no traceback."""
    statuses = (status,) if isinstance(status, int) else status
    assert r.status_code in statuses, (r.status_code, r.text[:500])
    err = h.assert_error(r, r.status_code)
    assert "Traceback" not in r.text and 'File "' not in r.text, r.text[:500]
    assert dt < SLOW, f"took {dt:.1f} s"
    assert count(client) == before
    return err


def small_ply(h: Any) -> bytes:
    pts = h.cloud(1, n=300)
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n")
    return head.encode() + h.xyz_bytes(pts)


# ------------------------------------------------------------------------------------------
# file names


TRAVERSAL = ["../../etc/passwd.ply", "..\\..\\x.ply", "/etc/passwd.ply", "C:\\Windows\\x.ply",
             "....//....//y.ply", "%2e%2e%2fetc%2fz.ply", "./../" * 20 + "deep.ply"]


@pytest.mark.parametrize("filename", TRAVERSAL)
def test_traversal_name_is_sanitised_and_writes_nothing(h: Any, make_client: Any,
                                                        tmp_path: Path, filename: str) -> None:
    client = make_client()
    outside = tmp_path.parent
    before_outside = set(os.listdir(outside))
    cwd_before = set(os.listdir("."))
    passwd = Path("/etc/passwd")
    mtime = passwd.stat().st_mtime if passwd.exists() else None
    r, dt = post(client, filename, small_ply(h))
    assert dt < 30
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        refused(h, client, r, 0.0, r.status_code)
    else:
        assert r.status_code == 201, r.text
        spec = client.get(f"/specimens/{r.json()['specimen_id']}").json()
        text = json.dumps(spec)
        name = spec.get("name") or spec.get("specimen", {}).get("name")
        assert name and "/" not in name and "\\" not in name and ".." not in name, name
        # no stored field keeps a directory part of the upload's name
        assert "etc/passwd" not in text and "..\\" not in text and "../" not in text, text
    assert set(os.listdir(outside)) == before_outside
    assert set(os.listdir(".")) == cwd_before
    if mtime is not None:
        assert passwd.stat().st_mtime == mtime


@pytest.mark.parametrize("filename", ["scan\x00.ply", "a.ply\x00.exe", "\x00", "x\x00/../y.ply"])
def test_nul_byte_in_name(h: Any, make_client: Any, filename: str) -> None:
    client = make_client()
    r, dt = post(client, filename, small_ply(h))
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        refused(h, client, r, dt, r.status_code)
    else:
        spec = client.get(f"/specimens/{r.json()['specimen_id']}").json()
        assert "\x00" not in spec["name"], spec["name"]


@pytest.mark.parametrize("filename", ["", "noext", ".ply", "x.exe", "x." + "a" * 5000,
                                      "a" * 5000 + ".ply"],
                         ids=["empty", "noext", "dotply", "exe", "long-ext", "long-stem"])
def test_bad_or_missing_extension(h: Any, make_client: Any, filename: str) -> None:
    client = make_client()
    r, dt = post(client, filename, small_ply(h))
    # 400: the multipart parser refuses an over-long part header
    refused(h, client, r, dt, (400, 413, 415, 422))


def test_overlong_name_field(h: Any, make_client: Any) -> None:
    client = make_client()
    r, dt = post(client, "a.ply", small_ply(h), name="n" * 10_000)
    refused(h, client, r, dt, 422)


# ------------------------------------------------------------------------------------------
# sizes


def test_oversized_body(h: Any, make_client: Any) -> None:
    client = make_client(max_upload_mb=1)
    r, dt = post(client, "big.xyz", b"0 0 0\n" * 500_000)  # 3 MB
    refused(h, client, r, dt, 413)


def test_oversized_body_from_environment(h: Any, make_client: Any,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SHAPELIB_MAX_UPLOAD_MB", "1")
    from fastapi.testclient import TestClient

    from api.app import create_app
    from api.settings import load_api_settings

    client_db = make_client()  # only to reuse the fixture's tmp db path
    db = client_db.app.state.services.settings.db
    with TestClient(create_app(load_api_settings(db=db))) as client:
        r, dt = post(client, "big.xyz", b"0 0 0\n" * 500_000)
        refused(h, client, r, dt, 413)


def _multipart(filename: str | bytes, content: bytes) -> tuple[bytes, str]:
    """A hand-built multipart body (the file name goes in raw, not escaped as httpx does)."""
    boundary = "hostileboundary1234"
    raw = filename if isinstance(filename, bytes) else filename.encode()
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
            "filename=\"").encode() + raw + (
            b"\"\r\nContent-Type: application/octet-stream\r\n\r\n") + content + (
            f"\r\n--{boundary}--\r\n").encode()
    return body, f"multipart/form-data; boundary={boundary}"




@pytest.mark.parametrize("raw", [
    pytest.param(b"scan\x00.ply", id="nul"),
    pytest.param(b"sc\x01an\x1b[31m.ply", id="control-chars"),
    pytest.param(b"../../\x00etc/passwd.ply", id="nul-traversal"),
    pytest.param(b"\xff\xfe.ply", id="non-utf8"),
    pytest.param(b"a\r\nX-Injected: 1\r\n.ply", id="crlf"),
    pytest.param(b"..%00/x.ply", id="pct-nul")])
def test_raw_hostile_name_bytes(h: Any, make_client: Any, tmp_path: Path, raw: bytes) -> None:
    """Raw NUL / non-UTF-8 / CR-LF bytes in the multipart file name (httpx would escape them)."""
    client = make_client()
    before_outside = set(os.listdir(tmp_path.parent))
    body, ctype = _multipart(raw, small_ply(h))
    t = time.perf_counter()
    r = client.post("/specimens", content=body, headers={"content-type": ctype})
    dt = time.perf_counter() - t
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        refused(h, client, r, dt, r.status_code)
    else:
        spec = client.get(f"/specimens/{r.json()['specimen_id']}").json()
        stored = [spec["name"], *(str(f.get("source")) for f in spec.get("fits", []))]
        for value in stored:
            assert not any(ord(ch) < 32 for ch in value), f"control character stored: {value!r}"
            assert "/" not in value and "\\" not in value, value
    assert set(os.listdir(tmp_path.parent)) == before_outside


@pytest.mark.parametrize("declared", ["100", "0", "-5", "abc"])
def test_lying_content_length(h: Any, make_client: Any, declared: str) -> None:
    client = make_client(max_upload_mb=1)
    body, ctype = _multipart("big.xyz", b"0 0 0\n" * 500_000)
    t = time.perf_counter()
    r = client.post("/specimens", content=body,
                    headers={"content-type": ctype, "content-length": declared})
    dt = time.perf_counter() - t
    assert r.status_code < 500, r.text
    refused(h, client, r, dt, (400, 413, 422))


def test_declared_too_large_is_refused_before_reading(h: Any, make_client: Any) -> None:
    client = make_client(max_upload_mb=1)
    body, ctype = _multipart("s.xyz", b"0 0 0\n1 1 1\n")
    t = time.perf_counter()
    r = client.post("/specimens", content=body,
                    headers={"content-type": ctype, "content-length": str(3_000_000)})
    refused(h, client, r, time.perf_counter() - t, 413)


def test_chunked_oversized_body(h: Any, make_client: Any) -> None:
    client = make_client(max_upload_mb=1)
    body, ctype = _multipart("big.xyz", b"0 0 0\n" * 500_000)

    def gen():  # no Content-Length: chunked
        for i in range(0, len(body), 65536):
            yield body[i:i + 65536]

    t = time.perf_counter()
    r = client.post("/specimens", content=gen(), headers={"content-type": ctype})
    refused(h, client, r, time.perf_counter() - t, 413)


# ------------------------------------------------------------------------------------------
# bombs: header claims and compressed content


def glb(gltf: dict[str, Any], binary: bytes = b"") -> bytes:
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(js), b"JSON") + js
    if binary:
        chunks += struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _gltf(count: int, byte_length: int, *, indices: bool = False,
          buffer_length: int | None = None) -> dict[str, Any]:
    g: dict[str, Any] = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": buffer_length if buffer_length is not None
                     else byte_length}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": byte_length}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": count,
                       "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 4}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0,
    }
    if indices:
        g["accessors"].append({"bufferView": 0, "componentType": 5125, "count": count,
                               "type": "SCALAR"})
        g["meshes"][0]["primitives"][0]["indices"] = 1
    return g


GLB_BOMBS = {
    "accessor-count-1e9": glb(_gltf(10**9, 36), b"\0" * 36),
    "view-and-buffer-1e12": glb(_gltf(10**9, 10**12), b"\0" * 36),
    "indices-1e9": glb(_gltf(10**9, 36, indices=True), b"\0" * 36),
    "buffer-claims-huge-no-bin": glb(_gltf(3, 36, buffer_length=2**40)),
    "negative-count": glb(_gltf(-1, 36), b"\0" * 36),
    "data-uri-buffer": glb({**_gltf(10**9, 36),
                            "buffers": [{"byteLength": 10**12,
                                         "uri": "data:application/octet-stream;base64,"
                                                + "AAAA" * 12}]}),
    "json-length-lies": struct.pack("<4sII", b"glTF", 2, 2**31) + struct.pack(
        "<I4s", 2**31, b"JSON") + b"{}",
    "nested-json": glb({"asset": {"version": "2.0"}, "x": json.loads("[" * 50 + "]" * 50)}),
}


@pytest.mark.parametrize("case", sorted(GLB_BOMBS))
def test_glb_bombs(h: Any, make_client: Any, case: str) -> None:
    client = make_client()
    r, dt = post(client, "bomb.glb", GLB_BOMBS[case])
    refused(h, client, r, dt, (413, 415, 422))


def zip_bomb(size: int = 200 * 2**20) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        with z.open("scan.ply", "w", force_zip64=True) as f:
            block = b"\0" * 2**20
            for _ in range(size // len(block)):
                f.write(block)
    return buf.getvalue()


@pytest.fixture(scope="module")
def bomb() -> bytes:
    data = zip_bomb()
    assert len(data) < 1_000_000  # 200 MB of zeros, a fraction of 1 MB compressed
    return data


@pytest.mark.parametrize("filename,status", [("bomb.zip", (415,)), ("bomb.ply", (413, 415, 422)),
                                             ("bomb.glb", (413, 415, 422)),
                                             ("bomb.obj", (413, 415, 422)),
                                             ("bomb.stl", (413, 415, 422)),
                                             ("bomb.xyz", (413, 415, 422)),
                                             ("bomb.npy", (413, 415, 422))])
def test_zip_bomb(h: Any, make_client: Any, bomb: bytes, filename: str,
                  status: tuple[int, ...]) -> None:
    client = make_client()
    r, dt = post(client, filename, bomb)
    refused(h, client, r, dt, status)


def test_gzip_content_encoding_is_not_inflated(h: Any, make_client: Any) -> None:
    import gzip

    client = make_client(max_upload_mb=1)
    payload = gzip.compress(b"0 0 0\n" * 2_000_000)  # 12 MB inflated
    body, ctype = _multipart("g.xyz", payload)
    t = time.perf_counter()
    r = client.post("/specimens", content=body,
                    headers={"content-type": ctype, "content-encoding": "gzip"})
    refused(h, client, r, time.perf_counter() - t, (413, 415, 422))


def test_ply_header_claims_1e9_vertices(h: Any, make_client: Any) -> None:
    client = make_client()
    for fmt in ("ascii", "binary_little_endian"):
        head = (f"ply\nformat {fmt} 1.0\nelement vertex 1000000000\nproperty float x\n"
                "property float y\nproperty float z\nend_header\n").encode()
        r, dt = post(client, "huge.ply", head + b"\0" * 1200)
        refused(h, client, r, dt, (413, 415, 422))


def test_ply_header_claims_1e9_faces(h: Any, make_client: Any) -> None:
    client = make_client()
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 1000000000\n"
            b"property list uchar int vertex_indices\nend_header\n")
    r, dt = post(client, "huge.ply", head + b"\0" * 36 + b"\3" + b"\0" * 12)
    refused(h, client, r, dt, (413, 415, 422))


def test_stl_binary_claims_1e9_triangles(h: Any, make_client: Any) -> None:
    client = make_client()
    data = b"\0" * 80 + struct.pack("<I", 10**9) + b"\0" * 50 * 3
    r, dt = post(client, "huge.stl", data)
    refused(h, client, r, dt, (413, 415, 422))


def test_stl_ascii_disguise_with_huge_count(h: Any, make_client: Any) -> None:
    client = make_client()
    data = b"solid x" + b" " * 73 + struct.pack("<I", 10**9) + b"\0" * 50 * 3
    r, dt = post(client, "huge.stl", data)
    refused(h, client, r, dt, (413, 415, 422))


def test_npy_header_claims_huge_shape(h: Any, make_client: Any) -> None:
    client = make_client()
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000, 3), }"
    header += b" " * (-(len(header) + 11) % 64) + b"\n"
    data = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + b"\0" * 240
    r, dt = post(client, "huge.npy", data)
    refused(h, client, r, dt, (413, 415, 422))


def test_npy_object_array_refused(h: Any, make_client: Any) -> None:
    client = make_client()
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    r, dt = post(client, "pickle.npy", buf.getvalue())
    refused(h, client, r, dt, (415, 422))


def test_obj_with_huge_face_indices(h: Any, make_client: Any) -> None:
    client = make_client()
    data = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 1000000000\n"
    r, dt = post(client, "x.obj", data)
    refused(h, client, r, dt, (413, 415, 422))


def test_text_with_one_enormous_line(h: Any, make_client: Any) -> None:
    client = make_client(max_upload_mb=5)
    r, dt = post(client, "x.xyz", b"1 " * 2_000_000)
    refused(h, client, r, dt, (413, 415, 422))


# ------------------------------------------------------------------------------------------
# form fields and empty files


@pytest.mark.parametrize("meta", ["not json", "{", "[1, 2]", "42", "null", '"str"',
                                  "{" * 10_000 + "}" * 10_000])
def test_meta_not_a_json_object(h: Any, make_client: Any, meta: str) -> None:
    client = make_client()
    r, dt = post(client, "a.ply", small_ply(h), meta=meta)
    refused(h, client, r, dt, 422)


@pytest.mark.parametrize("options", ["nope", "[]", '{"no_such_option": 1}'])
def test_options_bad(h: Any, make_client: Any, options: str) -> None:
    client = make_client()
    r, dt = post(client, "a.ply", small_ply(h), options=options)
    refused(h, client, r, dt, (400, 422))


@pytest.mark.parametrize("filename", ["empty.ply", "empty.xyz", "empty.stl", "empty.glb",
                                      "empty.npy", "empty.csv"])
@pytest.mark.parametrize("content", [b"", b"   \n\t\n"])
def test_empty_file(h: Any, make_client: Any, filename: str, content: bytes) -> None:
    client = make_client()
    r, dt = post(client, filename, content)
    refused(h, client, r, dt, (415, 422))


def test_missing_file_field(h: Any, make_client: Any) -> None:
    client = make_client()
    t = time.perf_counter()
    r = client.post("/specimens", data={"name": "x"})
    refused(h, client, r, time.perf_counter() - t, 422)


def test_not_multipart(h: Any, make_client: Any) -> None:
    client = make_client()
    t = time.perf_counter()
    r = client.post("/specimens", content=b"0 0 0\n", headers={"content-type": "text/plain"})
    refused(h, client, r, time.perf_counter() - t, (415, 422))


def test_rejections_leave_a_working_store(h: Any, make_client: Any) -> None:
    """After a run of hostile uploads a real one still goes through (no half-written state)."""
    client = make_client(max_upload_mb=1)
    for name, content in [("a.ply", b"ply\nformat ascii 1.0\nelement vertex 1000000000\n"
                                     b"property float x\nend_header\n"),
                          ("b.glb", GLB_BOMBS["accessor-count-1e9"]),
                          ("c.xyz", b""), ("d.xyz", b"0 0 0\n" * 300_000)]:
        r, _ = post(client, name, content)
        assert 400 <= r.status_code < 500, r.text
    assert count(client) == 0
    h.upload(client, "ok", h.cloud(2, n=400))
    assert count(client) == 1
