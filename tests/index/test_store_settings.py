"""Settings: bare paths or URLs, environment, index directory placement."""

from __future__ import annotations

from pathlib import Path

import pytest

from index import BadRequest, ShapeDB
from index.settings import load_settings, to_url


def test_bare_path_and_url(tmp_path: Path) -> None:
    assert to_url(tmp_path / "a.db") == f"sqlite:///{tmp_path / 'a.db'}"
    assert to_url("postgresql+psycopg://u@h/db") == "postgresql+psycopg://u@h/db"


def test_env_and_defaults(tmp_path: Path) -> None:
    s = load_settings(env={"SHAPELIB_DB": str(tmp_path / "x.db")})
    assert s.url.endswith("x.db") and s.index_dir == tmp_path / "x.db.faiss"
    s = load_settings(env={"SHAPELIB_DB": f"sqlite:///{tmp_path / 'y.db'}",
                           "SHAPELIB_INDEX_DIR": str(tmp_path / "idx")})
    assert s.index_dir == tmp_path / "idx"
    assert load_settings(env={}).url.endswith("/shapelib.db")
    assert load_settings("sqlite://", env={}).index_dir is None
    # explicit argument beats the environment
    assert load_settings(tmp_path / "z.db", env={"SHAPELIB_DB": "other.db"}).url.endswith("z.db")


def test_settings_not_built_at_import(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("SHAPELIB_DB", str(tmp_path / "late.db"))
    assert load_settings().url.endswith("late.db")


def test_bad_locations(tmp_path: Path) -> None:
    with pytest.raises(BadRequest, match="does not exist"):
        ShapeDB(tmp_path / "no" / "such" / "dir.db")
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"this is not a database" * 100)
    with pytest.raises(BadRequest, match="cannot open"):
        ShapeDB(garbage)


def test_memory_database() -> None:
    with ShapeDB("sqlite://", core="store_fakecore") as db:
        import numpy as np

        item = db.ingest_points(np.random.default_rng(0).standard_normal((50, 3)), name="m")
        assert item["status"] == "stored"
        assert db.check()["ok"]


def test_an_unknown_database_dialect_is_a_bad_request() -> None:
    with pytest.raises(BadRequest, match="invalid database 'foo://'.*foo"):
        ShapeDB("foo://")
