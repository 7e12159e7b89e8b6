"""The store: :class:`ShapeDB`, used by the CLI and the HTTP API.

The database is the source of truth; the vector indexes are caches kept in step by
:class:`~index.sync.IndexManager`.  Every method takes keyword-only arguments and raises
:class:`~index.errors.StoreError` subclasses for bad requests.
"""

from __future__ import annotations

import glob
import os
import sqlite3
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import writer
from .defaults import DEFAULTS
from .errors import BadRequest, NotFound, ReadOnlyStorage, StoreError
from .fastread import Memo, RowCache
from .names import check_label, check_meta, check_name
from .progress import ProgressArg, ProgressFn, reporting, resolve
from .reads import EngineReads, Reads, SqliteReads
from .settings import StoreSettings, load_settings
from .sqlitefile import file_access

if TYPE_CHECKING:
    import numpy as np
    from sqlalchemy import Engine

    from .sync import IndexManager
    from .worker import FileTask, Prepared

# The read commands (list, show, query, check) of a SQLite file at the current schema run
# over :mod:`index.reads` and import neither SQLAlchemy nor numpy here: what writes (the
# engine, the models, the ingest machinery) is imported where it is first used.

#: File suffixes picked up when a directory is ingested (shapelib's mesh and point formats).
SCAN_SUFFIXES = (".glb", ".obj", ".off", ".ply", ".stl", ".csv", ".npy", ".pts", ".tsv",
                 ".txt", ".xyz")

def expand_paths(paths: Iterable[str | os.PathLike[str]], *,
                 strict: bool = False) -> list[Path]:
    """Files named by ``paths``: files as given, directories recursively, globs expanded.

    A name that matches nothing is kept (and reported as failed when it is loaded).

    Raises
    ------
    BadRequest
        ``strict`` and a directory holds no shape file or a glob matches no file.
    """
    out: list[Path] = []
    for raw in paths:
        s = os.fspath(raw)
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file()
                           and q.suffix.lower() in SCAN_SUFFIXES
                           and not _hidden(q.relative_to(p)))
            if strict and not found:
                raise BadRequest(f"directory {s} holds no shape file "
                                 f"({', '.join(SCAN_SUFFIXES)})")
        elif not p.exists() and glob.has_magic(s):
            found = sorted(Path(q) for q in glob.glob(s, recursive=True) if Path(q).is_file())
            if strict and not found:
                raise BadRequest(f"no file matches {s!r}")
        else:
            found = [p]
        out += found
    seen: set[Path] = set()
    return [p for p in out if not (p in seen or seen.add(p))]  # type: ignore[func-returns-value]


class ShapeDB:
    """A shape database: SQL tables plus one FAISS index per signature space.

    Parameters
    ----------
    url : str or path, optional
        SQLite path or SQLAlchemy URL; default ``SHAPELIB_DB`` or ``./shapelib.db``.
    index_dir : str or path, optional
        Index directory; default ``SHAPELIB_INDEX_DIR`` or ``<db file>.faiss/``.
    upgrade : bool or None
        Schema migration policy (see :func:`index.migrate.ensure_schema`); ``True`` (a
        migration is a write, even when there is nothing to migrate) on a read-only database
        raises :class:`~index.errors.ReadOnlyStorage` before anything is read.
    core : str, optional
        Module implementing the shapelib core contract (default ``SHAPELIB_CORE`` or
        ``shapelib``; tests pass a fake).
    settings : StoreSettings, optional
        Ready settings (then ``url`` and ``index_dir`` are ignored).
    create : bool
        Create a missing SQLite file (default); ``False`` raises :class:`NotFound` instead
        (read-only uses, so that a mistyped path is an error, not a new empty database).
    """

    def __init__(
        self, url: str | os.PathLike[str] | None = None, *,
        index_dir: str | os.PathLike[str] | None = None, upgrade: bool | None = None,
        core: str | None = None, settings: StoreSettings | None = None, create: bool = True,
    ) -> None:
        try:
            self.settings = settings or load_settings(url, index_dir=index_dir)
        except StoreError:  # a bad setting, with its own message
            raise
        except Exception as exc:
            if not _url_error(exc):
                raise
            raise BadRequest(f"invalid database {url!r}: {exc}") from None
        path = self.settings.sqlite_path
        if path is not None and not path.parent.is_dir():
            raise BadRequest(f"directory of database {path} does not exist")
        if path is not None and not create and not path.is_file():
            raise NotFound(f"no database at {path}")
        if path is not None and path.is_file() and path.stat().st_size == 0:
            # SQLite would take it for a new database; it is more often what is left of a
            # failed copy or a full disk, and a new schema written into it would hide that
            raise BadRequest(f"{path} is an empty file (0 bytes), not a shapelib database; "
                             "remove it to start a new database there")
        if path is not None and create and not path.exists() and not os.access(path.parent,
                                                                               os.W_OK):
            raise ReadOnlyStorage(f"the folder {path.parent} is read-only here (folder or "
                                  f"mount): no new database can be created at {path}; "
                                  "nothing was written")
        self.core = core or self.settings.core
        self._access = access = file_access(path) if path is not None and path.is_file() else None
        #: The database cannot be written here (a read-only file, folder or mount): reads
        #: work, every write raises :class:`~index.errors.ReadOnlyStorage`, and the index
        #: files are read but never written (indexes catch up in memory).
        self.read_only = access is not None and access.read_only
        if upgrade and self.read_only:  # ``db upgrade`` is a write, even at head
            self.check_writable()
        self._lock = threading.Lock()
        self._engine: Engine | None = None
        self._index: IndexManager | None = None
        #: ``sqlite3`` reads of a SQLite file (``None`` for other databases).
        self.fast: SqliteReads | None = (
            SqliteReads(path, immutable=access is not None and access.immutable,
                        busy_timeout_s=self.settings.busy_timeout_s)
            if path is not None else None)
        #: Every read of the store (see :mod:`index.reads`): ``fast`` on a SQLite file, the
        #: SQLAlchemy engine elsewhere.
        self.reads: Reads = self.fast if self.fast is not None else EngineReads(
            lambda: self.engine)
        #: Summary rows of search hits, kept per space epoch (see :mod:`index.fastread`).
        self.rows = RowCache(DEFAULTS.row_cache)
        #: Aggregates of the query path (reference fit config, fits per space) by state.
        self.memo = Memo()
        try:
            self.revision = self._open_schema(upgrade=upgrade, create=create)
        except BaseException:
            self.close()
            raise

    def _open_schema(self, *, upgrade: bool | None, create: bool) -> str:
        """The schema revision, after migrating when allowed (see
        :func:`index.migrate.ensure_schema`).  A SQLite file already at
        :data:`~index.schema.HEAD_REVISION` is known from one row read with ``sqlite3``;
        anything else (a new, outdated, foreign or damaged database, another backend) goes
        through the engine and :func:`~index.migrate.ensure_schema`, which says what is
        wrong."""
        from .schema import HEAD_REVISION, stored_revision

        if self.fast is not None and self._access is not None and upgrade is not True:
            try:
                if stored_revision(self.fast) == HEAD_REVISION:
                    return HEAD_REVISION
            except sqlite3.DatabaseError:  # damaged: ensure_schema reports it
                pass
        from sqlalchemy.exc import DatabaseError, OperationalError

        from .migrate import ensure_schema

        try:
            return ensure_schema(self.engine, upgrade=upgrade, create=create,
                                 read_only=self.read_only)
        except (OperationalError, DatabaseError) as exc:
            raise BadRequest(f"cannot open database {self.settings.url}: "
                             f"{str(exc.orig).splitlines()[0]}") from None

    @property
    def engine(self) -> Engine:
        """The SQLAlchemy engine (writes, and reads of databases other than SQLite files),
        created on first use."""
        with self._lock:
            if self._engine is None:
                from sqlalchemy.exc import ArgumentError

                from .db import make_engine

                try:
                    self._engine = make_engine(self.settings.url,
                                               busy_timeout_s=self.settings.busy_timeout_s,
                                               access=self._access)
                except ArgumentError as exc:  # an unknown dialect or driver
                    raise BadRequest(f"invalid database {self.settings.url!r}: {exc}") from None
            return self._engine

    @property
    def index(self) -> IndexManager:
        """The vector indexes, kept in step with SQL (FAISS and numpy load on first use)."""
        with self._lock:
            if self._index is None:
                from .sync import IndexManager
                from .vectors import IndexFiles

                files = (IndexFiles(self.settings.index_dir, read_only=self.read_only)
                         if self.settings.index_dir else None)
                self._index = IndexManager(self.reads, files, engine=lambda: self.engine)
            return self._index

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        """Save changed indexes and release the database."""
        try:
            if self._index is not None:
                self._index.save()
        finally:
            if self.fast is not None:
                self.fast.close()
            if self._engine is not None:
                self._engine.dispose()

    def __enter__(self) -> ShapeDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def check_writable(self) -> None:
        """Raise :class:`~index.errors.ReadOnlyStorage` when the database is :attr:`read_only`
        (before any work, so a refused write changes nothing)."""
        if self.read_only:
            raise ReadOnlyStorage(f"the database {self.settings.sqlite_path} is read-only here "
                                  "(file, folder or mount); it was opened for reading and "
                                  "nothing was written")

    def __repr__(self) -> str:
        return f"ShapeDB({self.settings.url!r})"

    # -- ingest ----------------------------------------------------------------------------
    def ingest(
        self, paths: Sequence[str | os.PathLike[str]], *, label: str | None = None,
        meta: dict[str, Any] | None = None, models: Sequence[str] | None = None, seed: int = 0,
        options: dict[str, Any] | None = None, n_samples: int = DEFAULTS.n_samples,
        jobs: int = 1, names: Sequence[str] | None = None, save_every: int = DEFAULTS.save_every,
        progress: ProgressArg = None, executor: str = "local",
        scheduler: str | None = None, space: str | None = None,
        labels: Sequence[str | None] | None = None,
        metas: Sequence[dict[str, Any] | None] | None = None,
    ) -> dict[str, Any]:
        """Fit and store files; idempotent; a bad file is reported and the rest goes on.

        Parameters
        ----------
        paths : sequence of str or path
            Files, directories (recursive) or glob patterns.
        label, meta : optional
            Label and free metadata of new specimens (named by file stem unless ``names``).
        labels, metas : sequence, optional
            Per-file label and metadata, one per file ``paths`` expands to (as ``names``;
            :func:`index.labels.labels_for` builds them from a CSV, the parent folder or
            the file stem); an entry ``None`` falls back to ``label`` / ``meta``.
        models : sequence of str, optional
            Models to fit (default: ``superquadric`` for 3D, ``superellipse`` for 2D).
        seed : int
            Seed of the sampling and of the fit.
        options : dict, optional
            Extra keyword arguments of ``shapelib.fit``.
        n_samples : int
            Surface samples drawn from meshes.
        jobs : int
            Fits at a time: 1 = in process; ``n > 1`` = this process and ``n - 1`` worker
            processes (see :mod:`index.executors`); with ``executor="dask"`` and no
            scheduler, the workers of the LocalCluster started (at least 2).
        save_every : int
            Write the index files after this many stored specimens (and at the end).
        progress : None, bool or callable
            ``progress(done, total, item)`` after each item is stored (or reported failed),
            in input order; ``None`` (default): a bar on standard error when it is an
            interactive terminal, else nothing; ``True``: a bar; ``False``: nothing
            (:mod:`index.progress`).
        executor : {"local", "dask"}
            Where the fits run (see :mod:`index.executors`); results are always written
            here, one transaction per specimen.
        scheduler : str, optional
            Address of a Dask scheduler (``executor="dask"``); default: a LocalCluster.
        space : str, optional
            Signature space to store (default: the fit's own, ``shapelib.signature_spaces``
            lists them, unless the library holds another version of it and none of this
            one: then that version, :func:`index.query.library_spaces`), e.g.
            ``"superquadric-3d-v2"``; part of the dedup key when given.

        Returns
        -------
        dict
            ``{"items": [...], "stored": n, "exists": n, "failed": n, "fit_ids": [...],
            "warnings": [...]}`` (warnings: index files that could not be written, e.g. disk
            full; the fits are stored regardless); each item has ``path``, ``name``,
            ``status`` (stored/exists/failed), ``fit_ids`` and ``error``.
        """
        from . import executors  # on use, as the other services the read commands never need

        self.check_writable()
        self._check_fit_args(models=models, seed=seed, n_samples=n_samples, jobs=jobs)
        executors.check_executor(executor, scheduler)
        report = resolve(progress, "ingest")
        files = expand_paths(paths, strict=True)
        for what, seq in (("names", names), ("labels", labels), ("metas", metas)):
            if seq is not None and len(seq) != len(files):
                raise BadRequest(f"{what} has {len(seq)} entries for {len(files)} files")
        self._check_space(space)
        space_map = self._space_map(space)
        label, meta = check_label(label), check_meta(meta)
        from .worker import FileTask

        tasks = [FileTask(path=str(p), models=tuple(models) if models else None, seed=seed,
                          options=dict(options or {}), n_samples=n_samples, core=self.core,
                          url=self.settings.url, space=space, space_map=space_map)
                 for p in files]
        item_names = list(names) if names is not None else [p.stem for p in files]
        item_labels = [label if lb is None else check_label(lb)
                       for lb in labels or [None] * len(files)]
        item_metas = [meta if m is None else check_meta({**(meta or {}), **m})
                      for m in metas or [None] * len(files)]
        return self._run(tasks, item_names, labels=item_labels, metas=item_metas, jobs=jobs,
                         save_every=save_every, progress=report, executor=executor,
                         scheduler=scheduler)

    def ingest_points(
        self, points: Any, *, name: str, label: str | None = None,
        meta: dict[str, Any] | None = None, models: Sequence[str] | None = None,
        seed: int = 0, options: dict[str, Any] | None = None, source: str | None = None,
        info: dict[str, Any] | None = None, space: str | None = None,
    ) -> dict[str, Any]:
        """Fit and store one in-memory point array ``(n, 2|3)``; returns the ingest item.

        ``space`` as in :meth:`ingest`.  The same as :meth:`store_prepared` of
        :meth:`prepare_points`; a caller that must not hold a write lock while fitting calls
        the two itself.

        Raises
        ------
        BadRequest
            The points cannot be fitted (nothing is stored).
        """
        self.check_writable()
        name, label = check_name(name), check_label(label)
        prep = self.prepare_points(points, models=models, seed=seed, options=options,
                                   source=source, info=info, space=space)
        return self.store_prepared(prep, name=name, label=label, meta=meta)

    def points_task(
        self, points: Any, *, models: Sequence[str] | None = None, seed: int = 0,
        options: dict[str, Any] | None = None, source: str | None = None,
        info: dict[str, Any] | None = None, space: str | None = None,
    ) -> FileTask:
        """The fit task of an in-memory point array (checked; nothing is fitted or read)."""
        import numpy as np

        from .worker import FileTask

        self._check_fit_args(models=models, seed=seed, n_samples=1, jobs=1)
        arr = np.asarray(points, dtype=np.float64)
        inf = {"source": source, "format": "array", "kind": "points",
               "n_samples": int(arr.shape[0]) if arr.ndim else 0, "seed": seed, **(info or {})}
        self._check_space(space)
        return FileTask(path=source, models=tuple(models) if models else None, seed=seed,
                        options=dict(options or {}), n_samples=inf["n_samples"],
                        core=self.core, points=arr, info=inf, space=space,
                        space_map=self._space_map(space))

    def prepare_points(self, points: Any, **kwargs: Any) -> Prepared:
        """Fit an in-memory array without writing (stage 1 of :meth:`ingest_points`);
        keywords as :meth:`points_task`.  Failures are in ``Prepared.error``."""
        from .worker import prepare

        return prepare(self.points_task(points, **kwargs), self.engine)

    def store_prepared(self, prep: Prepared, *, name: str, label: str | None = None,
                       meta: dict[str, Any] | None = None, save: bool = True
                       ) -> dict[str, Any]:
        """Store a prepared fit in one short write transaction (stage 2 of
        :meth:`ingest_points`) and save the index files (unless ``save`` is false: the
        caller saves later, e.g. :meth:`close`; the files are a cache that catches up from
        SQL when opened); returns the ingest item.

        Raises
        ------
        BadRequest
            ``prep`` failed, or ``name`` is empty (nothing is stored).
        """
        self.check_writable()
        name, label, meta = check_name(name), check_label(label), check_meta(meta)
        rep = self._run_prepared(iter([(prep, name)]), labels=[label], metas=[meta],
                                 save_every=1 if save else 0, progress=None, total=1)
        item = rep["items"][0]
        if item["status"] == "failed":
            raise BadRequest(item["error"])
        return item

    def _space_map(self, space: str | None) -> dict[str, str] | None:
        """Where fits go when no ``space`` is given: :func:`index.query.library_spaces`."""
        if space is not None:
            return None
        from . import query
        from .records import load_core

        spaces_fn = getattr(load_core(self.core), "signature_spaces", None)
        if spaces_fn is None:
            return None
        return query.library_spaces(self, spaces_fn()) or None

    def _check_space(self, space: str | None) -> None:
        if space is None:
            return
        from .records import load_core

        spaces_fn = getattr(load_core(self.core), "signature_spaces", None)
        known = sorted(spaces_fn()) if spaces_fn is not None else []
        if space not in known:
            raise BadRequest(f"space must be one of {', '.join(known)}; got {space!r}")

    @staticmethod
    def _check_fit_args(*, models: Sequence[str] | None, seed: int, n_samples: int,
                        jobs: int) -> None:
        import numpy as np

        if isinstance(models, str):
            raise BadRequest("models must be a sequence of model names, not a string")
        if not isinstance(seed, int | np.integer) or seed < 0:
            raise BadRequest(f"seed must be a non-negative integer, got {seed!r}")
        if n_samples < 1:
            raise BadRequest(f"n_samples must be >= 1, got {n_samples}")
        if jobs < 1:
            raise BadRequest(f"jobs must be >= 1, got {jobs}")

    def _run(self, tasks: list[FileTask], names: list[str], *, labels: list[str | None],
             metas: list[dict[str, Any] | None], jobs: int, save_every: int,
             progress: ProgressFn | None, executor: str = "local",
             scheduler: str | None = None) -> dict[str, Any]:
        from . import executors

        stream = executors.prepared(tasks, names, engine=self.engine, jobs=jobs,
                                    executor=executor, scheduler=scheduler)
        return self._run_prepared(stream, labels=labels, metas=metas, save_every=save_every,
                                  progress=progress, total=len(tasks))

    def _run_prepared(self, stream: Iterator[tuple[Prepared, str]], *,
                      labels: Sequence[str | None], metas: Sequence[dict[str, Any] | None],
                      save_every: int, progress: ProgressFn | None,
                      total: int) -> dict[str, Any]:
        with reporting(progress, total) as step:
            return writer.write_stream(self, stream, labels=labels, metas=metas,
                                      save_every=save_every, step=step)

    # -- delegated services ----------------------------------------------------------------
    def query(self, **kwargs: Any) -> dict[str, Any]:
        """k-NN search; see :func:`index.query.query`."""
        from . import query

        return query.query(self, **kwargs)

    def query_vector(self, signature: Any, *, space: str, k: int = 10,
                     label: str | None = None, where: dict[str, str] | None = None,
                     exclude: Sequence[int] = (), query_fit: int | None = None,
                     all_fits: bool = False) -> list[dict[str, Any]]:
        """Ranked stored fits nearest to ``signature`` (dim,) in ``space``, one per specimen
        unless ``all_fits``; see :func:`index.query.query_vector`."""
        import numpy as np

        from . import query

        return query.query_vector(self, np.asarray(signature, np.float32), space=space, k=k,
                                  label=label, where=where, exclude=exclude,
                                  query_fit=query_fit, all_fits=all_fits)

    def rerun(self, *, fit_id: int | None = None, all_fits: bool = False,
              progress: ProgressArg = None) -> list[dict[str, Any]]:
        """Re-execute stored experiments; see :func:`index.maintenance.rerun` (``progress``
        as in :meth:`ingest`, once per rerun).  Each fit runs in a fit worker stopped after
        ``settings.fit_timeout_s`` (``SHAPELIB_FIT_TIMEOUT_S``): past it the rerun raises
        :class:`~index.errors.FitTimeLimit` naming the fit."""
        from . import maintenance

        self.check_writable()
        return maintenance.rerun(self, fit_id=fit_id, all_fits=all_fits, progress=progress,
                                 timeout_s=self.settings.fit_timeout_s)

    def check(self, *, deep: bool = True) -> dict[str, Any]:
        """Consistency report ``{"ok", "problems", "repaired", "counts"}``."""
        from . import maintenance

        return maintenance.check(self, deep=deep)

    def reindex(self, *, space: str | None = None, index_type: str | None = None,
                options: dict[str, Any] | None = None,
                progress: ProgressArg = None) -> list[dict[str, Any]]:
        """Rebuild indexes from SQL (optionally switching type); reports recall vs exact;
        see :func:`index.maintenance.reindex` (``progress`` as in :meth:`ingest`, once per
        space)."""
        from . import maintenance

        self.check_writable()
        return maintenance.reindex(self, space=space, index_type=index_type, options=options,
                                   progress=progress)

    def set_label(self, *, label: str | None, specimen_id: int | None = None,
                  name: str | None = None) -> dict[str, Any]:
        """Relabel a specimen (by id or name); see :func:`index.labels.set_label`."""
        from . import labels

        self.check_writable()
        return labels.set_label(self, label=label, specimen_id=specimen_id, name=name)

    def find_specimen(self, key: str | int) -> int:
        """Id of the specimen ``key`` names: an id, or else a name (see
        :func:`index.labels.find_specimen`)."""
        from . import labels

        return labels.find_specimen(self, key)

    def delete_fit(self, fit_id: int) -> dict[str, Any]:
        """Delete one fit (with its reruns) and its vector; the specimen and scan stay."""
        from . import maintenance

        self.check_writable()
        return maintenance.delete_fit(self, fit_id=fit_id)

    def delete_specimen(self, *, specimen_id: int | None = None,
                        name: str | None = None) -> dict[str, Any]:
        """Delete a specimen with its scans, fits and vectors."""
        from . import maintenance

        self.check_writable()
        return maintenance.delete_specimen(self, specimen_id=specimen_id, name=name)

    def list_fits(self, **kwargs: Any) -> list[dict[str, Any]]:
        """Summaries of stored fits; see :func:`index.catalog.list_fits`."""
        from . import catalog

        return catalog.list_fits(self, **kwargs)

    def get_fit(self, fit_id: int) -> dict[str, Any]:
        """Everything about one fit, provenance included."""
        from . import catalog

        return catalog.get_fit(self, fit_id=fit_id)

    def list_specimens(self, **kwargs: Any) -> dict[str, Any]:
        """A keyset page of specimens; see :func:`index.catalog.list_specimens`."""
        from . import catalog

        return catalog.list_specimens(self, **kwargs)

    def spaces(self) -> list[dict[str, Any]]:
        """Signature spaces with fits, their dimension, count and index type."""
        from . import catalog

        return catalog.spaces(self)

    def get_specimen(self, specimen_id: int) -> dict[str, Any]:
        """One specimen with its scans and fits; see :func:`index.catalog.get_specimen`."""
        from . import catalog

        return catalog.get_specimen(self, specimen_id=specimen_id)

    def specimen_label(self, name: str) -> tuple[bool, str | None]:
        """``(exists, label)`` of the specimen called ``name``."""
        from . import catalog

        return catalog.specimen_label(self, name=name)

    def scan_points(self, scan_id: int) -> np.ndarray:
        """The stored points ``(n, d)`` float64 of a scan, exactly as fitted."""
        from . import catalog

        return catalog.scan_points(self, scan_id=scan_id)

    def count_fits(self) -> int:
        """Number of stored fits."""
        from . import catalog

        return catalog.count_fits(self)

    def fit_signature(self, fit_id: int) -> tuple[str, np.ndarray]:
        """Signature space and vector ``(dim,)`` float32 of a stored fit."""
        from . import query

        return query.fit_signature(self, fit_id)

    def fit_ids(self, *, space: str, label: str | None = None,
                where: dict[str, str] | None = None) -> np.ndarray:
        """Ids of the fits of ``space`` filtered by specimen label and metadata."""
        from . import query

        return query.fit_ids(self, space=space, label=label, where=where)

    def choose_space(self, *, space: str | None = None, point_dim: int | None = None) -> str:
        """The space a query searches; see :func:`index.query.choose_space`."""
        from . import query

        return query.choose_space(self, space=space, point_dim=point_dim)

    def reference_config(self, space: str) -> dict[str, Any]:
        """Fit kwargs and sampling of most stored fits of ``space`` (queries use them)."""
        from . import query

        return query.reference_config(self, space)

    def describe(self, ids: list[int], *,
                 epoch: tuple[str, str, int] | None = None) -> dict[int, dict[str, Any]]:
        """Summary rows of fits by id; see :func:`index.query.describe`."""
        from . import query

        return query.describe(self, ids, epoch=epoch)

    def export(self, path: str | os.PathLike[str], *, label: str | None = None) -> dict[str, Any]:
        """Write specimens, scans (points) and fits as JSON lines; see :mod:`index.exchange`."""
        from . import exchange

        return exchange.export(self, path=path, label=label)

    def import_(self, path: str | os.PathLike[str]) -> dict[str, Any]:
        """Read an export; all lines are validated before anything is written."""
        from . import exchange

        self.check_writable()
        return exchange.import_(self, path=path)


def _hidden(rel: Path) -> bool:
    """Hidden files and directories, and index directories, are not scans."""
    return any(part.startswith(".") or part.endswith(".faiss") for part in rel.parts)


def _url_error(exc: Exception) -> bool:
    """Is ``exc`` SQLAlchemy's (or the settings') error for a malformed database URL?  (Only
    an error makes this import SQLAlchemy: the URL parser raised it, so it is loaded.)"""
    if isinstance(exc, ValueError):
        return True
    from sqlalchemy.exc import ArgumentError

    return isinstance(exc, ArgumentError)
