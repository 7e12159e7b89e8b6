"""Keeping the FAISS indexes in step with SQL (the source of truth).

:class:`IndexManager` holds one :class:`~index.vectors.VectorIndex` per signature space.  Each
use compares the index with the space's ``index_state`` row (one small query):

* same ``uid``/``seq``: nothing to do;
* only additions since (same ``delete_seq``): add experiments with ``id > last_id``;
* otherwise, or when the count then differs (a writer committed ids out of order): diff the
  id sets and add/remove the difference;
* no file, a corrupt file, another index type or another database: rebuild from SQL;
* a space configured ``auto`` is rebuilt as another type when its size crosses a threshold
  of :func:`~index.vectors.auto_index_type`.
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections.abc import Callable, Iterable
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from .codec import signature_array
from .errors import IndexCorrupt, NotFound
from .reads import Reads, State, in_list, states
from .vectors import AUTO, IndexFiles, VectorIndex, auto_index_type, index_options

if TYPE_CHECKING:
    from sqlalchemy import Connection, Engine
    from sqlalchemy.orm import Session

_CHUNK = 50_000
log = logging.getLogger(__name__)


def bump_state(session: Session, *, space: str, dim: int, version: int, deleted: bool = False,
               count: int = 1) -> None:
    """Record ``count`` changes of ``space`` in the current transaction (creates the row)."""
    from sqlalchemy import update

    from .models import IndexState, utcnow

    st = session.get(IndexState, space)
    if st is None:
        session.add(IndexState(space=space, uid=uuid.uuid4().hex, dim=dim, version=version,
                               seq=count, delete_seq=count if deleted else 0, index_type=AUTO,
                               index_options={}, updated_at=utcnow()))
        session.flush()
        return
    values: dict[str, Any] = {"seq": IndexState.seq + count, "updated_at": utcnow()}
    if deleted:
        values["delete_seq"] = IndexState.delete_seq + count
    session.execute(update(IndexState).where(IndexState.space == space).values(**values))


@cache
def _bump() -> Any:
    from sqlalchemy import bindparam, update

    from .models import IndexState

    return (update(IndexState).where(IndexState.space == bindparam("sp"))
            .values(seq=IndexState.seq + bindparam("n"), updated_at=bindparam("now")))


def bump_states(conn: Connection, changes: dict[str, tuple[int, int, int]]) -> None:
    """:func:`bump_state` on a Core connection for several spaces at once:
    ``changes[space] = (dim, version, count)`` (additions only; the ingest writer)."""
    from sqlalchemy import insert

    from .models import IndexState, utcnow

    now = utcnow()
    for space, (dim, version, count) in changes.items():
        if conn.execute(_bump(), {"sp": space, "n": count, "now": now}).rowcount == 0:
            conn.execute(insert(IndexState), {
                "space": space, "uid": uuid.uuid4().hex, "dim": dim, "version": version,
                "seq": count, "delete_seq": 0, "index_type": AUTO, "index_options": {},
                "updated_at": now})


def _vectors(reads: Reads, space: str, dim: int, where: str = "",
             params: dict[str, Any] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ids (int64, ascending) and signatures ``(n, dim)`` float32 of ``space``'s fits
    (``where``: an extra SQL condition on ``experiments``, with ``params``)."""
    rows = reads.all(
        "SELECT id, signature FROM experiments WHERE signature_space = :space"
        + (f" AND {where}" if where else "") + " ORDER BY id", {"space": space, **(params or {})})
    ids = np.fromiter((r["id"] for r in rows), np.int64, len(rows))
    vecs = np.zeros((len(rows), dim), np.float32)
    for i, r in enumerate(rows):
        v = signature_array(r["signature"])
        if v.size != dim:
            raise IndexCorrupt(f"experiment {r['id']} has a signature of length {v.size}, "
                               f"not {dim}")
        vecs[i] = v
    return ids, vecs


def concrete_type(st: State, n: int,
                  current: str | None = None) -> tuple[str, dict[str, Any]]:
    """Index type and options to build for ``st`` holding ``n`` vectors (``current``: the
    type in use, for the hysteresis of ``auto``)."""
    if st.index_type == AUTO:
        return auto_index_type(n, current), {}
    return st.index_type, dict(st.index_options or {})


def _type_matches(vi: VectorIndex, st: State) -> bool:
    """Is ``vi`` of the type ``st`` asks for (``auto``: any type with default options)?"""
    if st.index_type == AUTO:
        return vi.options == index_options(vi.index_type)
    return vi.index_type == st.index_type and vi.options == index_options(
        st.index_type, st.index_options)


class IndexManager:
    """The per-space indexes of one database, loaded lazily, saved on :meth:`save`.

    Parameters
    ----------
    reads : Reads
        The store's reads (:mod:`index.reads`): every state and vector comes from them.
    files : IndexFiles or None
        The index files (``None``: in memory only).
    engine : callable, optional
        Returns the store's engine; only :meth:`rebuild` (which writes the index type) uses it.
    """

    def __init__(self, reads: Reads, files: IndexFiles | None, *,
                 engine: Callable[[], Engine] | None = None) -> None:
        self.reads = reads
        self.files = files
        self._engine = engine
        self._loaded: dict[str, VectorIndex] = {}
        self._dirty: set[str] = set()
        self._lock = threading.RLock()
        #: Messages of index writes that failed (see :meth:`save`), oldest first.
        self.errors: list[str] = []

    # -- state ---------------------------------------------------------------------------
    def spaces(self) -> list[State]:
        """All ``index_state`` rows (one per signature space seen)."""
        return states(self.reads)

    def sql_state(self, space: str) -> tuple[str, int, int] | None:
        """``(uid, seq, delete_seq)`` of ``space`` as SQL has it now (``None``: no row)."""
        return self.reads.state(space)

    @staticmethod
    def current(vi: VectorIndex, state: tuple[str, int, int] | None) -> bool:
        """Does ``vi`` reflect ``state`` (from :meth:`sql_state`)?"""
        return state is not None and (vi.state_uid, vi.seq, vi.delete_seq) == state

    def loaded(self, space: str) -> VectorIndex | None:
        """The in-memory index of ``space`` as it is (not synced; ``None`` if not loaded)."""
        return self._loaded.get(space)

    def get(self, space: str, *, actions: list[str] | None = None) -> VectorIndex:
        """The index of ``space``, synced with SQL first.

        Raises
        ------
        NotFound
            No fits were ever stored in ``space``.
        """
        with self._lock:
            done = self._sync(space)
            if actions is not None:
                actions.extend(done)
            return self._loaded[space]

    def _sync(self, space: str) -> list[str]:
        vi = self._loaded.get(space)
        if vi is not None and self.current(vi, self.sql_state(space)):
            return []  # the fast path of every query: one small select
        with self.reads.snapshot() as r:
            found = states(r, space)
            if not found:
                raise NotFound(f"no fits in signature space {space!r}")
            st = found[0]
            vi = self._loaded.get(space)
            if vi is not None and (vi.state_uid, vi.seq, vi.delete_seq) == (
                    st.uid, st.seq, st.delete_seq):
                return []
            actions: list[str] = []
            if vi is None and self.files is not None:
                try:
                    vi = self.files.load(space)
                except IndexCorrupt as exc:
                    actions.append(f"{space}: {exc}; rebuilt")
            if vi is not None and (vi.state_uid != st.uid or vi.dim != st.dim
                                   or not _type_matches(vi, st)):
                actions.append(f"{space}: index file is of another database or type; rebuilt")
                vi = None
            if vi is None:
                vi = self._rebuild(r, st)
                if not actions:
                    actions.append(f"{space}: built from SQL ({vi.count} vectors)")
            elif (vi.seq, vi.delete_seq) != (st.seq, st.delete_seq):
                more, ok = self._catch_up(r, st, vi)
                actions += more
                if not ok:
                    vi = self._rebuild(r, st, current=vi.index_type)
                elif st.index_type == AUTO and (
                        want := auto_index_type(vi.count, vi.index_type)) != vi.index_type:
                    actions.append(f"{space}: {vi.count} vectors, auto index {vi.index_type} "
                                   f"-> {want}; rebuilt")
                    vi = self._rebuild(r, st, current=vi.index_type)
            vi.seq, vi.delete_seq = st.seq, st.delete_seq
            self._loaded[space] = vi
            if actions:
                self._dirty.add(space)
            return actions

    def _rebuild(self, r: Reads, st: State, current: str | None = None) -> VectorIndex:
        ids, vecs = _vectors(r, st.space, st.dim)
        kind, opts = concrete_type(st, len(ids), current)
        vi = VectorIndex.build(space=st.space, dim=st.dim, index_type=kind, options=opts,
                               ids=ids, vectors=vecs)
        vi.state_uid, vi.seq, vi.delete_seq = st.uid, st.seq, st.delete_seq
        self._dirty.add(st.space)
        return vi

    def _catch_up(self, r: Reads, st: State, vi: VectorIndex) -> tuple[list[str], bool]:
        """Bring ``vi`` to ``st`` in place; ``False`` when it must be rebuilt instead."""
        actions = []
        if vi.delete_seq == st.delete_seq:
            ids, vecs = _vectors(r, st.space, st.dim, "id > :last", {"last": int(vi.last_id)})
            vi.add(ids, vecs)
            if len(ids):
                actions.append(f"{st.space}: caught up {len(ids)} new vectors")
        n_sql = r.scalar("SELECT count(*) FROM experiments WHERE signature_space = :space",
                         {"space": st.space}) or 0
        if vi.delete_seq != st.delete_seq or vi.count != n_sql:
            sql_ids = np.array(r.column("SELECT id FROM experiments WHERE "
                                        "signature_space = :space", {"space": st.space}),
                               np.int64)
            have = vi.ids()
            extra = np.setdiff1d(have, sql_ids)
            missing = np.setdiff1d(sql_ids, have)
            if not vi.remove(extra):
                return [f"{st.space}: {len(extra)} deleted vectors; rebuilt"], False
            for i in range(0, len(missing), _CHUNK):
                marks, params = in_list("m", missing[i:i + _CHUNK].tolist())
                ids, vecs = _vectors(r, st.space, st.dim, f"id IN ({marks})", params)
                vi.add(ids, vecs)
            actions.append(f"{st.space}: removed {len(extra)}, added {len(missing)} vectors")
        return actions, True

    # -- changes ---------------------------------------------------------------------------
    def rebuild(self, space: str, *, index_type: str | None = None,
                options: dict[str, Any] | None = None) -> VectorIndex:
        """Rebuild ``space`` from SQL, optionally switching its index type (persisted)."""
        from .db import write_session
        from .models import IndexState, utcnow

        assert self._engine is not None, "rebuild needs the store's engine"
        with self._lock:
            with write_session(self._engine()) as s:
                # FOR UPDATE: on PostgreSQL a concurrent bump_state must not be lost between
                # this read and the write below (SQLite's BEGIN IMMEDIATE already serialises)
                row = s.get(IndexState, space, with_for_update=True)
                if row is None:
                    raise NotFound(f"no fits in signature space {space!r}")
                if index_type is not None:
                    index_options(index_type, options)  # validate before writing
                    row.index_type = index_type
                    row.index_options = dict(options or {})
                    row.seq += 1
                    row.updated_at = utcnow()
            self._loaded.pop(space, None)
            with self.reads.snapshot() as r:
                found = states(r, space)
                assert found
                self._loaded[space] = self._rebuild(r, found[0])
            return self._loaded[space]

    def forget(self, space: str | None = None) -> None:
        """Drop the in-memory copy (next use reloads from disk and syncs)."""
        with self._lock:
            if space is None:
                self._loaded.clear()
                self._dirty.clear()
            else:
                self._loaded.pop(space, None)
                self._dirty.discard(space)

    def save(self, *, sync: bool = True) -> list[str]:
        """Write every changed index to disk (after syncing it); return the spaces written.

        A failed write (disk full, permissions) is logged and recorded in :attr:`errors`, not
        raised: the files are a cache, the database already holds the change, and the
        previous pair of files stays intact (see :mod:`index.vectors`), so the next open
        loads it and catches up.  The space stays dirty and is written at the next save.
        Read-only index files (:attr:`IndexFiles.read_only`) are never written: the indexes
        stay in memory, caught up from SQL.
        """
        if self.files is None:
            return []
        if self.files.read_only:  # a cache that cannot be written: kept in memory only
            msg = (f"index directory {self.files.dir} is read-only: the indexes are kept in "
                   "memory (caught up from the database), not saved")
            if self._dirty and msg not in self.errors:
                self.errors.append(msg)
            return []
        with self._lock:
            written = []
            failed: set[str] = set()
            for space in sorted(self._dirty | (set(self._loaded) if sync else set())):
                if sync:
                    try:
                        self._sync(space)
                    except NotFound:
                        continue
                if space in self._dirty and space in self._loaded:
                    try:
                        self.files.save(self._loaded[space])
                    except OSError as exc:
                        failed.add(space)
                        msg = (f"{space}: writing the index file failed ({exc}); the previous "
                               "file is kept and will be caught up from the database")
                        self.errors.append(msg)
                        log.warning(msg)
                        continue
                    written.append(space)
            self._dirty = failed
            return written

    def touch(self, spaces: Iterable[str]) -> None:
        """Mark ``spaces`` as changed (they are synced and written at the next :meth:`save`)."""
        with self._lock:
            self._dirty.update(spaces)

    def mark_all_dirty(self) -> None:
        """Make the next :meth:`save` sync and write every space of the database."""
        with self._lock:
            for st in self.spaces():
                self._dirty.add(st.space)
