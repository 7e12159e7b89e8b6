"""Fuzzing ``POST /specimens`` and ``POST /search`` with hypothesis (issue 7).

Random bytes under every supported extension, mutated valid files (bit flips, truncation,
splices) and random names / labels / meta: the server never answers 5xx, every 4xx is the
common JSON error shape without a traceback, and a rejected upload stores nothing.
Seeded (``derandomize``) so CI runs the same examples every time.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")
hypothesis = pytest.importorskip("hypothesis", reason="hypothesis (test extra) is not installed")

from fastapi.testclient import TestClient  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from api.app import create_app  # noqa: E402
from api.settings import ApiSettings  # noqa: E402
from shapelib.io import MESH_FORMATS, POINT_FORMATS  # noqa: E402

EXTS = sorted(MESH_FORMATS + POINT_FORMATS)
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def fz(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One app on a fresh database for the whole module (examples share it)."""
    with pytest.MonkeyPatch.context() as mp:
        for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_MAX_UPLOAD_MB",
                    "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_CORE",
                    "SHAPELIB_JOBS_PATH"):
            mp.delenv(var, raising=False)
        db = tmp_path_factory.mktemp("fuzz") / "api.db"
        with TestClient(create_app(ApiSettings(db=str(db), max_upload_mb=2)),
                        raise_server_exceptions=False) as client:
            yield client


def n_specimens(client: TestClient) -> int:
    r = client.get("/specimens", params={"limit": 1000})
    assert r.status_code == 200, r.text
    return len(r.json()["specimens"])


def check(client: TestClient, r: Any, before: int) -> None:
    """The invariants of every fuzzed answer."""
    assert r.status_code < 500, (r.status_code, r.text[:500])
    assert "Traceback" not in r.text and 'File "/' not in r.text, r.text[:500]
    if r.status_code >= 400:
        body = r.json()
        assert set(body) == {"error"}, body
        err = body["error"]
        assert set(err) == {"code", "message", "status"}, err
        assert err["status"] == r.status_code and isinstance(err["message"], str), err
        assert isinstance(err["code"], str) and err["code"], err
        assert n_specimens(client) == before, "a rejected upload stored something"
    else:
        assert r.status_code in (200, 201, 202), r.text


# ------------------------------------------------------------------------------------------
# seeds: small valid files of each kind


def _cloud(n: int = 300, seed: int = 0) -> np.ndarray:
    import shapelib

    return shapelib.generate("superquadric", size=(1, 0.7, 0.5), eps=(0.6, 1.2), n=n, seed=seed)


def _xyz(pts: np.ndarray) -> bytes:
    buf = io.StringIO()
    np.savetxt(buf, pts, fmt="%.6g")
    return buf.getvalue().encode()


def _ply_ascii(pts: np.ndarray) -> bytes:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n")
    return head.encode() + _xyz(pts)


def _seeds() -> dict[str, bytes]:
    import trimesh

    pts = _cloud()
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.apply_scale((1.0, 0.7, 0.5))
    buf = io.BytesIO()
    np.save(buf, pts)
    return {
        "xyz": _xyz(pts),
        "csv": b"x,y,z\n" + _xyz(pts).replace(b" ", b","),
        "npy": buf.getvalue(),
        "ply": _ply_ascii(pts),
        "ply-bin": mesh.export(file_type="ply"),
        "stl": mesh.export(file_type="stl"),
        "stl-ascii": mesh.export(file_type="stl_ascii").encode()
        if isinstance(mesh.export(file_type="stl_ascii"), str)
        else mesh.export(file_type="stl_ascii"),
        "obj": mesh.export(file_type="obj").encode(),
        "off": mesh.export(file_type="off").encode(),
        "glb": mesh.export(file_type="glb"),
    }


SEEDS = _seeds()


def _ext(kind: str) -> str:
    return kind.split("-")[0]




@st.composite
def mutated(draw: st.DrawFn, kinds: tuple[str, ...] | None = None) -> tuple[str, bytes]:
    """A valid seed file with a few random corruptions."""
    kind = draw(st.sampled_from(sorted(kinds or SEEDS)))
    data = bytearray(SEEDS[kind])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "truncate", "insert", "delete", "dup", "int"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "truncate":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 64))]
        elif op == "dup":
            j = draw(st.integers(i, min(len(data), i + 256)))
            data[i:i] = data[i:j] * draw(st.integers(1, 8))
        else:  # overwrite with an extreme 32-bit integer (counts, offsets, lengths)
            val = draw(st.sampled_from([0, 1, 2**31 - 1, 2**32 - 1, 10**9, 2**16]))
            data[i:i + 4] = val.to_bytes(4, "little")
    return _ext(kind), bytes(data)


names = st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=40)


@settings(FUZZ, max_examples=60)
@given(ext=st.sampled_from(EXTS), content=st.binary(max_size=2048), stem=names)
def test_random_bytes_never_5xx(fz: TestClient, ext: str, content: bytes, stem: str) -> None:
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": (f"{stem}.{ext}", content)})
    check(fz, r, before)


@settings(FUZZ, max_examples=40)
@given(ext=st.sampled_from(EXTS), magic=st.sampled_from(
    [b"ply\nformat ascii 1.0\n", b"ply\nformat binary_little_endian 1.0\n", b"solid x\n",
     b"glTF\x02\x00\x00\x00", b"\x93NUMPY\x01\x00", b"OFF\n", b"v 0 0 0\n", b"PK\x03\x04"]),
       tail=st.binary(max_size=512))
def test_magic_prefixed_garbage_never_5xx(fz: TestClient, ext: str, magic: bytes,
                                          tail: bytes) -> None:
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": (f"g.{ext}", magic + tail)})
    check(fz, r, before)


ALL_KINDS = tuple(SEEDS)


@settings(FUZZ, max_examples=120)
@given(case=mutated(ALL_KINDS))
def test_mutated_valid_files_never_5xx(fz: TestClient, case: tuple[str, bytes]) -> None:
    ext, data = case
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": (f"m.{ext}", data)}, data={"name": "m"})
    check(fz, r, before)


def test_obj_vertex_with_two_coordinates(fz: TestClient) -> None:
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": ("bad.obj", b"v 0 0 0\nv 1 0 0\nv 0 1\nf 1 2 3\n")})
    check(fz, r, before)


@settings(FUZZ, max_examples=60)
@given(case=mutated(("obj",)))
def test_mutated_obj_never_5xx(fz: TestClient, case: tuple[str, bytes]) -> None:
    ext, data = case
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": (f"m.{ext}", data)}, data={"name": "m"})
    check(fz, r, before)


@settings(FUZZ, max_examples=40)
@given(case=mutated(ALL_KINDS))
def test_mutated_files_search_never_5xx(fz: TestClient, case: tuple[str, bytes]) -> None:
    ext, data = case
    before = n_specimens(fz)
    r = fz.post("/search", files={"file": (f"q.{ext}", data)})
    check(fz, r, before)
    assert n_specimens(fz) == before  # a search never stores


@settings(FUZZ, max_examples=40)
@given(filename=st.text(max_size=60), name=st.one_of(st.none(), names),
       label=st.one_of(st.none(), names),
       meta=st.one_of(st.none(), st.text(max_size=40),
                      st.dictionaries(st.text(max_size=8), st.integers(), max_size=3)
                      .map(lambda d: __import__("json").dumps(d))),
       seed=st.one_of(st.none(), st.integers(-5, 2**63 - 1).map(str), st.text(max_size=5)))
def test_random_form_fields_never_5xx(fz: TestClient, filename: str, name: str | None,
                                      label: str | None, meta: str | None,
                                      seed: str | None) -> None:
    data = {k: v for k, v in {"name": name, "label": label, "meta": meta, "seed": seed}.items()
            if v is not None}
    before = n_specimens(fz)
    r = fz.post("/specimens", files={"file": (filename or "x.xyz", SEEDS["xyz"])}, data=data)
    check(fz, r, before)
    if r.status_code in (200, 201):
        spec = fz.get(f"/specimens/{r.json()['specimen_id']}")
        assert spec.status_code == 200, spec.text


def test_fuzz_wrote_nothing_outside(fz: TestClient) -> None:
    """The fuzzed file names were never used as paths (nothing new in the working dir)."""
    assert not any(p.startswith("m.") or p.startswith("g.") for p in os.listdir("."))
    assert Path(".").resolve().exists()
