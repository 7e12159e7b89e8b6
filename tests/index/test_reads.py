"""The read path (:mod:`index.reads`): one SQL text per read, run by ``sqlite3`` on a SQLite
file and by the SQLAlchemy engine elsewhere, must give the same answers; its column decoding
must agree with the models; the schema constants of :mod:`index.schema` must be those of a
freshly migrated database."""

from __future__ import annotations

import hashlib
import json
import shutil
import string
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from store_helpers import FAKE, write_clouds

from index import ShapeDB
from index.reads import (
    BOOL_COLUMNS,
    DATETIME_COLUMNS,
    JSON_COLUMNS,
    EngineReads,
    SqliteReads,
    signature_values,
)


def test_decoding_by_column_name_agrees_with_every_model_column() -> None:
    from sqlalchemy import JSON, Boolean, DateTime

    from index.models import Base

    kinds: dict[str, set[str]] = {"json": set(), "datetime": set(), "bool": set(),
                                  "other": set()}
    for table in Base.metadata.tables.values():
        for col in table.columns:
            kind = ("json" if isinstance(col.type, JSON) else
                    "datetime" if isinstance(col.type, DateTime) else
                    "bool" if isinstance(col.type, Boolean) else "other")
            kinds[kind].add(col.name)
    assert kinds["json"] == JSON_COLUMNS
    assert kinds["datetime"] == DATETIME_COLUMNS
    assert kinds["bool"] == BOOL_COLUMNS
    # a name decoded one way is never a column of another type in another table
    assert not (kinds["other"] & (JSON_COLUMNS | DATETIME_COLUMNS | BOOL_COLUMNS))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(width=32, allow_nan=True, allow_infinity=True), max_size=64))
def test_signature_values_are_the_codec_s_array(values: list[float]) -> None:
    from index.codec import signature_array, signature_bytes

    blob = signature_bytes(np.array(values, np.float32))
    got, want = signature_values(blob), signature_array(blob).tolist()
    assert len(got) == len(want)
    assert all(g == w or (g != g and w != w) for g, w in zip(got, want, strict=True))


_PATH_CHARS = string.ascii_letters + string.digits + " -_.+~,=:;!$&'()[]{}é中"


@settings(max_examples=200, deadline=None)
@given(st.lists(st.text(_PATH_CHARS, min_size=1, max_size=12), min_size=1, max_size=4))
def test_sqlite_file_of_a_bare_path_is_make_url_s(parts: list[str]) -> None:
    """``sqlite_file`` reads the URLs ``to_url`` makes without SQLAlchemy; it must answer as
    ``make_url`` does."""
    from sqlalchemy.engine import make_url

    from index.settings import SQLITE_FILE_PREFIX, sqlite_file

    url = SQLITE_FILE_PREFIX + "/" + "/".join(parts)
    assert sqlite_file(url) == Path(str(make_url(url).database))


def test_head_schema_digest_is_that_of_a_freshly_migrated_database(tmp_path: Path) -> None:
    """A new migration script must update ``HEAD_SQLITE_SCHEMA_SHA256`` (``check`` then
    knows a database at head without SQLAlchemy)."""
    from index.db import make_engine
    from index.migrate import ensure_schema, sqlite_schema_is_models
    from index.schema import (
        HEAD_SQLITE_SCHEMA_SHA256,
        sqlite_schema_is_head,
        sqlite_schema_text,
    )

    engine = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    ensure_schema(engine)  # Alembic, from an empty file
    assert sqlite_schema_is_models(engine)
    reads = SqliteReads(tmp_path / "a.db")
    digest = hashlib.sha256(sqlite_schema_text(reads).encode()).hexdigest()
    assert digest == HEAD_SQLITE_SCHEMA_SHA256, sqlite_schema_text(reads)
    assert sqlite_schema_is_head(reads)
    with engine.begin() as c:
        c.exec_driver_sql("CREATE INDEX ix_stray ON scans (dim)")
    assert not sqlite_schema_is_head(reads)
    reads.close()
    engine.dispose()


# -- the same reads through both classes ----------------------------------------------------
def _library(tmp: Path) -> Path:
    """A SQLite database with labels, metadata, two spaces (3-D and 2-D clouds), a rerun
    and a deleted one (fits 1-5 original, 6 a rerun of 1, 7 deleted)."""
    scans = tmp / "scans"
    files = write_clouds(scans, 4)
    flat = scans / "flat.npy"
    np.save(flat, np.random.default_rng(7).standard_normal((120, 2)) * [3.0, 1.0])
    with ShapeDB(tmp / "lib.db", core=FAKE) as db:
        db.ingest(files[:2], label="molar", meta={"site": "A", "n": 1})
        db.ingest(files[2:], meta={"site": "B"})
        db.ingest([flat], label="outline")
        db.rerun(fit_id=1, progress=False)
        assert db.rerun(fit_id=1, progress=False)[0]["new_fit_id"] == 7
        db.delete_fit(7)
    return tmp / "lib.db"


def _engine_path(db: ShapeDB) -> ShapeDB:
    """``db`` reading through its SQLAlchemy engine instead of ``sqlite3``."""
    assert isinstance(db.reads, SqliteReads)
    db.fast = None
    db.reads = EngineReads(lambda: db.engine)
    return db


READS: list[tuple[str, Any]] = [
    ("list_fits", lambda db: db.list_fits()),
    ("list_fits all", lambda db: db.list_fits(all_fits=True)),
    ("list_fits label", lambda db: db.list_fits(label="molar", all_fits=True)),
    ("list_fits space page", lambda db: db.list_fits(space="fake-3d-v1", after=1, limit=2)),
    ("get_fit", lambda db: db.get_fit(1)),
    ("get_fit rerun", lambda db: db.get_fit(6)),
    ("get_specimen", lambda db: db.get_specimen(db.find_specimen("s000"))),
    ("find_specimen id", lambda db: db.find_specimen("2")),
    ("list_specimens", lambda db: db.list_specimens(limit=2)),
    ("list_specimens label after", lambda db: db.list_specimens(label="molar", after=1)),
    ("spaces", lambda db: db.spaces()),
    ("specimen_label", lambda db: [db.specimen_label("s001"), db.specimen_label("nope")]),
    ("count_fits", lambda db: db.count_fits()),
    ("scan_points", lambda db: db.scan_points(2).tolist()),
    ("fit_ids label", lambda db: db.fit_ids(space="fake-3d-v1", label="molar").tolist()),
    ("fit_ids where", lambda db: db.fit_ids(space="fake-3d-v1", where={"site": "B"}).tolist()),
    ("fit_ids where number", lambda db: db.fit_ids(space="fake-3d-v1",
                                                   where={"n": "1"}).tolist()),
    ("choose_space", lambda db: [db.choose_space(), db.choose_space(point_dim=2)]),
    ("reference_config", lambda db: db.reference_config("fake-3d-v1")),
    ("describe", lambda db: db.describe([1, 2, 5, 99])),
    ("query fit", lambda db: db.query(fit_id=2, k=3)),
    ("query fit label", lambda db: db.query(fit_id=2, k=3, label="molar", all_fits=True)),
    ("check", lambda db: db.check()),
    ("index spaces", lambda db: [tuple(s) for s in db.index.spaces()]),
    ("export", lambda db: _exported(db)),
    ("export label", lambda db: _exported(db, label="molar")),
]


def _exported(db: ShapeDB, **kwargs: Any) -> str:
    path = Path(str(db.settings.sqlite_path)).with_suffix(".jsonl")
    db.export(path, **kwargs)
    return path.read_text()


def _answer(fn: Any, db: ShapeDB) -> str:
    try:
        return json.dumps(fn(db), default=str)
    except Exception as exc:  # an error must be the same error too
        return f"{type(exc).__name__}: {exc}"


def test_every_read_is_the_same_through_sqlite3_and_the_engine(tmp_path: Path) -> None:
    lib = _library(tmp_path)
    shutil.copytree(tmp_path / "lib.db.faiss", tmp_path / "copy.db.faiss")
    shutil.copy(lib, tmp_path / "copy.db")
    with ShapeDB(lib, core=FAKE, create=False) as a, \
            ShapeDB(tmp_path / "copy.db", core=FAKE, create=False) as b:
        _engine_path(b)
        for name, fn in READS:
            got_a, got_b = _answer(fn, a), _answer(fn, b)
            assert got_a == got_b.replace("copy.db", "lib.db"), name
            assert "Error" not in got_a or name == "find_specimen id", (name, got_a)
    # the answers are about the database built (not empty lists that agree trivially)
    with ShapeDB(lib, core=FAKE, create=False) as a:
        assert [f["fit_id"] for f in a.list_fits(all_fits=True)] == [1, 2, 3, 4, 5, 6]
        assert a.get_fit(6)["rerun_of"] == 1 and a.get_fit(1)["reruns"] == [6]
        assert a.fit_ids(space="fake-3d-v1", where={"site": "B"}).tolist() == [3, 4]
        assert a.check()["ok"]


CLI_READS = [["list", "--json"], ["list", "--all-fits"], ["show", "--fit", "1", "--json"],
             ["show", "--fit", "6"], ["show", "s000", "--json"], ["show", "2"],
             ["specimens", "--json"], ["spaces", "--json"], ["query", "--fit", "2", "--json"],
             ["query", "--fit", "2", "--label", "molar"], ["check", "--json"],
             ["check", "--quick"], ["show", "--fit", "7"], ["show", "nobody"]]


def test_every_read_command_prints_the_same_through_both_paths(
        tmp_path: Path, cli_runner: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    lib = _library(tmp_path)
    outputs: dict[str, list[tuple[int, str]]] = {}
    real_init = ShapeDB.__init__

    def init(self: ShapeDB, *args: Any, **kwargs: Any) -> None:
        real_init(self, *args, **kwargs)
        _engine_path(self)

    for path in ("sqlite3", "engine"):
        if path == "engine":
            monkeypatch.setattr(ShapeDB, "__init__", init)
        monkeypatch.setenv("SHAPELIB_CORE", FAKE)
        outputs[path] = []
        for args in CLI_READS:
            res = cli_runner(*args, "--db", str(lib))
            outputs[path].append((res.exit_code, res.output))
    for args, a, b in zip(CLI_READS, outputs["sqlite3"], outputs["engine"], strict=True):
        assert a == b, args
    codes = [c for c, _ in outputs["sqlite3"]]
    assert codes == [0] * 12 + [1, 1], codes  # unknown fit and specimen: one error line each
