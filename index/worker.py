"""Work done per file, in worker processes or in process: load, hash, fit.

Workers never write to the database (the parent writes one transaction per specimen); they
only read it, when they can reach it, to skip fits that are already stored.  BLAS is limited
to one thread per worker.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from sqlalchemy import Engine, bindparam, select
from sqlalchemy.engine import make_url
from sqlalchemy.exc import InterfaceError, OperationalError

from .codec import canonical_points, compress_points, points_sha256
from .db import make_engine, snapshot_reader
from .models import Experiment, Scan
from .records import (
    FitRecord,
    dedup_key,
    default_model,
    load_core,
    params_dict,
    run_fit,
    signature_in,
)
from .settings import sqlite_file


@dataclass(frozen=True)
class FileTask:
    """One input to ingest.

    ``points`` is given for in-memory input (``ingest_points``), else ``path`` is loaded.
    """

    path: str | None
    models: tuple[str, ...] | None
    seed: int
    options: dict[str, Any]
    n_samples: int
    core: str = "shapelib"
    url: str | None = None
    points: np.ndarray | None = None
    info: dict[str, Any] | None = None
    space: str | None = None
    #: ``{fit's own space: library's space}`` where ``space`` is not given
    #: (:func:`index.query.library_spaces`).
    space_map: dict[str, str] | None = None


@dataclass
class Prepared:
    """A loaded and fitted file, ready to be stored (or the reason it failed)."""

    task: FileTask
    points: np.ndarray | None = None
    sha256: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    sampling: dict[str, Any] = field(default_factory=dict)
    keys: list[str] = field(default_factory=list)
    blob: bytes = b""
    records: list[FitRecord] = field(default_factory=list)
    error: str | None = None


def init_worker() -> None:
    """Worker setup (local pool and Dask): one BLAS/OpenMP thread per worker."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def init_pool_worker() -> None:
    """Initializer of the local pool's workers: :func:`init_worker`, and exit as soon as the
    process that started the pool is gone (after ``kill -9`` it cannot stop its workers)."""
    init_worker()
    parent = multiprocessing.parent_process()
    if parent is None:
        return
    sentinel = parent.sentinel

    def exit_with_parent() -> None:
        multiprocessing.connection.wait([sentinel])  # ready when the parent has exited
        os._exit(1)

    threading.Thread(target=exit_with_parent, name="shapelib-exit-with-parent",
                     daemon=True).start()


@lru_cache(maxsize=4)
def _reader(url: str) -> Engine | None:
    """A read engine for ``url`` in a worker, or ``None`` when the database is not reachable
    from here (a SQLite file on another machine than a Dask worker): never create one."""
    f = sqlite_file(url)
    if make_url(url).get_backend_name() == "sqlite" and (f is None or not f.is_file()):
        return None
    return make_engine(url)


def _known_keys(engine: Engine | None, sha: str) -> set[str]:
    """:func:`stored_keys`, or nothing when the database cannot be read from this worker.

    Skipping is only an optimisation: the writer checks the dedup keys again in its own
    transaction, so a worker that cannot read the database just fits everything.
    """
    if engine is None:
        return set()
    try:
        return stored_keys(engine, sha)
    except (OperationalError, InterfaceError):
        return set()


_STORED_KEYS = (select(Experiment.dedup_key).join(Scan, Experiment.scan_id == Scan.id)
                .where(Scan.sha256 == bindparam("sha"), Experiment.dedup_key.is_not(None)))


def stored_keys(engine: Engine, sha: str) -> set[str]:
    """Dedup keys of the original fits already stored for the scan ``sha``."""
    with snapshot_reader(engine).connect() as c:  # one Core statement, no ORM session
        return set(c.scalars(_STORED_KEYS, {"sha": sha}))


def prepare(task: FileTask, engine: Engine | None = None) -> Prepared:
    """Load, hash and fit one input; errors are returned in ``Prepared.error``, not raised."""
    core = load_core(task.core)
    clean: tuple[type[BaseException], ...] = (getattr(core, "ShapelibError", ValueError),
                                              OSError, ValueError)
    out = Prepared(task=task)
    try:
        if task.points is not None:
            pts, info = task.points, dict(task.info or {})
        else:
            assert task.path is not None
            pts, info = core.load_points_info(task.path, n_samples=task.n_samples,
                                              seed=task.seed)
        a = canonical_points(pts)
        if not np.all(np.isfinite(a)):
            raise ValueError("points contain NaN or infinite coordinates")
        out.points, out.info = a, dict(info)
        out.sha256 = points_sha256(a)
        out.sampling = {"n_samples": task.n_samples, "seed": task.seed}
        if engine is None and task.url is not None:
            engine = _reader(task.url)
        have = _known_keys(engine, out.sha256)
        for model in task.models or (default_model(a.shape[1]),):
            key = dedup_key(model=model, seed=task.seed, options=task.options, space=task.space)
            out.keys.append(key)
            if key in have:
                continue
            kwargs = {**task.options, "model": model, "seed": task.seed}
            out.records.append(run_fit(core, a, kwargs=kwargs, key=key, space=task.space,
                                       space_map=task.space_map))
        if out.records or not have:
            # the scan may be new: compress here, which keeps the single writer lean
            # (every key stored means the scan is stored, and its points are not written)
            out.blob = compress_points(a)
    except clean as exc:
        out.error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except Exception as exc:  # a bad file must not stop the batch
        out.error = f"{type(exc).__name__}: {exc}"
    return out


def fit_points(core: str, points: np.ndarray, kwargs: dict[str, Any],
               report: Any = None) -> Any:
    """``core.fit(points, **kwargs)``, the result as it is (a fit preview); ``report`` is
    passed as the fit's ``progress`` callable when given.  Picklable by reference, for
    :meth:`index.isolated.IsolatedFits.run`."""
    extra = {"progress": report} if report is not None else {}
    return load_core(core).fit(points, **kwargs, **extra)


def query_signature(core: str, points: np.ndarray, kwargs: dict[str, Any],
                    space: str) -> tuple[np.ndarray, dict[str, Any]]:
    """Fit a query's points as the stored fits of ``space`` were; ``(signature (dim,)
    float32 in space, {"eof": float, "params": the params column's dict})``.  Raises the
    core's error (or ``ValueError``) when the fit cannot be described in ``space``.

    Only plain data comes back, not the fit result: unpickling a result in the server would
    import the core's model and mesh modules there (trimesh, scipy.spatial: ~1 s of CPU
    holding the interpreter lock of the process answering searches, on its first query)
    and carry the fit's arrays across the pipe for nothing."""
    c = load_core(core)
    res = c.fit(points, **kwargs)
    sig, _ = signature_in(c, res, space)
    return sig, {"eof": float(res.eof), "params": params_dict(res)}
