"""Schema migrations, configured in code so they work from an installed wheel (no alembic.ini).

A new (empty) database is brought to head automatically when opened; an older one raises
:class:`~index.errors.SchemaOutdated` unless ``upgrade=True`` (``shapelib db upgrade``).
"""

from __future__ import annotations

from importlib.resources import files

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, inspect, text

from .db import writer
from .errors import SchemaOutdated
from .models import Base

#: Key of the PostgreSQL advisory lock held while the schema is migrated ("shapelib" in hex).
SCHEMA_LOCK_KEY = 0x7368_6170_656C_6962


def alembic_config(url: str | None = None) -> Config:
    """An Alembic :class:`Config` pointing at the ``migrations`` package."""
    cfg = Config()
    cfg.set_main_option("script_location", str(files("migrations")))
    if url is not None:
        cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def lock_schema(conn: Connection) -> None:
    """Serialise schema changes of concurrent processes until the transaction ends.

    SQLite: the ``BEGIN IMMEDIATE`` of :func:`~index.db.writer` already holds the write lock.
    PostgreSQL: DDL takes no lock on tables that do not exist yet, so two processes creating
    the same new database would both run ``CREATE TABLE``; a transaction-scoped advisory lock
    makes the second wait and then find the schema at head.
    """
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": SCHEMA_LOCK_KEY})


def head_revision() -> str:
    """The newest revision id shipped with this shapelib."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    if head is None:  # pragma: no cover - packaging error
        raise RuntimeError("no migration scripts found")
    return head


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at (``None`` for a new database)."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def ensure_schema(engine: Engine, *, upgrade: bool | None = None) -> str:
    """Bring the schema to head when allowed; return the revision the database is at.

    Parameters
    ----------
    upgrade : bool or None
        ``None`` (default): migrate a new database only, refuse an outdated one.
        ``True``: always migrate to head.  ``False``: never migrate; refuse anything not at head.
    """
    head = head_revision()
    if current_revision(engine) == head:
        return head
    # Re-check under the write lock: another process may be creating the same database.
    with writer(engine).begin() as conn:
        lock_schema(conn)
        cur = MigrationContext.configure(conn).get_current_revision()
        if cur == head:
            return head
        fresh = cur is None and not (set(inspect(conn).get_table_names()) - {"alembic_version"})
        if upgrade is False or (upgrade is None and not fresh):
            raise SchemaOutdated(
                f"database schema is at {cur or 'no revision'}, this shapelib needs {head}; "
                "run `shapelib db upgrade`"
            )
        cfg = alembic_config()
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
    return head


def downgrade(engine: Engine, revision: str = "base") -> None:
    """Downgrade the schema to ``revision`` (tests and emergencies)."""
    with writer(engine).begin() as conn:
        lock_schema(conn)
        cfg = alembic_config()
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, revision)


def schema_diff(engine: Engine) -> list[object]:
    """Differences autogenerate finds between the models and the database (empty = in sync)."""
    with engine.connect() as conn:
        mc = MigrationContext.configure(conn, opts={"compare_type": True,
                                                    "render_as_batch": True})
        return list(compare_metadata(mc, Base.metadata))
