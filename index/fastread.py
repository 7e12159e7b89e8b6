"""Caches of the query path: result rows per index epoch, and aggregates by index state.

A k-NN query reads three things besides the FAISS search: the ``index_state`` row of its
space (is the index current?), the signature of a stored fit (for a query by fit id) and the
summary rows of the hits, all fixed SQL of :mod:`index.reads` (on a SQLite file ``sqlite3``,
~5-45 us a statement; :class:`FastReads` is its :class:`~index.reads.SqliteReads`).

:class:`RowCache` keeps the summary rows of hits in memory.  The database stays the source of
truth: a space's cached rows are valid for one *epoch* ``(uid, delete_seq)`` of its
``index_state`` row, which every query reads anyway.  Summary rows never change in place
(specimen names are fixed once stored; a relabel bumps ``delete_seq``), a new fit only adds
rows, and every delete bumps ``delete_seq`` (:func:`index.sync.bump_state`), so the rows of a
space are dropped exactly when one of them may have gone.
"""

from __future__ import annotations

import threading
from typing import Any

from .reads import DESCRIBE_SQL, SUMMARY_COLUMNS, Summary
from .reads import SqliteReads as FastReads


def row_dict(r: Summary) -> dict[str, Any]:
    """A summary row as the dict of a search result."""
    return r._asdict()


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
