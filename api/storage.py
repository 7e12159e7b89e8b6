"""The store as the server uses it: :class:`index.ShapeDB` made safe for concurrent requests.

Why an adapter: a FAISS index is mutated in place when it catches up with SQL (on the first use
after a write), and a search running at the same moment in another thread could read freed
memory.  So the server keeps two :class:`~index.ShapeDB` instances on the same database:

* the *reader* answers searches; its indexes are synced under an exclusive lock and searched
  under a shared one (many searches at once, never during a sync);
* the *writer* ingests, deletes and reruns, one at a time (SQLite has one writer anyway); its
  own index copies are never searched, so a slow write never blocks a search.

An upload is fitted *before* the write lock is taken (in a child process with a time limit,
:class:`index.isolated.IsolatedFits`, unless ``fit_processes`` is 0), and only the short
write transaction holds it: fits run in parallel, and a long fit delays no other write.

An in-memory database (``sqlite://``) cannot be opened twice, so there one instance serves
both and writes take the exclusive lock.

"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from index import BadRequest, Conflict, ShapeDB, load_settings
from index.defaults import DEFAULTS
from index.isolated import IsolatedFits
from index.names import check_label, check_name
from index.query import ranked_hits
from index.vectors import id_selector
from index.worker import prepare

from .settings import ApiSettings

#: Largest ``k`` answered on the event loop (more hits cost more describe and JSON work).
INLINE_MAX_K = 100
#: Largest flat (exact) index searched on the event loop: ~0.1 ms per 10,000 vectors of one
#: thread; HNSW and IVF indexes answer in well under 1 ms at any size the store builds.
INLINE_MAX_FLAT = 50_000
#: (space, label, state) id sets kept for label-filtered searches.
SUBSET_CACHE = 16


class RWLock:
    """Many readers or one writer (writers are preferred, so syncs are not starved)."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._readers = 0
        self._writer = False
        self._waiting = 0

    @contextmanager
    def shared(self) -> Iterator[None]:
        with self._cond:
            while self._writer or self._waiting:
                self._cond.wait()
            self._readers += 1
        try:
            yield
        finally:
            with self._cond:
                self._readers -= 1
                if not self._readers:
                    self._cond.notify_all()

    @contextmanager
    def try_shared(self) -> Iterator[bool]:
        """Like :meth:`shared` but never waits: yields ``False`` (holding nothing) when a
        writer holds or wants the lock."""
        with self._cond:
            if self._writer or self._waiting:
                ok = False
            else:
                self._readers += 1
                ok = True
        try:
            yield ok
        finally:
            if ok:
                with self._cond:
                    self._readers -= 1
                    if not self._readers:
                        self._cond.notify_all()

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        with self._cond:
            self._waiting += 1
            while self._writer or self._readers:
                self._cond.wait()
            self._waiting -= 1
            self._writer = True
        try:
            yield
        finally:
            with self._cond:
                self._writer = False
                self._cond.notify_all()


class Library:
    """Thread-safe facade over the store for the HTTP API.

    Parameters
    ----------
    settings : ApiSettings
        ``db`` and ``index_dir`` say where the store lives.
    """

    def __init__(self, settings: ApiSettings) -> None:
        store = load_settings(settings.db, index_dir=settings.index_dir)
        self.reader = ShapeDB(settings=store)
        self.shared_instance = store.sqlite_path is None and store.url.startswith("sqlite")
        self.writer = self.reader if self.shared_instance else ShapeDB(settings=store)
        self.index_dir = store.index_dir
        self.url = store.url
        self._rw = RWLock()
        self._write = threading.Lock()
        self._subsets: dict[tuple[Any, ...], tuple[np.ndarray, Any]] = {}
        self._subset_lock = threading.Lock()
        self._subset_fill = threading.Lock()
        self.fits = (IsolatedFits(slots=settings.fit_processes, timeout_s=settings.fit_timeout_s)
                     if settings.fit_processes > 0 else None)

    def close(self) -> None:
        """Stop running fits, save the indexes and release both connections."""
        if self.fits is not None:
            self.fits.close()
        with self._write, self._rw.exclusive():
            try:
                if self.writer is not self.reader:
                    self.writer.close()
            finally:
                self.reader.close()

    @property
    def core(self) -> str:
        """Module used for fits (``shapelib``, or a test fake)."""
        return self.reader.core

    # -- writes ----------------------------------------------------------------------------
    @contextmanager
    def writing(self) -> Iterator[ShapeDB]:
        """The writer instance, one writer at a time."""
        with self._write:
            if self.shared_instance:
                with self._rw.exclusive():
                    yield self.writer
            else:
                yield self.writer

    def ingest_points(self, points: np.ndarray, *, name: str, label: str | None = None,
                      meta: dict[str, Any] | None = None, **kwargs: Any) -> dict[str, Any]:
        """:meth:`index.ShapeDB.ingest_points` (nothing is stored when it raises), with the
        fit outside the write lock: fit first, then one short write transaction.

        A name stored with another label is refused as :class:`index.Conflict` (409) here,
        before the fit and again under the lock: ``ingest_points`` reports every failure
        as ``BadRequest``.  A fit over the time limit raises :class:`index.errors.FitTimeLimit`.
        """
        name, label = check_name(name), check_label(label)  # before the fit
        self._check_label(name, label)
        task = self.writer.points_task(points, **kwargs)
        prep = self.fits.prepare(task) if self.fits is not None else prepare(task)
        with self.writing() as db:
            self._check_label(name, label, db=db)
            return db.store_prepared(prep, name=name, label=label, meta=meta)

    def _check_label(self, name: str | None, label: str | None, *,
                     db: ShapeDB | None = None) -> None:
        if name is None or label is None:
            return
        exists, stored = (db or self.reader).specimen_label(name)
        if exists and stored != label:
            raise Conflict(f"specimen {name!r} exists with label {stored!r}, not {label!r}")

    def delete_specimen(self, specimen_id: int) -> dict[str, Any]:
        with self.writing() as db:
            return db.delete_specimen(specimen_id=specimen_id)

    def set_label(self, specimen_id: int, label: str | None) -> dict[str, Any]:
        with self.writing() as db:
            return db.set_label(specimen_id=specimen_id, label=label)

    def rerun(self, fit_id: int) -> list[dict[str, Any]]:
        with self.writing() as db:
            return db.rerun(fit_id=fit_id, progress=False)  # a server draws no bar

    # -- reads ------------------------------------------------------------------------------
    def get_fit(self, fit_id: int) -> dict[str, Any]:
        return self.reader.get_fit(fit_id)

    def list_fits(self, **kwargs: Any) -> list[dict[str, Any]]:
        return self.reader.list_fits(**kwargs)

    def list_specimens(self, **kwargs: Any) -> dict[str, Any]:
        return self.reader.list_specimens(**kwargs)

    def spaces(self) -> list[dict[str, Any]]:
        return self.reader.spaces()

    def get_specimen(self, specimen_id: int) -> dict[str, Any]:
        return self.reader.get_specimen(specimen_id)

    def scan_points(self, scan_id: int) -> np.ndarray:
        return self.reader.scan_points(scan_id)

    def fit_signature(self, fit_id: int) -> tuple[str, np.ndarray]:
        return self.reader.fit_signature(fit_id)

    def count_fits(self) -> int:
        return self.reader.count_fits()

    # -- search -----------------------------------------------------------------------------
    def query_config(self, *, space: str | None, dim: int | None) -> tuple[str, dict[str, Any]]:
        """Signature space for a query of ``dim``-D points and the reference fit config
        (``fit_kwargs``, ``sampling``, ``dim``) its stored fits were made with."""
        chosen = self.reader.choose_space(space=space, point_dim=dim)
        return chosen, self.reader.reference_config(chosen)

    def search(self, signature: np.ndarray, *, space: str, k: int = 10,
               label: str | None = None, exclude: Sequence[int] = (),
               query_fit: int | None = None, all_fits: bool = False) -> list[dict[str, Any]]:
        """Ranked stored fits nearest to ``signature`` (dim,) in ``space`` (Euclidean), one
        per specimen unless ``all_fits``.

        Same contract as :meth:`index.ShapeDB.query_vector`, safe under concurrency.
        """
        _check_k(k)
        vi, state = self._index(space)
        subset = self._candidates(space, label, state)
        with self._rw.shared():
            return self._ranked(vi, state, signature, k=k, subset=subset, exclude=exclude,
                                query_fit=query_fit, all_fits=all_fits)

    def search_by_fit(self, fit_id: int, *, k: int = 10, label: str | None = None,
                      all_fits: bool = False) -> dict[str, Any]:
        """``{"space", "query": {"fit_id"}, "results"}``: the fits nearest to a stored fit
        (itself and its rerun family left out)."""
        space, sig = self.fit_signature(fit_id)
        res = self.search(sig, space=space, k=k, label=label, query_fit=fit_id,
                          all_fits=all_fits)
        return {"space": space, "query": {"fit_id": int(fit_id)}, "results": res}

    def search_by_fit_now(self, fit_id: int, *, k: int = 10, label: str | None = None,
                          all_fits: bool = False) -> dict[str, Any] | None:
        """:meth:`search_by_fit` if it can be answered without waiting, else ``None``.

        The event loop calls this before handing the request to a thread: a search of a
        current index costs ~0.1-0.3 ms, less than the hop to a worker thread, and 16
        requests at once in threads queue on the GIL.  It declines (``None``) whenever it
        could block or take long: the store is not a SQLite file (reads go over a network),
        the index must first catch up with SQL, the ids of ``label`` are not cached, a sync
        holds or waits for the index lock, ``k`` is large, or the index is a large flat one.
        Errors (unknown fit) are raised as by :meth:`search_by_fit`.
        """
        fast = self.reader.fast
        if fast is None or int(k) > INLINE_MAX_K:
            return None
        _check_k(k)
        space, sig = self.fit_signature(fit_id)
        state = fast.state(space)
        vi = self.reader.index.loaded(space)
        if vi is None or not self.reader.index.current(vi, state) or (
                vi.index_type == "flat" and vi.count > INLINE_MAX_FLAT):
            return None
        assert state is not None
        subset = None
        if label is not None:
            subset = self._subsets.get((space, label, state))
            if subset is None:
                return None
        with self._rw.try_shared() as ok:
            if not ok:
                return None
            res = self._ranked(vi, state, sig, k=k, subset=subset, exclude=(),
                               query_fit=fit_id, all_fits=all_fits)
        return {"space": space, "query": {"fit_id": int(fit_id)}, "results": res}

    def _ranked(self, vi: Any, state: tuple[Any, ...], signature: np.ndarray, *, k: int,
                subset: tuple[np.ndarray, Any] | None, exclude: Sequence[int],
                query_fit: int | None = None, all_fits: bool = False
                ) -> list[dict[str, Any]]:
        """Search ``vi`` (index lock held) and describe the hits (see
        :func:`index.query.ranked_hits`)."""
        space = vi.space
        sig = np.asarray(signature, np.float32).ravel()
        if sig.size != vi.dim or not np.all(np.isfinite(sig)):
            raise BadRequest(f"signature must be {vi.dim} finite numbers for space {space!r}")
        excl = {int(e) for e in exclude}
        selector = None
        if subset is not None:
            ids_in, selector = subset
            if ids_in.size <= len(excl) and excl.issuperset(ids_in.tolist()):
                return []
        epoch = (space, state[0], state[2])

        def search(n: int) -> tuple[np.ndarray, np.ndarray]:
            d2, ids = vi.search(sig[None, :], n, selector=selector)
            return d2[0], ids[0]

        total = vi.count if subset is None else int(subset[0].size)
        return ranked_hits(search, lambda ids: self.reader.describe(ids, epoch=epoch),
                           k=int(k), total=total, exclude=excl, query_fit=query_fit,
                           all_fits=all_fits)

    def _index(self, space: str) -> tuple[Any, tuple[Any, ...]]:
        """The reader's index of ``space``, synced with SQL; and the state it reflects."""
        manager = self.reader.index
        state = manager.sql_state(space)
        vi = manager.loaded(space)
        if vi is not None and manager.current(vi, state):
            assert state is not None
            return vi, state
        with self._rw.exclusive():
            vi = manager.get(space)  # catch up with SQL (mutates the index)
            return vi, (vi.state_uid, vi.seq, vi.delete_seq)

    def _candidates(self, space: str, label: str | None,
                    state: tuple[Any, ...]) -> tuple[np.ndarray, Any] | None:
        """Ids of ``label``'s fits in ``space`` and their FAISS selector (``None``: all)."""
        if label is None:
            return None
        # Labels never change in place and every new or deleted fit bumps the space's state,
        # so the id set of (space, label) is valid for as long as the state is.
        key = (space, label, state)
        hit = self._subsets.get(key)
        if hit is not None:
            return hit
        with self._subset_fill:  # one thread builds it; the others then find it cached
            hit = self._subsets.get(key)
            if hit is not None:
                return hit
            ids = self.reader.fit_ids(space=space, label=label)
            out = (ids, id_selector(ids))
            with self._subset_lock:
                while len(self._subsets) >= SUBSET_CACHE:
                    self._subsets.pop(next(iter(self._subsets)))
                self._subsets[key] = out
            return out


def _check_k(k: int) -> None:
    if not 1 <= int(k) <= DEFAULTS.max_k:
        raise BadRequest(f"k must be between 1 and {DEFAULTS.max_k}, got {k}")


__all__ = ["Library", "RWLock"]
