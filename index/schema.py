"""What a database at the current schema looks like, read without SQLAlchemy or Alembic.

Opening a database and ``shapelib check`` ask two questions of the schema on every run: is it
at the newest revision (one row of Alembic's version table), and, for ``check``, is it the
schema the models and migrations make?  On a SQLite file both are answered here over
:mod:`index.reads`: the revision is compared with :data:`HEAD_REVISION`, the schema's
definition (every ``sqlite_master`` row: the ``CREATE`` statements of tables and indexes) by
its digest with :data:`HEAD_SQLITE_SCHEMA_SHA256`.  Equal statements make an equal schema;
any other database is compared by SQLAlchemy and Alembic (:func:`index.migrate.schema_diff`),
which also name the differences.  Both constants are checked by tests against a database
freshly migrated by Alembic: a new migration script must update them.
"""

from __future__ import annotations

import hashlib
import json

from .reads import Reads

#: The newest revision in ``migrations/versions``.
HEAD_REVISION = "0002"

#: SHA-256 of :func:`sqlite_schema_text` of a SQLite database migrated to
#: :data:`HEAD_REVISION`.
HEAD_SQLITE_SCHEMA_SHA256 = "745f89bfb7451b4ef0e2bf21ef90b88f8596432e6163b3e8a6114c7daab30c4f"


def stored_revision(reads: Reads) -> str | None:
    """The single row of Alembic's version table (``None``: no table, or not one row)."""
    if reads.dialect == "sqlite":
        has = reads.scalar("SELECT count(*) FROM sqlite_master WHERE type = 'table' "
                           "AND name = 'alembic_version'")
    else:
        has = reads.scalar("SELECT count(*) FROM information_schema.tables WHERE "
                           "table_name = 'alembic_version' AND table_schema = current_schema()")
    if not has:
        return None
    rows = reads.column("SELECT version_num FROM alembic_version")
    return str(rows[0]) if len(rows) == 1 else None


def sqlite_schema_text(reads: Reads) -> str:
    """Every schema object of a SQLite database (type, name, table, ``CREATE`` statement),
    sorted, as canonical JSON."""
    rows = reads.all("SELECT type, name, tbl_name, sql FROM sqlite_master "
                     "ORDER BY type, name")
    return json.dumps([[r["type"], r["name"], r["tbl_name"], r["sql"]] for r in rows],
                      separators=(",", ":"))


def sqlite_schema_is_head(reads: Reads) -> bool:
    """Is the SQLite database's schema, statement for statement, the one the migrations make
    at :data:`HEAD_REVISION`?"""
    digest = hashlib.sha256(sqlite_schema_text(reads).encode()).hexdigest()
    return digest == HEAD_SQLITE_SCHEMA_SHA256


__all__ = ["HEAD_REVISION", "HEAD_SQLITE_SCHEMA_SHA256", "sqlite_schema_is_head",
           "sqlite_schema_text", "stored_revision"]
