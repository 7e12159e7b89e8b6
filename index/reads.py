"""The read path of the store: fixed SQL, run over the DB-API, on either backend.

Every read of the store (the CLI's read commands, the HTTP API, the index sync, ``check``)
is one SQL text with ``:name`` parameters, run by a :class:`Reads`:

* :class:`SqliteReads` on a SQLite file: the standard library's ``sqlite3``, one read-only
  connection per thread (``mode=ro``, ``PRAGMA query_only``), ~5-45 us a statement and no
  SQLAlchemy import (~0.3-0.45 s of a CLI start-up);
* :class:`EngineReads` elsewhere (PostgreSQL, in-memory SQLite): the same text through the
  store's SQLAlchemy engine (``text()``), in a ``REPEATABLE READ`` snapshot on servers.

Both hand back rows as dicts of driver values decoded by column name (:func:`decode_row`):
JSON text to Python objects, SQLite's datetime text to :class:`~datetime.datetime`, 0/1 to
``bool``.  The schema itself is defined once, by the models of :mod:`index.models` (used
where rows are written, and by the migrations); ``tests/index/test_reads.py`` checks that
the decoding of every column here agrees with its model type, and runs every read through
both classes on the same database.
"""

from __future__ import annotations

import json
import sqlite3
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from .sqlitefile import FileAccess

if TYPE_CHECKING:
    from sqlalchemy import Connection, Engine

#: Columns (of any table) holding JSON, by name.
JSON_COLUMNS = frozenset({"meta", "sampling", "info", "fit_kwargs", "config", "versions",
                          "params", "metrics", "index_options"})
#: Columns holding a timestamp (UTC), by name.
DATETIME_COLUMNS = frozenset({"created_at", "started_at", "finished_at", "updated_at"})
#: Columns holding a boolean, by name.
BOOL_COLUMNS = frozenset({"success"})

Row = dict[str, Any]


class Summary(NamedTuple):
    """The summary row of a fit, as a search result reports it (field names are its keys)."""

    fit_id: int
    specimen_id: int
    name: str
    label: str | None
    scan_id: int
    source: str | None
    model: str
    signature_space: str
    eof: float | None
    rerun_of: int | None


#: The SQL column of each :class:`Summary` field (``e``: experiments, ``s``: scans,
#: ``sp``: specimens).
SUMMARY_COLUMNS = {"fit_id": "e.id", "specimen_id": "sp.id", "name": "sp.name",
                   "label": "sp.label", "scan_id": "s.id", "source": "s.source_name",
                   "model": "e.model", "signature_space": "e.signature_space", "eof": "e.eof",
                   "rerun_of": "e.rerun_of"}
DESCRIBE_SQL = (
    "SELECT " + ", ".join(f"{SUMMARY_COLUMNS[f]} AS {f}" for f in Summary._fields)
    + " FROM experiments e JOIN scans s ON e.scan_id = s.id "
    "JOIN specimens sp ON s.specimen_id = sp.id WHERE e.id IN ({})")
STATE_SQL = "SELECT uid, seq, delete_seq FROM index_state WHERE space = :space"
ALL_STATES_SQL = "SELECT space, uid, seq, delete_seq FROM index_state ORDER BY space"
SIGNATURE_SQL = "SELECT signature_space, signature FROM experiments WHERE id = :id"


def decode(name: str, value: Any) -> Any:
    """A driver value of column ``name`` as the models' type would load it."""
    if value is None:
        return None
    if name in JSON_COLUMNS:
        return json.loads(value) if isinstance(value, str | bytes) else value
    if name in DATETIME_COLUMNS:
        return datetime.fromisoformat(value) if isinstance(value, str) else value
    if name in BOOL_COLUMNS:
        return bool(value)
    if isinstance(value, memoryview):
        return bytes(value)
    return value


def decode_row(names: Sequence[str], values: Sequence[Any]) -> Row:
    """``{name: decode(name, value)}`` of one result row."""
    return {n: decode(n, v) for n, v in zip(names, values, strict=True)}


def in_list(prefix: str, values: Sequence[Any]) -> tuple[str, dict[str, Any]]:
    """``(":p0, :p1, ...", {"p0": v0, ...})`` for ``IN (...)`` (``values`` not empty)."""
    params = {f"{prefix}{i}": v for i, v in enumerate(values)}
    return ", ".join(f":{k}" for k in params), params


def signature_values(blob: bytes) -> list[float]:
    """The little-endian float32 signature ``blob`` as Python floats (what
    ``index.codec.signature_array(blob).tolist()`` gives, without numpy)."""
    from array import array

    a = array("f")
    a.frombytes(blob)
    if sys.byteorder != "little":  # pragma: no cover - big-endian hosts
        a.byteswap()
    return a.tolist()


class State(NamedTuple):
    """An ``index_state`` row (see :class:`index.models.IndexState`)."""

    space: str
    uid: str
    dim: int
    version: int
    seq: int
    delete_seq: int
    index_type: str
    index_options: dict[str, Any]


_STATE_SQL = ("SELECT space, uid, dim, version, seq, delete_seq, index_type, index_options "
              "FROM index_state")


def states(reads: Reads, space: str | None = None) -> list[State]:
    """The ``index_state`` rows by space (of ``space`` only, when given)."""
    if space is None:
        rows = reads.all(_STATE_SQL + " ORDER BY space")
    else:
        rows = reads.all(_STATE_SQL + " WHERE space = :space", {"space": space})
    return [State(**{**r, "index_options": r["index_options"] or {}}) for r in rows]


class Reads:
    """Fixed read-only SQL (``:name`` parameters) on the store's database.

    Subclasses run :meth:`_execute`; a :meth:`snapshot` makes the statements inside it see
    one consistent state of the database.
    """

    #: SQL dialect name (``"sqlite"``, ``"postgresql"``).
    dialect: str = "sqlite"

    def all(self, sql: str, params: Mapping[str, Any] | None = None) -> list[Row]:
        """Every row of ``sql``, decoded (:func:`decode_row`)."""
        names, rows = self._execute(sql, dict(params or {}))
        return [decode_row(names, r) for r in rows]

    def one(self, sql: str, params: Mapping[str, Any] | None = None) -> Row | None:
        """The first row of ``sql`` or ``None``."""
        rows = self.all(sql, params)
        return rows[0] if rows else None

    def scalar(self, sql: str, params: Mapping[str, Any] | None = None) -> Any:
        """The first column of the first row (``None`` without rows)."""
        _, rows = self._execute(sql, dict(params or {}))
        return rows[0][0] if rows else None

    def tuples(self, sql: str, params: Mapping[str, Any] | None = None) -> list[tuple[Any, ...]]:
        """Every row as a tuple of undecoded values."""
        _, rows = self._execute(sql, dict(params or {}))
        return [tuple(x) for x in rows]

    def column(self, sql: str, params: Mapping[str, Any] | None = None) -> list[Any]:
        """The first column of every row, undecoded (ids, counts)."""
        _, rows = self._execute(sql, dict(params or {}))
        return [r[0] for r in rows]

    # -- the query path's statements (also the HTTP API's inline search) -------------------
    def state(self, space: str) -> tuple[str, int, int] | None:
        """``(uid, seq, delete_seq)`` of ``space``'s ``index_state`` row, or ``None``."""
        _, rows = self._execute(STATE_SQL, {"space": space})
        return None if not rows else (rows[0][0], int(rows[0][1]), int(rows[0][2]))

    def all_states(self) -> list[tuple[str, str, int, int]]:
        """``(space, uid, seq, delete_seq)`` of every ``index_state`` row, by space."""
        _, rows = self._execute(ALL_STATES_SQL, {})
        return [(r[0], r[1], int(r[2]), int(r[3])) for r in rows]

    def signature(self, fit_id: int) -> tuple[str, bytes] | None:
        """``(signature space, signature bytes)`` of a stored fit, or ``None``."""
        _, rows = self._execute(SIGNATURE_SQL, {"id": int(fit_id)})
        return None if not rows else (str(rows[0][0]), bytes(rows[0][1]))

    def describe(self, ids: Sequence[int]) -> list[Summary]:
        """Summary rows of ``ids`` (any order; missing ids are absent)."""
        if not ids:
            return []
        marks, params = in_list("i", [int(i) for i in ids])
        _, rows = self._execute(DESCRIBE_SQL.format(marks), params)
        return [Summary(*r) for r in rows]

    def _execute(self, sql: str, params: dict[str, Any]
                 ) -> tuple[list[str], Sequence[Sequence[Any]]]:
        raise NotImplementedError

    @contextmanager
    def snapshot(self) -> Iterator[Reads]:
        """Statements inside see one state of the database (nested: the outer one)."""
        yield self

    def close(self) -> None:
        """Release connections (a later use opens new ones)."""


class SqliteReads(Reads):
    """:class:`Reads` on a SQLite file with ``sqlite3``, one connection per thread.

    Parameters
    ----------
    path : path
        The SQLite database file (it must exist).
    immutable : bool
        Open it with ``immutable=1`` (a read-only file in a read-only folder, see
        :class:`index.sqlitefile.FileAccess`).
    busy_timeout_s : float
        How long a statement waits for a lock (only a checkpoint of a writer takes one).

    Outside a :meth:`snapshot` each statement sees the latest committed state (WAL readers
    never wait for writers); inside one, a read transaction holds one state.
    """

    dialect = "sqlite"

    def __init__(self, path: str | Path, *, immutable: bool = False,
                 busy_timeout_s: float = 30.0) -> None:
        self.path = Path(path)
        self.uri = FileAccess(read_only=True, immutable=immutable).uri(self.path)
        self.busy_timeout_s = float(busy_timeout_s)
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._generation = 0  # bumped by close(): threads then open new connections

    def _conn(self) -> sqlite3.Connection:
        mine = getattr(self._local, "conn", None)
        if mine is not None and mine[0] == self._generation:
            return mine[1]
        # check_same_thread=False only so that close() may close it; one thread uses it.
        # isolation_level=None: no implicit transactions, snapshot() begins its own.
        c = sqlite3.connect(self.uri, uri=True, check_same_thread=False,
                            timeout=self.busy_timeout_s, isolation_level=None)
        c.execute("PRAGMA query_only = ON")
        with self._lock:
            self._all.append(c)
            self._local.conn = (self._generation, c)
            self._local.depth = 0
        return c

    def _execute(self, sql: str, params: dict[str, Any]
                 ) -> tuple[list[str], Sequence[Sequence[Any]]]:
        cur = self._conn().execute(sql, params)
        rows = cur.fetchall()
        return [d[0] for d in cur.description or ()], rows

    @contextmanager
    def snapshot(self) -> Iterator[Reads]:
        c = self._conn()
        depth = self._local.depth
        if depth == 0:
            c.execute("BEGIN")
        self._local.depth = depth + 1
        try:
            yield self
        finally:
            self._local.depth = depth
            if depth == 0 and c.in_transaction:
                c.execute("COMMIT")

    def close(self) -> None:
        with self._lock:
            self._generation += 1
            conns, self._all = self._all, []
        for c in conns:
            c.close()


class EngineReads(Reads):
    """:class:`Reads` through a SQLAlchemy engine (``text()``, the same SQL).

    Parameters
    ----------
    engine : callable
        Returns the store's engine (created on first use by the store).
    """

    def __init__(self, engine: Callable[[], Engine]) -> None:
        self._engine = engine
        self._local = threading.local()

    @property
    def dialect(self) -> str:  # type: ignore[override]
        return str(self._engine().dialect.name)

    def _execute(self, sql: str, params: dict[str, Any]
                 ) -> tuple[list[str], Sequence[Sequence[Any]]]:
        from sqlalchemy import text

        conn: Connection | None = getattr(self._local, "conn", None)
        if conn is not None:
            res = conn.execute(text(sql), params)
            return list(res.keys()), res.all()
        with self._engine().connect() as c:
            res = c.execute(text(sql), params)
            return list(res.keys()), res.all()

    @contextmanager
    def snapshot(self) -> Iterator[Reads]:
        if getattr(self._local, "conn", None) is not None:
            yield self
            return
        from .db import snapshot_reader

        with snapshot_reader(self._engine()).connect() as c, c.begin():
            self._local.conn = c
            try:
                yield self
            finally:
                self._local.conn = None


__all__ = ["BOOL_COLUMNS", "DATETIME_COLUMNS", "DESCRIBE_SQL", "JSON_COLUMNS",
           "SUMMARY_COLUMNS", "EngineReads", "Reads", "SqliteReads", "State", "Summary",
           "decode", "decode_row", "in_list", "signature_values", "states"]
