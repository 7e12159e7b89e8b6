"""Tests of shapelib.io: loading meshes and point files, saving points, and input safety."""

from __future__ import annotations

import io
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shapelib import io as sio
from shapelib.errors import (
    FileTooLargeError,
    InvalidParameterError,
    InvalidPointsError,
    ShapelibError,
    UnsupportedFormatError,
)
from shapelib.io import load_points, load_points_bytes, load_points_info, save_points

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SCANS = SHARED_DATA / "scans"
MESH_EXTS = ["ply", "stl", "obj", "off", "glb"]
TEXT_EXTS = ["xyz", "txt", "csv", "tsv", "pts"]


def _cloud(n: int = 300, d: int = 3, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, d)) * [3.0, 2.0, 1.0][:d]


def _export(geom: Any, ext: str) -> bytes:
    data = geom.export(file_type=ext)
    return data.encode() if isinstance(data, str) else bytes(data)


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=1.0)


# ------------------------------------------------------------------------------------------
# round trips


@pytest.mark.parametrize("ext", [*TEXT_EXTS, "npy", "ply"])
def test_save_load_round_trip_3d(tmp_path: Path, ext: str) -> None:
    pts = _cloud()
    path = tmp_path / f"cloud.{ext}"
    save_points(path, pts)
    out, info = load_points_info(path)
    np.testing.assert_array_equal(out, pts)  # 17 significant digits / float64: exact
    assert info["kind"] == "points" and info["sampling"] == "all-points"
    assert info["format"] == ext and info["source"] == path.name
    assert info["n_samples"] == info["n_vertices"] == len(pts) and info["n_faces"] == 0


@pytest.mark.parametrize("ext", [*TEXT_EXTS, "npy"])
def test_save_load_round_trip_2d(tmp_path: Path, ext: str) -> None:
    pts = _cloud(d=2)
    path = tmp_path / f"outline.{ext.upper()}"  # extensions are case-insensitive
    save_points(path, pts)
    np.testing.assert_array_equal(load_points(path), pts)


def test_save_rejects_2d_ply_and_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(InvalidParameterError, match="PLY"):
        save_points(tmp_path / "a.ply", _cloud(d=2))
    with pytest.raises(UnsupportedFormatError, match="supported: csv"):
        save_points(tmp_path / "a.doc", _cloud())
    with pytest.raises(InvalidPointsError, match="shape"):
        save_points(tmp_path / "a.xyz", np.ones((5, 4)))


@pytest.mark.parametrize("ext", MESH_EXTS)
def test_mesh_round_trip_samples_the_surface(
    tmp_path: Path, sphere: trimesh.Trimesh, ext: str
) -> None:
    path = tmp_path / f"sphere.{ext}"
    path.write_bytes(_export(sphere, ext))
    pts, info = load_points_info(path, n_samples=2000, seed=3)
    assert pts.shape == (2000, 3) and pts.dtype == np.float64
    r = np.linalg.norm(pts, axis=1)
    # flat facets of a level-3 icosphere lie between the inscribed and the unit sphere
    assert r.max() <= 1.0 + 1e-6 and r.min() > 0.98
    assert info["kind"] == "mesh" and info["sampling"] == "area-weighted"
    assert info["n_faces"] == len(sphere.faces) and info["n_samples"] == 2000
    assert info["seed"] == 3 and info["format"] == ext and info["source"] == path.name


def test_ply_without_faces_is_a_point_cloud(tmp_path: Path) -> None:
    pts = _cloud(123).astype(np.float32)
    path = tmp_path / "cloud.ply"
    path.write_bytes(_export(trimesh.PointCloud(pts), "ply"))
    out, info = load_points_info(path, n_samples=10)
    np.testing.assert_array_equal(out, pts.astype(np.float64))  # all points, in order
    assert info["kind"] == "points" and info["n_vertices"] == 123 and info["n_faces"] == 0


def test_glb_scene_meshes_are_concatenated(tmp_path: Path, sphere: trimesh.Trimesh) -> None:
    scene = trimesh.Scene()
    scene.add_geometry(sphere.copy(), node_name="a", transform=_shift(-10.0))
    scene.add_geometry(sphere.copy(), node_name="b", transform=_shift(10.0))
    path = tmp_path / "two.glb"
    path.write_bytes(_export(scene, "glb"))
    pts, info = load_points_info(path, n_samples=4000)
    left = pts[:, 0] < 0
    assert 0.4 < left.mean() < 0.6  # equal areas, equal shares
    np.testing.assert_allclose(np.abs(pts[:, 0]).mean(), 10.0, atol=0.1)
    assert info["n_faces"] == 2 * len(sphere.faces)


def _shift(x: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 3] = x
    return t


# ------------------------------------------------------------------------------------------
# sampling


def test_sampling_is_deterministic_per_seed(tmp_path: Path, sphere: trimesh.Trimesh) -> None:
    path = tmp_path / "s.ply"
    path.write_bytes(_export(sphere, "ply"))
    a = load_points(path, n_samples=500, seed=7)
    b = load_points(path, n_samples=500, seed=7)
    c = load_points(path, n_samples=500, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_sampling_is_area_weighted(tmp_path: Path) -> None:
    # big triangle (area 4.5) in the plane z = 0, small one (area 0.5) in the plane x = 5
    vertices = np.array(
        [[0, 0, 0], [3, 0, 0], [0, 3, 0], [5, 0, 0], [5, 1, 0], [5, 0, 1]], dtype=float
    )
    mesh = trimesh.Trimesh(vertices, [[0, 1, 2], [3, 4, 5]], process=False)
    path = tmp_path / "two.obj"
    path.write_bytes(_export(mesh, "obj"))
    n = 20000
    pts = load_points(path, n_samples=n, seed=0)
    share_big = float(np.mean(pts[:, 0] < 4.0))
    # binomial standard deviation sqrt(0.9 * 0.1 / n) ~ 0.002
    assert abs(share_big - 0.9) < 0.01
    on_big = pts[pts[:, 0] < 4.0]
    assert np.all(np.abs(on_big[:, 2]) < 1e-12) and np.all(on_big[:, :2].sum(axis=1) <= 3 + 1e-9)


@pytest.mark.parametrize(("n_samples", "seed"), [(0, 0), (-5, 0), (1.5, 0), (10, -1), (True, 0)])
def test_bad_sampling_arguments(tmp_path: Path, n_samples: object, seed: object) -> None:
    path = tmp_path / "c.xyz"
    save_points(path, _cloud())
    with pytest.raises(InvalidParameterError):
        load_points(path, n_samples=n_samples, seed=seed)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------
# point-file parsing


def test_text_variants_are_parsed(tmp_path: Path) -> None:
    expected = np.array([[1.0, 2.0, 3.0], [4.0, 5.5, 6.0], [-1.0, 0.0, 2.0], [0.5, 9.0, 1.0]])
    variants = {
        "header.csv": "x,y,z\n1,2,3\n4,5.5,6\n-1,0,2\n0.5,9,1\n",
        "spaces.csv": "x, y, z\n1, 2, 3\n4, 5.5, 6\n-1, 0, 2\n0.5, 9, 1\n",
        "semi.txt": "1;2;3\n4;5.5;6\n-1;0;2\n0.5;9;1\n",
        "tabs.tsv": "x\ty\tz\n1\t2\t3\n4\t5.5\t6\n-1\t0\t2\n0.5\t9\t1\n",
        "extra.xyz": "1 2 3 0 0 1 255\n4 5.5 6 0 0 1 255\n-1 0 2 0 1 0 9\n0.5 9 1 1 0 0 3\n",
        "count.pts": "4\n1 2 3 7\n4 5.5 6 7\n-1 0 2 7\n0.5 9 1 7\n",
        "comments.xyz": "# scan\n\n1 2 3\n// note\n4 5.5 6\n\n-1 0 2\n0.5 9 1\n",
        "crlf_bom.csv": "\ufeffx,y,z\r\n1,2,3\r\n4,5.5,6\r\n-1,0,2\r\n0.5,9,1\r\n",
        "trailing.csv": "1,2,3,\n4,5.5,6,\n-1,0,2,\n0.5,9,1,\n",
    }
    for fname, text in variants.items():
        path = tmp_path / fname
        path.write_text(text, encoding="utf-8", newline="")
        np.testing.assert_array_equal(load_points(path), expected, err_msg=fname)


def test_two_columns_give_2d_points(tmp_path: Path) -> None:
    path = tmp_path / "outline.csv"
    path.write_text("x,y\n0,0\n1,0\n1,1\n0,1\n")
    assert load_points(path).shape == (4, 2)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2 3\n4 five 6\n7 8 9\n", r"cannot parse bad\.xyz"),
        ("1 2 3\n4 5\n7 8 9\n", r"cannot parse bad\.xyz"),
        ("1\n2\n3\n", r"bad\.xyz"),
    ],
)
def test_garbled_text(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.xyz"
    path.write_text(text)
    with pytest.raises(ShapelibError, match=match) as info:
        load_points(path)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------------------------
# bad inputs


@pytest.mark.parametrize("ext", [*MESH_EXTS, *TEXT_EXTS, "npy"])
def test_empty_file(tmp_path: Path, ext: str) -> None:
    path = tmp_path / f"file.{ext}"
    path.write_bytes(b"")
    with pytest.raises(InvalidPointsError, match=rf"^file\.{ext} is empty$"):
        load_points(path)


def test_whitespace_only_and_header_only_files(tmp_path: Path) -> None:
    (tmp_path / "w.xyz").write_text("\n  \n\t\n")
    with pytest.raises(InvalidPointsError, match="empty"):
        load_points(tmp_path / "w.xyz")
    (tmp_path / "h.csv").write_text("x,y,z\n")
    with pytest.raises(InvalidPointsError, match="no points"):
        load_points(tmp_path / "h.csv")


def test_nan_rows_are_reported(tmp_path: Path) -> None:
    path = tmp_path / "nan.xyz"
    pts = _cloud(50)
    pts[[3, 9]] = np.nan
    pts[20, 1] = np.inf
    save_points(path, pts)
    with pytest.raises(InvalidPointsError, match=r"^nan\.xyz: points has 3 rows with NaN or inf"):
        load_points(path)


def test_identical_points_file(tmp_path: Path) -> None:
    path = tmp_path / "same.csv"
    save_points(path, np.tile([1.0, 2.0, 3.0], (20, 1)))
    with pytest.raises(InvalidPointsError, match="identical"):
        load_points(path)


def test_collinear_2d_and_3d_files(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 40)
    save_points(tmp_path / "line2.xyz", np.c_[t, 3 * t])
    save_points(tmp_path / "line3.npy", np.c_[t, 3 * t, -t])
    for name in ("line2.xyz", "line3.npy"):
        with pytest.raises(InvalidPointsError, match="collinear"):
            load_points(tmp_path / name)


def test_coplanar_file_suggests_2d_model(tmp_path: Path) -> None:
    pts = _cloud(100)
    pts[:, 2] = 4.0
    save_points(tmp_path / "flat.csv", pts)
    with pytest.raises(InvalidPointsError, match=r"coplanar: use the 2D model \(superellipse\)"):
        load_points(tmp_path / "flat.csv")


def test_flat_mesh_is_coplanar(tmp_path: Path) -> None:
    square = trimesh.Trimesh(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False
    )
    (tmp_path / "square.stl").write_bytes(_export(square, "stl"))
    with pytest.raises(InvalidPointsError, match="coplanar"):
        load_points(tmp_path / "square.stl")


def test_large_magnitude_cloud_is_accepted(tmp_path: Path) -> None:
    pts = _cloud() * 1e11 + 1e12
    save_points(tmp_path / "far.xyz", pts)
    np.testing.assert_array_equal(load_points(tmp_path / "far.xyz"), pts)


def test_unknown_and_missing_extension(tmp_path: Path) -> None:
    (tmp_path / "shape.doc").write_text("1 2 3\n")
    with pytest.raises(UnsupportedFormatError, match=r"shape\.doc.*supported: csv, glb, npy"):
        load_points(tmp_path / "shape.doc")
    (tmp_path / "noext").write_text("1 2 3\n")
    with pytest.raises(UnsupportedFormatError, match="no extension"):
        load_points(tmp_path / "noext")


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InvalidParameterError, match="file not found"):
        load_points(tmp_path / "nope.ply")
    (tmp_path / "dir.ply").mkdir()
    with pytest.raises(InvalidParameterError, match="is a directory"):
        load_points(tmp_path / "dir.ply")


def test_file_larger_than_max_bytes(tmp_path: Path) -> None:
    save_points(tmp_path / "c.xyz", _cloud())
    with pytest.raises(FileTooLargeError, match="more than the limit of 100 bytes"):
        load_points(tmp_path / "c.xyz", max_bytes=100)
    with pytest.raises(FileTooLargeError):
        load_points_bytes((tmp_path / "c.xyz").read_bytes(), "c.xyz", max_bytes=100)


@pytest.mark.parametrize(
    "data",
    [
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 1\n"
        b"property list uchar int vertex_indices\nend_header\n" + b"\xff" * 64,
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n1 2 3\nbanana 5 6\n7 8 9\n1 1 1\n",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",  # no end_header
        b"ply\nformat wobbly 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
        b"ply\nformat ascii 1.0\nelement vertex -3\nproperty float x\nend_header\n",
        b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4,
    ],
)
def test_garbled_ply(data: bytes) -> None:
    """Broken headers, broken bodies and non-PLY bytes all become one-line format errors."""
    with pytest.raises(UnsupportedFormatError, match=r"^cannot parse bad\.ply: ") as info:
        load_points_bytes(data, "bad.ply")
    assert "\n" not in str(info.value)


def test_ply_header_claiming_billions_fails_fast() -> None:
    data = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3000000000\n"
        b"property float x\nproperty float y\nproperty float z\nelement face 1\n"
        b"property list uchar int vertex_indices\nend_header\n" + b"\x00" * 1000
    )
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(FileTooLargeError, match="3,000,000,000 vertex"):
            load_points_bytes(data, "huge.ply")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 1.0
    assert peak < 5 * 2**20


def test_ply_header_claiming_more_than_the_file_holds() -> None:
    data = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n" + b"\x00" * 120
    )
    with pytest.raises(FileTooLargeError, match="1,000,000 vertex.*only 120 bytes"):
        load_points_bytes(data, "lie.ply")


def test_point_cloud_cap(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(sio, "MAX_CLOUD_POINTS", 100)
    for ext in ("ply", "xyz", "npy"):
        save_points(tmp_path / f"big.{ext}", _cloud(150))
        with pytest.raises(FileTooLargeError, match="150 points, more than the limit of 100"):
            load_points(tmp_path / f"big.{ext}")


def test_truncated_binary_stl(sphere: trimesh.Trimesh) -> None:
    data = _export(sphere, "stl")
    with pytest.raises(UnsupportedFormatError, match=r"cut\.stl: binary STL header claims"):
        load_points_bytes(data[:-7], "cut.stl")


def test_npy_with_pickled_objects_is_rejected() -> None:
    buf = io.BytesIO()
    np.save(buf, np.array([[1, 2, 3], [4, 5, {"x": 1}]], dtype=object), allow_pickle=True)
    with pytest.raises(UnsupportedFormatError, match="pickled object array"):
        load_points_bytes(buf.getvalue(), "evil.npy")


def test_npy_truncated_and_structured() -> None:
    buf = io.BytesIO()
    np.save(buf, _cloud())
    with pytest.raises(UnsupportedFormatError, match="truncated"):
        load_points_bytes(buf.getvalue()[:-100], "cut.npy")
    buf = io.BytesIO()
    np.save(buf, np.zeros(5, dtype=[("x", "f8"), ("y", "f8")]))
    with pytest.raises(UnsupportedFormatError, match="not real numbers"):
        load_points_bytes(buf.getvalue(), "rec.npy")


def test_npy_wrong_shape_goes_through_check_points() -> None:
    buf = io.BytesIO()
    np.save(buf, np.ones((10, 4)))
    with pytest.raises(InvalidPointsError, match=r"w\.npy: .*got \(10, 4\)"):
        load_points_bytes(buf.getvalue(), "w.npy")


# ------------------------------------------------------------------------------------------
# from memory


@pytest.mark.parametrize("ext", [*MESH_EXTS, *TEXT_EXTS, "npy"])
def test_load_points_bytes_equals_load_points(
    tmp_path: Path, sphere: trimesh.Trimesh, ext: str
) -> None:
    path = tmp_path / f"thing.{ext}"
    if ext in MESH_EXTS:
        path.write_bytes(_export(sphere, ext))
    else:
        save_points(path, _cloud())
    a, info_a = load_points_info(path, n_samples=700, seed=5)
    b, info_b = load_points_bytes(path.read_bytes(), f"/no/such/dir/thing.{ext}", 700, 5)
    np.testing.assert_array_equal(a, b)
    assert info_a == info_b


def test_load_points_bytes_argument_checks() -> None:
    with pytest.raises(InvalidParameterError, match="data must be bytes"):
        load_points_bytes("1 2 3", "a.xyz")  # type: ignore[arg-type]
    with pytest.raises(UnsupportedFormatError, match="supported"):
        load_points_bytes(b"1 2 3\n", "C:\\uploads\\a.exe")


_SEEDS: dict[str, bytes] = {}


def _seed_file(ext: str) -> bytes:
    """A small valid file of each format, to mutate."""
    if ext not in _SEEDS:
        if ext in MESH_EXTS:
            _SEEDS[ext] = _export(trimesh.creation.icosphere(subdivisions=1), ext)
        elif ext == "npy":
            buf = io.BytesIO()
            np.save(buf, _cloud(20))
            _SEEDS[ext] = buf.getvalue()
        else:
            _SEEDS[ext] = "x,y,z\n1,2,3\n4,5,6\n7,8,0\n1,0,0\n".replace(
                ",", {"tsv": "\t", "xyz": " "}.get(ext, ",")
            ).encode()
    return _SEEDS[ext]


@st.composite
def _fuzz_input(draw: st.DrawFn) -> tuple[bytes, str]:
    ext = draw(st.sampled_from([*MESH_EXTS, *TEXT_EXTS, "npy"]))
    if draw(st.booleans()):
        return draw(st.binary(max_size=512)), f"f.{ext}"
    data = bytearray(_seed_file(ext))
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255))
    cut = draw(st.integers(1, len(data)))
    return bytes(data[:cut]), f"f.{ext}"


@settings(
    max_examples=200,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(_fuzz_input())
def test_fuzz_only_shapelib_errors(case: tuple[bytes, str]) -> None:
    data, filename = case
    try:
        pts, _ = load_points_bytes(data, filename, n_samples=64)
    except ShapelibError as exc:
        assert "\n" not in str(exc)
    else:
        assert pts.ndim == 2 and pts.shape[1] in (2, 3) and np.isfinite(pts).all()


# ------------------------------------------------------------------------------------------
# real scans


def _scan_params() -> list[object]:
    if not SCANS.is_dir():
        reason = f"shared scans not found at {SCANS} (../shared/data is not part of the repo)"
        return [pytest.param(None, id="no-scans", marks=pytest.mark.skip(reason=reason))]
    files = sorted(p for p in SCANS.iterdir() if p.suffix.lower().lstrip(".") in sio.MESH_FORMATS)
    return [pytest.param(p, id=p.name) for p in files]


@pytest.mark.shared_data
@pytest.mark.parametrize("path", _scan_params())
def test_real_scans_load(path: Path) -> None:
    pts, info = load_points_info(path, n_samples=2048, seed=0)
    assert pts.shape == (2048, 3) and np.isfinite(pts).all()
    assert info["kind"] == "mesh" and info["n_faces"] > 0 and info["source"] == path.name
