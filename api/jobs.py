"""Background fits that survive a server restart.

Jobs live in their own small SQLite file (default ``<index dir>/jobs.sqlite``, not the main
database, so the store's schema and migrations are untouched).  A job row keeps its input
points (compressed ``float64``), its request, its progress, and its result or error.  On start
the runner queues again every job left ``queued`` or ``running`` by a previous process; fits
are seeded, so a restarted job gives the result the interrupted one would have.

Statuses: ``queued`` -> ``running`` -> ``done`` | ``failed``.

Retention: a job's points are dropped when it ends, except those of a finished fit preview
(``fit`` done), which ``POST /jobs/{id}/save`` still needs; finished jobs are deleted
``SHAPELIB_JOB_RETENTION_H`` hours (default 24) after they ended, checked whenever a job is
created and at start.  So the file holds the unfinished jobs, plus a day of finished ones
(small rows) and of unsaved previews.

Several server processes (``shapelib serve --workers N``) share one jobs file.  Each
:class:`JobRunner` has a random id and, for as long as it lives, holds an exclusive ``flock`` on
its own lock file ``<jobs file>.runners/<id>.lock``; every job row names the runner that owns
it.  On start a runner resumes only the unfinished jobs whose owner is gone (no owner, or its
lock can be taken), claiming each with a compare-and-set on the owner, so a job is never run
by two live processes and an orphan is resumed by exactly one.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sqlite3
import threading
import time
import uuid
import zlib
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from index.errors import StoreError
from shapelib.errors import ShapelibError

from .errors import NotFound

try:  # POSIX advisory locks mark live runners; elsewhere every unfinished job is resumed
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger("shapelib.api.jobs")

STATUSES = ("queued", "running", "done", "failed")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL,
    request TEXT NOT NULL,
    n_points INTEGER NOT NULL,
    dim INTEGER NOT NULL,
    points BLOB NOT NULL,
    progress TEXT NOT NULL DEFAULT '{}',
    result TEXT,
    error TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    runner TEXT
);
CREATE INDEX IF NOT EXISTS ix_jobs_status ON jobs (status, created_at);
"""

#: ``handler(points, request, report) -> result``; ``report(progress_dict)`` updates progress.
Handler = Callable[[np.ndarray, dict[str, Any], Callable[[dict[str, Any]], None]],
                   dict[str, Any]]


class JobStore:
    """The jobs table: one SQLite connection shared by the server's threads (a lock guards it).

    Parameters
    ----------
    path : Path or None
        SQLite file (created with its directory); ``None`` keeps jobs in memory.
    """

    def __init__(self, path: Path | None) -> None:
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.Lock()
        self._conn = sqlite3.connect(":memory:" if path is None else str(path),
                                     check_same_thread=False, isolation_level=None,
                                     timeout=30.0)
        self._conn.row_factory = sqlite3.Row  # columns by name
        with self._lock:
            if path is not None:
                self._conn.execute("PRAGMA journal_mode = WAL")
            self._conn.executescript(_SCHEMA)
            cols = {r["name"] for r in self._conn.execute("PRAGMA table_info(jobs)")}
            if "runner" not in cols:  # a jobs file written before runners had ids
                self._conn.execute("ALTER TABLE jobs ADD COLUMN runner TEXT")

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    def create(self, kind: str, points: np.ndarray, request: dict[str, Any],
               runner: str | None = None) -> str:
        """Insert a queued job owned by ``runner``; returns its id (random, unguessable)."""
        a = np.ascontiguousarray(points, dtype="<f8")
        job_id = uuid.uuid4().hex
        now = time.time()
        with self._lock:
            self._conn.execute(
                "INSERT INTO jobs (id, kind, status, created_at, updated_at, request, n_points, "
                "dim, points, progress, runner) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?)",
                (job_id, kind, now, now, json.dumps(request), int(a.shape[0]), int(a.shape[1]),
                 zlib.compress(a.tobytes(), 1), json.dumps({"stage": "queued"}), runner))
        return job_id

    def get(self, job_id: str) -> dict[str, Any]:
        """Public view of a job (no points).

        Raises
        ------
        NotFound
        """
        with self._lock:
            row = self._conn.execute(
                "SELECT id, kind, status, created_at, updated_at, request, n_points, dim, "
                "progress, result, error, attempts FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None:
            raise NotFound(f"no job with id {job_id}")
        return {"job_id": row["id"], "kind": row["kind"], "status": row["status"],
                "created_at": row["created_at"], "updated_at": row["updated_at"],
                "request": json.loads(row["request"]), "n_points": row["n_points"],
                "dim": row["dim"], "progress": json.loads(row["progress"] or "{}"),
                "result": json.loads(row["result"]) if row["result"] else None,
                "error": json.loads(row["error"]) if row["error"] else None,
                "attempts": row["attempts"]}

    def points(self, job_id: str) -> np.ndarray:
        with self._lock:
            row = self._conn.execute("SELECT n_points, dim, points FROM jobs WHERE id = ?",
                                     (job_id,)).fetchone()
        if row is None:
            raise NotFound(f"no job with id {job_id}")
        if not row["points"]:
            raise NotFound(f"the points of job {job_id} are no longer kept (the job ended)")
        return (np.frombuffer(zlib.decompress(row["points"]), "<f8")
                .reshape(row["n_points"], row["dim"]).copy())

    def update(self, job_id: str, **fields: Any) -> None:
        """Set ``status``, ``progress``, ``result`` or ``error`` (JSON-encoded here)."""
        cols, vals = [], []
        for k, v in fields.items():
            if k not in ("status", "progress", "result", "error", "attempts"):
                raise ValueError(f"unknown job field {k!r}")
            cols.append(f"{k} = ?")
            vals.append(v if k in ("status", "attempts") else json.dumps(v))
        cols.append("updated_at = ?")
        vals.append(time.time())
        with self._lock:
            self._conn.execute(f"UPDATE jobs SET {', '.join(cols)} WHERE id = ?",
                               (*vals, job_id))

    def drop_points(self, job_id: str) -> None:
        """Forget a job's input points (the row and its result stay)."""
        with self._lock:
            self._conn.execute("UPDATE jobs SET points = x'' WHERE id = ?", (job_id,))

    def prune(self, older_than_s: float) -> int:
        """Delete the jobs that ended more than ``older_than_s`` seconds ago; returns how
        many."""
        with self._lock:
            cur = self._conn.execute("DELETE FROM jobs WHERE status IN ('done', 'failed') "
                                     "AND updated_at < ?", (time.time() - older_than_s,))
        return cur.rowcount

    def unfinished(self) -> list[tuple[str, str | None]]:
        """``(id, owning runner)`` of the jobs queued or running, oldest first."""
        with self._lock:
            rows = self._conn.execute("SELECT id, runner FROM jobs WHERE status IN "
                                      "('queued', 'running') ORDER BY created_at").fetchall()
        return [(r["id"], r["runner"]) for r in rows]

    def claim(self, job_id: str, old: str | None, new: str) -> bool:
        """Make ``new`` the owner of an unfinished job still owned by ``old`` (atomic)."""
        with self._lock:
            cur = self._conn.execute(
                "UPDATE jobs SET runner = ?, updated_at = ? WHERE id = ? AND runner IS ? "
                "AND status IN ('queued', 'running')", (new, time.time(), job_id, old))
        return cur.rowcount == 1

    @property
    def runners_dir(self) -> Path | None:
        """Directory of the runners' lock files (``None`` for an in-memory table)."""
        return None if self.path is None else self.path.with_name(self.path.name + ".runners")


class JobRunner:
    """Runs jobs on a small thread pool; every state change is written to the :class:`JobStore`.

    Parameters
    ----------
    store : JobStore
    handlers : dict
        Job kind -> :data:`Handler`.
    workers : int
        Threads (fits are single-threaded BLAS, so one per spare core).
    """

    def __init__(self, store: JobStore, handlers: dict[str, Handler], workers: int = 1,
                 retention_s: float = 24 * 3600.0) -> None:
        self.store = store
        self.retention_s = retention_s
        self.handlers = handlers
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="shapelib-job")
        self._futures: dict[str, Future[None]] = {}
        self._closed = False
        self.id = uuid.uuid4().hex
        self._lockfile: Any = None
        d = store.runners_dir
        if d is not None and fcntl is not None:
            d.mkdir(parents=True, exist_ok=True)
            self._lockfile = open(d / f"{self.id}.lock", "wb")  # held for the runner's life
            fcntl.flock(self._lockfile.fileno(), fcntl.LOCK_EX)

    def start(self) -> int:
        """Queue again the jobs whose runner is gone (a process that stopped or died);
        returns how many."""
        self.store.prune(self.retention_s)
        n = 0
        for job_id, owner in self.store.unfinished():
            if owner == self.id or not self._gone(owner):
                continue
            if not self.store.claim(job_id, owner, self.id):
                continue  # another process claimed it first
            self.store.update(job_id, status="queued", progress={"stage": "queued",
                                                                 "resumed": True})
            self._queue(job_id)
            n += 1
        return n

    def _gone(self, owner: str | None) -> bool:
        """Is runner ``owner`` no longer alive (its lock file free or absent)?"""
        d = self.store.runners_dir
        if owner is None or d is None or fcntl is None:
            return True
        path = d / f"{owner}.lock"
        try:
            fh = open(path, "rb")
        except FileNotFoundError:
            return True
        with fh:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False
            with contextlib.suppress(OSError):
                os.unlink(path)
            return True

    def submit(self, kind: str, points: np.ndarray, request: dict[str, Any]) -> str:
        """Create and queue a job; returns its id."""
        if kind not in self.handlers:
            raise ValueError(f"unknown job kind {kind!r}")
        self.store.prune(self.retention_s)
        job_id = self.store.create(kind, points, request, runner=self.id)
        self._queue(job_id)
        return job_id

    def wait(self, job_id: str, timeout: float | None = None) -> dict[str, Any]:
        """Block until a job this runner queued has finished; returns the job."""
        fut = self._futures.get(job_id)
        if fut is not None:
            fut.result(timeout=timeout)
        return self.store.get(job_id)

    def shutdown(self, wait: bool = False) -> None:
        """Stop taking work; running jobs finish (or are resumed by the next start)."""
        self._closed = True
        self._pool.shutdown(wait=wait, cancel_futures=True)
        if self._lockfile is not None:  # unfinished jobs become resumable by the next start
            lockfile, self._lockfile = self._lockfile, None
            with contextlib.suppress(OSError):
                os.unlink(lockfile.name)
            lockfile.close()

    def _queue(self, job_id: str) -> None:
        fut = self._pool.submit(self._run, job_id)
        self._futures[job_id] = fut
        fut.add_done_callback(lambda _f: self._futures.pop(job_id, None))

    def _run(self, job_id: str) -> None:
        if self._closed:
            return
        job = self.store.get(job_id)
        if job["status"] not in ("queued", "running"):
            return
        t0 = time.perf_counter()
        keep = {"resumed": True} if job["progress"].get("resumed") else {}
        self.store.update(job_id, status="running", attempts=job["attempts"] + 1,
                          progress={"stage": "starting", "elapsed_s": 0.0, **keep})

        def report(progress: dict[str, Any]) -> None:
            self.store.update(job_id, progress={**progress, **keep,
                                                "elapsed_s": time.perf_counter() - t0})

        try:
            points = self.store.points(job_id)
            result = self.handlers[job["kind"]](points, job["request"], report)
        except (ShapelibError, StoreError) as exc:
            self.store.drop_points(job_id)
            status = int(getattr(exc, "status", 400))
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.store.update(job_id, status="failed",
                              error={"code": type(exc).__name__, "message": msg,
                                     "status": status},
                              progress={"stage": "failed", **keep,
                                        "elapsed_s": time.perf_counter() - t0})
            return
        except Exception as exc:  # a job must end in a state, never vanish
            log.exception("job %s failed", job_id)
            self.store.drop_points(job_id)
            self.store.update(job_id, status="failed",
                              error={"code": "internal_error", "status": 500,
                                     "message": f"internal error ({type(exc).__name__})"},
                              progress={"stage": "failed",
                                        "elapsed_s": time.perf_counter() - t0})
            return
        self.store.update(job_id, status="done", result=result,
                          progress={**self.store.get(job_id)["progress"], "stage": "done",
                                    "elapsed_s": time.perf_counter() - t0})
        if job["kind"] != "fit":  # only a fit preview's points are needed later (save)
            self.store.drop_points(job_id)


__all__ = ["STATUSES", "Handler", "JobRunner", "JobStore"]
