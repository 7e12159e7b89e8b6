"""The hot read path of a query: fixed SQL on SQLite, and a cache of result rows.

A k-NN query reads three things besides the FAISS search: the ``index_state`` row of its
space (is the index current?), the signature of a stored fit (for a query by fit id) and the
summary rows of the hits.  Through SQLAlchemy each costs a connection checkout, statement
construction and compilation, ~0.3-1 ms in all at 100,000 fits; on a SQLite file,
:class:`FastReads` runs the same fixed SQL on one read-only ``sqlite3`` connection per thread
in ~5-45 us.  Other databases keep the SQLAlchemy path.

:class:`RowCache` keeps the summary rows of hits in memory.  The database stays the source of
truth: a space's cached rows are valid for one *epoch* ``(uid, delete_seq)`` of its
``index_state`` row, which every query reads anyway.  Summary rows never change in place
(specimen names and labels are fixed once stored), a new fit only adds rows, and every delete
bumps ``delete_seq`` (:func:`index.sync.bump_state`), so the rows of a space are dropped exactly
when one of them may have gone.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from .db import FileAccess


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
STATE_SQL = "SELECT uid, seq, delete_seq FROM index_state WHERE space = ?"
ALL_STATES_SQL = "SELECT space, uid, seq, delete_seq FROM index_state ORDER BY space"
SIGNATURE_SQL = "SELECT signature_space, signature FROM experiments WHERE id = ?"


def row_dict(r: Summary) -> dict[str, Any]:
    """A summary row as the dict of a search result."""
    return r._asdict()


class FastReads:
    """Fixed read-only SQL on a SQLite file, one ``sqlite3`` connection per thread.

    Parameters
    ----------
    path : path
        The SQLite database file (already created and migrated).
    immutable : bool
        Open it with ``immutable=1`` (a read-only file in a read-only folder, see
        :class:`index.db.FileAccess`).

    Each statement sees the latest committed state (WAL readers never wait for writers).
    """

    def __init__(self, path: str | Path, *, immutable: bool = False) -> None:
        self.uri = FileAccess(read_only=True, immutable=immutable).uri(Path(path))
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._generation = 0  # bumped by close(): threads then open new connections

    def _conn(self) -> sqlite3.Connection:
        mine = getattr(self._local, "conn", None)
        if mine is not None and mine[0] == self._generation:
            return mine[1]
        # check_same_thread=False only so that close() may close it; one thread uses it
        c = sqlite3.connect(self.uri, uri=True, check_same_thread=False, timeout=30.0)
        c.execute("PRAGMA query_only = ON")
        c.row_factory = sqlite3.Row  # columns by name
        with self._lock:
            self._all.append(c)
            self._local.conn = (self._generation, c)
        return c

    def one(self, sql: str, args: Sequence[Any]) -> sqlite3.Row | None:
        return self._conn().execute(sql, tuple(args)).fetchone()

    def all(self, sql: str, args: Sequence[Any]) -> list[sqlite3.Row]:
        return self._conn().execute(sql, tuple(args)).fetchall()

    def state(self, space: str) -> tuple[str, int, int] | None:
        """``(uid, seq, delete_seq)`` of ``space``'s ``index_state`` row, or ``None``."""
        row = self.one(STATE_SQL, (space,))
        return None if row is None else (row["uid"], int(row["seq"]), int(row["delete_seq"]))

    def all_states(self) -> list[tuple[str, str, int, int]]:
        """``(space, uid, seq, delete_seq)`` of every ``index_state`` row, by space."""
        return [(r["space"], r["uid"], int(r["seq"]), int(r["delete_seq"]))
                for r in self.all(ALL_STATES_SQL, ())]

    def signature(self, fit_id: int) -> tuple[str, bytes] | None:
        """``(signature space, signature bytes)`` of a stored fit, or ``None``."""
        row = self.one(SIGNATURE_SQL, (int(fit_id),))
        return None if row is None else (row["signature_space"], row["signature"])

    def describe(self, ids: Sequence[int]) -> list[Summary]:
        """Summary rows of ``ids`` (any order; missing ids are absent)."""
        if not ids:
            return []
        rows = self.all(DESCRIBE_SQL.format(",".join("?" * len(ids))), [int(i) for i in ids])
        return [Summary(**{f: r[f] for f in Summary._fields}) for r in rows]

    def close(self) -> None:
        """Close every thread's connection (like an engine's ``dispose``: a later use opens a
        new one)."""
        with self._lock:
            self._generation += 1
            conns, self._all = self._all, []
        for c in conns:
            c.close()


class RowCache:
    """Summary rows of fits by id, per signature space, valid for one epoch of the space.

    Parameters
    ----------
    capacity : int
        Rows kept per space; past it the space's rows are dropped and refilled (0: no cache).

    Thread-safe: dict reads and writes are atomic, and a stale epoch replaces the whole dict.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self._spaces: dict[str, tuple[tuple[str, int], dict[int, Any]]] = {}

    def rows(self, space: str, epoch: tuple[str, int]) -> dict[int, Any]:
        """The row dict of ``space`` for ``epoch`` (a fresh empty one when it changed)."""
        cur = self._spaces.get(space)
        if cur is not None and cur[0] == epoch:
            return cur[1]
        fresh: dict[int, Any] = {}
        self._spaces[space] = (epoch, fresh)
        return fresh

    def put(self, rows: dict[int, Any], new: dict[int, Any]) -> None:
        """Add ``new`` rows to ``rows`` (from :meth:`rows`), dropping all past capacity."""
        if self.capacity <= 0:
            return
        if len(rows) + len(new) > self.capacity:
            rows.clear()
        rows.update(new)

    def clear(self) -> None:
        self._spaces.clear()


class Memo:
    """Answers of aggregate queries keyed by the index states they were computed under (the
    key changes whenever a fit is added or deleted, so an answer is never stale).

    Parameters
    ----------
    size : int
        Entries kept; past it all are dropped (keys of old states are never asked again).
    """

    def __init__(self, size: int = 64) -> None:
        self.size = int(size)
        self._d: dict[Any, Any] = {}
        self._lock = threading.Lock()

    def get(self, key: Any) -> Any:
        return self._d.get(key)

    def put(self, key: Any, value: Any) -> None:
        with self._lock:
            if len(self._d) >= self.size:
                self._d.clear()
            self._d[key] = value


__all__ = ["DESCRIBE_SQL", "SUMMARY_COLUMNS", "FastReads", "Memo", "RowCache", "Summary",
           "row_dict"]
