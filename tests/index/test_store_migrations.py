"""Migrations: upgrade to head, autogenerate finds no difference, downgrade to base."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import inspect
from store_helpers import REPO

from index.db import make_engine
from index.errors import SchemaOutdated
from index.migrate import (
    alembic_config,
    alembic_schema_diff,
    current_revision,
    downgrade,
    ensure_schema,
    head_revision,
    schema_diff,
)


def test_upgrade_autogenerate_downgrade(backend: Any) -> None:
    engine = make_engine(backend.url("m"))
    assert current_revision(engine) is None
    assert ensure_schema(engine) == head_revision()
    assert current_revision(engine) == head_revision()
    assert alembic_schema_diff(engine) == [] and schema_diff(engine) == []
    tables = set(inspect(engine).get_table_names())
    assert {"specimens", "scans", "experiments", "index_state", "alembic_version"} <= tables
    downgrade(engine, "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    assert current_revision(engine) is None
    ensure_schema(engine)  # a database at base is empty again: migrated automatically
    assert alembic_schema_diff(engine) == [] and schema_diff(engine) == []
    engine.dispose()


def test_outdated_database_is_refused_until_upgrade(backend: Any) -> None:
    engine = make_engine(backend.url("o"))
    ensure_schema(engine)
    with engine.begin() as c:  # pretend an older revision created these tables
        c.exec_driver_sql("UPDATE alembic_version SET version_num = 'older'")
    with pytest.raises(SchemaOutdated, match="db upgrade"):
        ensure_schema(engine)
    engine.dispose()


def test_concurrent_first_opens_create_the_schema_once(backend: Any) -> None:
    # Several processes opening a new database at once: one migrates, the others wait.
    import subprocess
    import sys

    code = ("import sys; from index.db import make_engine; from index.migrate import "
            "ensure_schema; e = make_engine(sys.argv[1]); print(ensure_schema(e))")
    url = backend.url("race")
    procs = [subprocess.Popen([sys.executable, "-c", code, url], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(REPO)}) for _ in range(4)]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert out.strip() == head_revision()
    engine = make_engine(url)
    assert schema_diff(engine) == []
    engine.dispose()


def test_script_location_is_the_package() -> None:
    loc = Path(alembic_config().get_main_option("script_location") or "")
    assert (loc / "env.py").is_file() and (loc / "versions").is_dir()
    assert not (loc / "alembic.ini").exists()


def test_sqlite_pragmas(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'p.db'}", busy_timeout_s=7)
    with engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() == 7000
    engine.dispose()


def test_head_constant_matches_the_scripts() -> None:
    """Opening a database at head skips Alembic by comparing with ``HEAD_REVISION``; a new
    migration script must update that constant."""
    from index.migrate import HEAD_REVISION

    assert HEAD_REVISION == head_revision()


def test_a_migrated_sqlite_schema_is_known_in_sync_without_alembic(tmp_path: Path) -> None:
    """``check`` skips Alembic when the reflected schema is the models' own; a database that
    drifted from the models is still compared (and its differences named) by Alembic."""
    from index.migrate import sqlite_schema_is_models

    engine = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    ensure_schema(engine)
    assert sqlite_schema_is_models(engine)  # the fast path is taken on a database at head
    with engine.begin() as c:
        c.exec_driver_sql("ALTER TABLE specimens ADD COLUMN stray TEXT")
    assert not sqlite_schema_is_models(engine)
    diff = schema_diff(engine)
    assert repr(diff) == repr(alembic_schema_diff(engine)) and "stray" in repr(diff), diff
    engine.dispose()


@pytest.mark.parametrize("drift", ["DROP INDEX {index}", "ALTER TABLE scans ADD COLUMN x INT"])
def test_check_reports_a_schema_that_drifted(tmp_path: Path, drift: str) -> None:
    from index import ShapeDB

    with ShapeDB(tmp_path / "d.db", core="store_fakecore") as db:
        index = next(i["name"] for i in inspect(db.engine).get_indexes("experiments"))
        assert db.check()["ok"]
        with db.engine.begin() as c:
            c.exec_driver_sql(drift.format(index=index))
        rep = db.check()
    assert not rep["ok"] and any("schema differs from the models" in p
                                 for p in rep["problems"]), rep
