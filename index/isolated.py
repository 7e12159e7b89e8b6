"""One fit in a child process, stopped at a time limit: :class:`IsolatedFits`.

The server fits uploads here rather than in its own threads, for three reasons: a fit that
runs past its limit can be stopped (a thread cannot be), fits on several cores run in
parallel (threads share one interpreter lock), and a fit that exhausts memory takes down a
child, not the server.  Children start from the ``forkserver`` of :mod:`index.executors`
(preloaded with the worker's modules, so a start costs milliseconds, not an import; they
import only the package, never the main script of the process serving, see
:mod:`index.processes`), run
:func:`index.worker.prepare` with one BLAS thread, send the picklable
:class:`~index.worker.Prepared` back through a pipe and exit; they exit too when the
parent dies (``kill -9``), through the pool workers' parent watcher.
"""

from __future__ import annotations

import os
import threading
from multiprocessing.connection import Connection
from typing import Any

from .errors import FitTimeLimit, ShuttingDown, StoreError
from .executors import worker_context
from .worker import FileTask, Prepared, init_pool_worker, prepare

#: Seconds a killed child gets to exit before it is reaped regardless.
_REAP_S = 5.0
#: Niceness added to a fit child: fits are throughput work, and on a machine with as many
#: fits as cores the server's own requests (searches) must not wait for a time slice.
FIT_NICE = 10


def _child(conn: Connection, task: FileTask) -> None:
    """Entry point of a child: fit, send the result, exit."""
    os.nice(FIT_NICE)
    init_pool_worker()
    try:
        conn.send(prepare(task))
    finally:
        conn.close()


class IsolatedFits:
    """Run :func:`~index.worker.prepare` in child processes, at most ``slots`` at a time.

    Parameters
    ----------
    slots : int
        Children alive at once (further fits wait for a slot; the wait is not counted in the
        time limit).
    timeout_s : float
        Longest a fit may run, in seconds; a child still running then is killed and
        :class:`~index.errors.FitTimeLimit` raised.
    """

    def __init__(self, *, slots: int, timeout_s: float) -> None:
        if slots < 1 or not timeout_s > 0:
            raise ValueError(f"slots must be >= 1 and timeout_s > 0, got {slots}, {timeout_s}")
        self.timeout_s = float(timeout_s)
        self._slots = threading.BoundedSemaphore(slots)
        self._live: set[Any] = set()
        self._lock = threading.Lock()
        self._closed = False

    def prepare(self, task: FileTask) -> Prepared:
        """Fit ``task`` in a child; the child's own errors come back in ``Prepared.error``.

        Raises
        ------
        FitTimeLimit
            The fit ran longer than ``timeout_s`` (the child is killed).
        ShuttingDown
            :meth:`close` ran (the child was killed).
        StoreError
            The child died without an answer (killed, out of memory).
        """
        with self._slots:
            if self._closed:
                raise ShuttingDown("the server is shutting down; no new fits")
            ctx: Any = worker_context(task.core)  # Process and Pipe of its start method
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(send, task), name="shapelib-fit",
                               daemon=True)
            with self._lock:
                self._live.add(proc)
            try:
                proc.start()
                send.close()
                if self._closed:  # close() ran while the child was starting
                    raise ShuttingDown("the server is shutting down; no new fits")
                if not recv.poll(self.timeout_s):  # True on an answer or on the child's exit
                    raise FitTimeLimit(
                        f"the fit ran past the time limit of {self.timeout_s:g} s and was "
                        "stopped; nothing was stored (ask for fewer evaluations, generations "
                        "or control points)")
                try:
                    return recv.recv()
                except (EOFError, OSError):
                    if self._closed:
                        raise ShuttingDown("the server is shutting down; the fit was stopped "
                                           "and nothing was stored") from None
                    raise StoreError(f"the fit process exited without an answer (exit code "
                                     f"{proc.exitcode}; killed or out of memory)") from None
            finally:
                recv.close()
                if proc.is_alive():
                    proc.kill()
                proc.join(_REAP_S)
                with self._lock:
                    self._live.discard(proc)

    def close(self) -> None:
        """Refuse new fits and kill the running children (their callers get an error)."""
        self._closed = True
        with self._lock:
            live = list(self._live)
        for proc in live:
            if proc.pid is not None and proc.is_alive():  # started; the others see _closed
                proc.kill()


__all__ = ["IsolatedFits"]
