"""Where ingest fits run: in process, in a local process pool, or on a Dask cluster.

Every executor only *prepares* inputs (load, hash, fit: :func:`index.worker.prepare`) and
hands the picklable :class:`~index.worker.Prepared` results back in input order; the
coordinating process writes them (one transaction per specimen), so workers never need write
access to the database.  At most ``4 x workers`` inputs are in flight (plus
:data:`LOCAL_AHEAD` prepared here), which bounds the memory of loaded point clouds waiting to
be written.

Executors
---------
``local`` (default)
    ``jobs == 1``: in process.  ``jobs > 1``: ``jobs`` fits at a time, this process and a
    ``ProcessPoolExecutor`` of ``jobs - 1`` workers.  The workers start from the standard
    ``forkserver`` (``spawn`` where there is none), so none inherits this process's threads,
    locks or database connections; the forkserver imports the worker's modules once
    (:data:`WORKER_PRELOAD`) and every worker forks from it with them loaded.  Workers import
    only the package, never the caller's main script (:mod:`index.processes`), so ``ingest``
    works alike from a script with or without ``if __name__ == "__main__":``, ``python -c``,
    standard input or a notebook.  Workers exit when this process is gone, even after
    ``kill -9``.  This process fits whatever the workers have not taken yet when it has
    nothing to write, from the first input on while the workers start, so the two cores stay
    busy without a third process.
``dask``
    A ``distributed`` cluster: the scheduler at ``scheduler`` (``tcp://host:8786``), or, when
    no address is given, a ``LocalCluster`` of ``max(jobs, 2)`` single-threaded worker
    processes bound to 127.0.0.1 with no dashboard (nothing listens beyond loopback), closed
    when the ingest ends; its worker processes start without the caller's main script too.  Remote
    workers must be able to import ``index`` and the core module; they read the database
    (when they can reach it) only to skip fits already stored.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from multiprocessing.context import BaseContext
from typing import Any

from sqlalchemy import Engine

from .errors import BadRequest, StoreError
from .processes import default_method, package_context, package_processes
from .worker import FileTask, Prepared, init_pool_worker, init_worker, prepare

EXECUTORS = ("local", "dask")
#: Workers of the LocalCluster started by ``executor="dask"`` without a scheduler address.
DASK_LOCAL_WORKERS = 2
#: Name of the worker processes a ``distributed`` Nanny starts (they import only the package
#: while the LocalCluster of an ingest runs, :func:`index.processes.package_processes`).
DASK_WORKER_PROCESS = "Dask Worker process (from Nanny)"
#: Seconds to wait for a Dask scheduler to answer.
DASK_CONNECT_TIMEOUT_S = 20

#: No dashboard; the scheduler's small HTTP server (health, metrics) on a free loopback port
#: instead of 8787 (``dashboard_address=None`` alone still binds 127.0.0.1:8787).
SCHEDULER_KWARGS: dict[str, Any] = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}

#: Modules the forkserver imports before it forks any worker, so that workers start with the
#: store's worker side and the core loaded (~1.2-2.5 s of CPU each otherwise).  The forkserver
#: skips modules that cannot be imported.
WORKER_PRELOAD = ("index.worker",)
#: Modules a core imports on first use, preloaded too when it is the core.
CORE_PRELOAD = {"shapelib": ("shapelib.fit", "shapelib.io", "shapelib.signature",
                             "shapelib.canonical", "trimesh", "index.forkserver_warmup")}
#: Prepared inputs this process may hold while it waits for an earlier one from a worker.
LOCAL_AHEAD = 16

Stream = Iterator[tuple[Prepared, str]]


def check_executor(executor: str, scheduler: str | None) -> None:
    """Validate the executor arguments before any work."""
    if executor not in EXECUTORS:
        raise BadRequest(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise BadRequest("scheduler is only used with executor='dask'")


def prepared(tasks: list[FileTask], names: list[str], *, engine: Engine, jobs: int,
             executor: str = "local", scheduler: str | None = None) -> Stream:
    """Prepared inputs with their names, in input order."""
    check_executor(executor, scheduler)
    if executor == "dask":
        yield from _dask(tasks, names, jobs=jobs, scheduler=scheduler)
    elif jobs == 1 or len(tasks) <= 1:
        for t, n in zip(tasks, names, strict=True):
            yield prepare(t, engine), n
    else:
        yield from _pool(tasks, names, jobs=jobs, engine=engine)


def _context(core: str) -> BaseContext:
    """The start method of the local pool: ``forkserver`` with the worker's modules preloaded
    where the platform has it, else ``spawn``; processes that import only the package
    (:func:`index.processes.package_context`).  The preload list counts only when the
    forkserver first starts in this process."""
    ctx = package_context(default_method())
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload([*WORKER_PRELOAD, core, *CORE_PRELOAD.get(core, ())])
    return ctx


def worker_context(core: str) -> BaseContext:
    """The multiprocessing context worker processes start from (see :func:`_context`)."""
    return _context(core)


def _ready(_: int) -> int:
    return os.getpid()


def _pool(tasks: list[FileTask], names: list[str], *, jobs: int, engine: Engine) -> Stream:
    """``jobs - 1`` worker processes plus this one; results in input order."""
    n_workers = jobs - 1
    ctx = _context(tasks[0].core)
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx,
                             initializer=init_pool_worker) as pool:
        # Starting a worker blocks until the forkserver has imported the preloaded modules;
        # do it on a thread so that this one fits meanwhile.
        started = threading.Event()
        failed: list[Exception] = []

        def start() -> None:
            try:
                for f in [pool.submit(_ready, i) for i in range(n_workers)]:
                    f.result()
            except Exception as exc:  # re-raised by the coordinator
                failed.append(exc)
            finally:
                started.set()

        starter = threading.Thread(target=start, name="shapelib-pool-start", daemon=True)
        starter.start()
        try:
            yield from _shared(tasks, names, submit=lambda t: pool.submit(prepare, t),
                               local=lambda t: prepare(t, engine), started=started,
                               failed=failed, window=4 * n_workers)
        except BrokenProcessPool as exc:
            raise StoreError("an ingest worker process exited unexpectedly (killed or out of "
                             "memory)") from exc
        finally:
            starter.join()


def _shared(tasks: list[FileTask], names: list[str], *,
            submit: Callable[[FileTask], Future[Prepared]],
            local: Callable[[FileTask], Prepared], started: threading.Event,
            failed: list[BaseException], window: int) -> Stream:
    """Yield ``(prepared, name)`` in input order; inputs are taken from the front by the
    workers (``submit``, at most ``window`` in flight once ``started``) and by this process
    (``local``) whenever the next result is not ready and it holds fewer than
    :data:`LOCAL_AHEAD` prepared inputs."""
    n = len(tasks)
    claim = out = 0  # next input nobody has taken; next input to yield
    futures: dict[int, Future[Prepared]] = {}
    ahead: dict[int, Prepared] = {}
    while out < n:
        if started.is_set():
            if failed:
                raise failed[0]
            while claim < n and len(futures) < window:
                futures[claim] = submit(tasks[claim])
                claim += 1
        if out in ahead:
            prep = ahead.pop(out)
        elif out in futures and (futures[out].done() or claim == n
                                 or len(ahead) >= LOCAL_AHEAD):
            prep = futures.pop(out).result()
        else:  # ``out`` is not taken yet (claim == out), or work ahead while it is fitted
            ahead[claim] = local(tasks[claim])
            claim += 1
            continue
        yield prep, names[out]
        out += 1


def _windowed(submit: Callable[[FileTask], Any], result: Callable[[Any, FileTask], Prepared],
              tasks: list[FileTask], names: list[str], *, window: int) -> Stream:
    """Keep ``window`` tasks in flight; yield ``result(future, task)`` in input order."""
    pending: list[tuple[Any, str, FileTask]] = []
    it = iter(zip(tasks, names, strict=True))
    for t, n in it:
        pending.append((submit(t), n, t))
        if len(pending) >= window:
            break
    while pending:
        fut, n, t = pending.pop(0)
        yield result(fut, t), n
        nxt = next(it, None)
        if nxt is not None:
            pending.append((submit(nxt[0]), nxt[1], nxt[0]))


def _dask(tasks: list[FileTask], names: list[str], *, jobs: int,
          scheduler: str | None) -> Stream:
    try:
        from distributed import Client, LocalCluster
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise BadRequest("executor 'dask' needs dask[distributed]: "
                         "pip install 'shapelib[dask]'") from None
    if not tasks:
        return
    with ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S))
            except (OSError, TimeoutError, ValueError) as exc:
                raise BadRequest(f"cannot connect to the Dask scheduler at {scheduler}: "
                                 f"{exc}") from None
        else:
            stack.enter_context(package_processes(DASK_WORKER_PROCESS))
            cluster = stack.enter_context(LocalCluster(
                n_workers=max(jobs, DASK_LOCAL_WORKERS), threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                scheduler_kwargs=SCHEDULER_KWARGS))
            client = stack.enter_context(Client(cluster))
        client.run(init_worker)
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))

        def submit(t: FileTask) -> Any:
            return client.submit(prepare, t, pure=False)

        def result(fut: Any, t: FileTask) -> Prepared:
            try:
                return fut.result()
            except (KilledWorker, FutureCancelledError, OSError) as exc:
                # a worker died on this input (or the cluster went away): report, go on
                return Prepared(task=t, error=f"dask worker failed: {type(exc).__name__}: "
                                              f"{str(exc).splitlines()[0] if str(exc) else ''}")

        yield from _windowed(submit, result, tasks, names, window=4 * n_workers)
