"""Schema migrations, configured in code so they work from an installed wheel (no alembic.ini).

A new (empty) database is brought to head automatically when opened; an older one raises
:class:`~index.errors.SchemaOutdated` unless ``upgrade=True`` (``shapelib db upgrade``).
Alembic is imported only when a migration runs or the scripts are read: opening a database
already at :data:`HEAD_REVISION` reads one row (CLI start-up).
"""

from __future__ import annotations

from importlib.resources import files
from typing import TYPE_CHECKING, Any

from sqlalchemy import Connection, Engine, create_engine, inspect, text

from .db import writer
from .errors import BadRequest, SchemaOutdated
from .models import Base
from .reads import EngineReads
from .schema import HEAD_REVISION
from .schema import stored_revision as _stored_revision

if TYPE_CHECKING:
    from alembic.config import Config

#: Key of the PostgreSQL advisory lock held while the schema is migrated ("shapelib" in hex).
SCHEMA_LOCK_KEY = 0x7368_6170_656C_6962


def alembic_config(url: str | None = None) -> Config:
    """An Alembic :class:`Config` pointing at the ``migrations`` package."""
    from alembic.config import Config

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
    """The newest revision id shipped with this shapelib (read from the scripts)."""
    from alembic.script import ScriptDirectory

    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    if head is None:  # pragma: no cover - packaging error
        raise RuntimeError("no migration scripts found")
    return head


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at (``None`` for a new database)."""
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def ensure_schema(engine: Engine, *, upgrade: bool | None = None, create: bool = True,
                  read_only: bool = False) -> str:
    """Bring the schema to head when allowed; return the revision the database is at.

    Parameters
    ----------
    upgrade : bool or None
        ``None`` (default): migrate a new database only, refuse an outdated one.
        ``True``: always migrate to head.  ``False``: never migrate; refuse anything not at head.
    create : bool
        ``False`` (read commands): a database without shapelib's tables is refused
        (:class:`~index.errors.BadRequest`), never given a new schema.
    read_only : bool
        The database cannot be written: anything not at head is refused, with the reason.
    """
    stored = stored_revision(engine)
    if stored == HEAD_REVISION:
        return HEAD_REVISION
    if stored is None and (not create or read_only) and _is_fresh(engine):
        raise BadRequest(f"{_where(engine)} is not a shapelib database (it has no shapelib "
                         "tables)")
    if read_only:
        raise SchemaOutdated(f"database schema is at {stored or 'no revision'}, this shapelib "
                             f"needs {HEAD_REVISION}, and the database is read-only here; run "
                             "`shapelib db upgrade` where it can be written")
    from alembic import command
    from alembic.runtime.migration import MigrationContext

    head = head_revision()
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


def _is_fresh(engine: Engine) -> bool:
    """No tables but (maybe) Alembic's: a new database."""
    with engine.connect() as conn:
        return not (set(inspect(conn).get_table_names()) - {"alembic_version"})


def _where(engine: Engine) -> str:
    db = engine.url.database
    return str(db).split("?")[0].removeprefix("file:") if db else str(engine.url)


def stored_revision(engine: Engine) -> str | None:
    """The single row of Alembic's version table, read without Alembic (``None`` if absent);
    see :func:`index.schema.stored_revision`."""
    return _stored_revision(EngineReads(lambda: engine))


def downgrade(engine: Engine, revision: str = "base") -> None:
    """Downgrade the schema to ``revision`` (tests and emergencies)."""
    from alembic import command

    with writer(engine).begin() as conn:
        lock_schema(conn)
        cfg = alembic_config()
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, revision)


def _reflected(conn: Connection) -> dict[str, Any]:
    """What SQLAlchemy's inspector reads of the schema: per table its columns (name, type,
    nullable, default), primary key, indexes, unique constraints and foreign keys."""
    insp = inspect(conn)
    out: dict[str, Any] = {}
    for t in sorted(set(insp.get_table_names()) - {"alembic_version"}):
        out[t] = {
            "columns": [(c["name"], str(c["type"]), c["nullable"], c.get("default"))
                        for c in insp.get_columns(t)],
            "pk": insp.get_pk_constraint(t)["constrained_columns"],
            "indexes": sorted((str(i["name"]), tuple(i["column_names"]), bool(i["unique"]))
                              for i in insp.get_indexes(t)),
            "unique": sorted(tuple(u["column_names"]) for u in insp.get_unique_constraints(t)),
            "foreign_keys": sorted((tuple(f["constrained_columns"]), f["referred_table"],
                                    tuple(f["referred_columns"]))
                                   for f in insp.get_foreign_keys(t)),
        }
    return out


def _models_reflected_sqlite() -> dict[str, Any]:
    """:func:`_reflected` of the models' tables created in an in-memory SQLite database."""
    ref = create_engine("sqlite://")
    try:
        Base.metadata.create_all(ref)
        with ref.connect() as conn:
            return _reflected(conn)
    finally:
        ref.dispose()


def schema_diff(engine: Engine) -> list[object]:
    """Differences autogenerate finds between the models and the database (empty = in sync).

    A SQLite database whose reflected schema is that of the models created afresh
    (:func:`_reflected`, ~30 ms) is in sync without loading Alembic (~0.15 s of CPU); any
    other database is compared by Alembic, which also names the differences.  (``check``
    first asks :func:`index.schema.sqlite_schema_is_head`, which needs neither.)
    """
    if engine.dialect.name == "sqlite" and sqlite_schema_is_models(engine):
        return []
    return alembic_schema_diff(engine)


def sqlite_schema_is_models(engine: Engine) -> bool:
    """Whether the SQLite database's reflected schema is that of the models (no Alembic)."""
    with engine.connect() as conn:
        return _reflected(conn) == _models_reflected_sqlite()


def alembic_schema_diff(engine: Engine) -> list[object]:
    """Alembic autogenerate's differences between the models and the database."""
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        mc = MigrationContext.configure(conn, opts={"compare_type": True,
                                                    "render_as_batch": True})
        return list(compare_metadata(mc, Base.metadata))
