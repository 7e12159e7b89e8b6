"""Engines and sessions: SQLite with WAL, foreign keys and a busy timeout; PostgreSQL as is.

SQLite write transactions start with ``BEGIN IMMEDIATE`` (sessions from
:func:`write_session`), so two writer processes queue on the busy timeout instead of failing
with "database is locked" when a deferred read transaction tries to upgrade to a write lock.

Read transactions (:func:`read_session`) see one consistent snapshot on both backends: SQLite
WAL readers do by design; on PostgreSQL they run at ``REPEATABLE READ`` (the default ``READ
COMMITTED`` takes a new snapshot per statement, so an ``index_state`` row and the vectors read
after it could disagree).  Writes stay at PostgreSQL's ``READ COMMITTED``: the counters are
bumped with ``seq = seq + n``, which is atomic under row locks.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session
from sqlalchemy.pool import StaticPool

from .sqlitefile import FileAccess, file_access

#: Execution option that makes a SQLite transaction start with ``BEGIN IMMEDIATE``.
IMMEDIATE = "shapelib_begin_immediate"


def make_engine(url: str, *, busy_timeout_s: float = 60.0,
                access: FileAccess | None = None) -> Engine:
    """Create the engine for ``url``; SQLite connections get WAL, foreign keys, busy timeout.

    ``access`` (of a SQLite file, from :func:`file_access`) with ``read_only``: every
    connection opens the file read-only (``mode=ro``), and a write fails with SQLite's
    "attempt to write a readonly database".
    """
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        # pre-ping: a pooled connection the server closed (restart, idle timeout) is replaced
        return create_engine(url, pool_pre_ping=True)
    memory = not u.database or u.database == ":memory:"
    read_only = access is not None and access.read_only and not memory
    kwargs: dict[str, Any] = {"connect_args": {"timeout": busy_timeout_s}}
    if memory:
        kwargs.update(poolclass=StaticPool, connect_args={"check_same_thread": False})
    if read_only:
        assert access is not None and u.database is not None
        url = "sqlite:///" + access.uri(Path(u.database)) + "&uri=true"
    engine = create_engine(url, **kwargs)
    ms = int(busy_timeout_s * 1000)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # let SQLAlchemy's "begin" event emit BEGIN
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {ms}")
        cur.execute("PRAGMA foreign_keys = ON")
        if read_only:
            cur.execute("PRAGMA query_only = ON")
        elif not memory:
            cur.execute("PRAGMA journal_mode = WAL")
            # NORMAL in WAL mode: a commit survives the process being killed (the WAL is in
            # the OS cache) but not a power cut; FULL fsyncs every commit and halved the
            # ingest rate here.
            cur.execute("PRAGMA synchronous = NORMAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get(IMMEDIATE, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def writer(engine: Engine) -> Engine:
    """``engine`` with write transactions that take the SQLite write lock up front."""
    return engine.execution_options(**{IMMEDIATE: True})


@contextmanager
def write_session(engine: Engine) -> Iterator[Session]:
    """A session in one write transaction, committed on success, rolled back on error."""
    with Session(writer(engine), expire_on_commit=False) as session, session.begin():
        yield session


def snapshot_reader(engine: Engine) -> Engine:
    """``engine`` with transactions that read one snapshot (``REPEATABLE READ`` on servers)."""
    if engine.dialect.name == "sqlite":
        return engine
    return engine.execution_options(isolation_level="REPEATABLE READ")


@contextmanager
def read_session(engine: Engine) -> Iterator[Session]:
    """A session in one read transaction that sees a single consistent snapshot."""
    with Session(snapshot_reader(engine), expire_on_commit=False) as session, session.begin():
        yield session


__all__ = ["IMMEDIATE", "FileAccess", "file_access", "make_engine", "read_session",
           "snapshot_reader", "write_session", "writer"]
