"""Fits in worker processes, each stopped at a time limit: :class:`IsolatedFits`.

The server fits here rather than in its own threads, for three reasons: a fit that runs past
its limit can be stopped (a thread cannot be), fits on several cores run in parallel (threads
share one interpreter lock), and a fit that exhausts memory takes down a worker, not the
server.

Workers are persistent: at most ``slots`` of them, started on first use from the
``forkserver`` of :mod:`index.executors` (preloaded with the worker's modules), each at
niceness :data:`FIT_NICE` with one BLAS thread.  A worker takes one call at a time through
its pipe and answers with the result (or the error), after any progress reports.  A process
per fit cost ~0.1 s of CPU per upload on top of the fit (the fork, copy-on-write faults of
the forkserver's heap, library probes, lazy imports: about as much as the fit of a
2,000-point scan), so a worker now serves up to :data:`MAX_CALLS` calls and is then
replaced (bounding what a long-lived heap can accumulate).  A worker whose call runs past the
time limit, or that dies (out of memory), is killed and replaced on the next call; workers
exit when the parent dies (``kill -9``), through the pool workers' parent watcher.  They
import only the package, never the main script of the process serving (see
:mod:`index.processes`).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, TypeVar

from .errors import FitTimeLimit, ShuttingDown, StoreError
from .executors import worker_context
from .worker import FileTask, Prepared, init_pool_worker, prepare

T = TypeVar("T")

#: Seconds a killed worker gets to exit before it is reaped regardless.
_REAP_S = 5.0
#: Niceness added to a fit worker: fits are throughput work, and on a machine with as many
#: fits as cores the server's own requests (searches) must not wait for a time slice.
FIT_NICE = 10
#: Calls a worker serves before it is replaced by a fresh one.
MAX_CALLS = 200


def _serve(conn: Connection) -> None:
    """Main loop of a worker: for each ``(fn, args, reports)`` received, run
    ``fn(*args)`` (with ``report=`` a sender of ``(None, payload)`` progress messages when
    ``reports``) and send ``(True, result)`` or ``(False, error)``; exit when the pipe
    closes."""
    os.nice(FIT_NICE)
    init_pool_worker()
    while True:
        try:
            fn, args, reports = conn.recv()
        except (EOFError, OSError):
            return
        kw: dict[str, Any] = {"report": lambda d: conn.send((None, d))} if reports else {}
        try:
            out: tuple[bool | None, Any] = (True, fn(*args, **kw))
        except Exception as exc:  # sent back and raised in the parent
            out = (False, exc)
        try:
            conn.send(out)
        except Exception as exc:  # an unpicklable result or error
            conn.send((False, StoreError(f"{type(exc).__name__}: {exc}")))


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    core: str
    calls: int = 0


class IsolatedFits:
    """Run fits in persistent worker processes, at most ``slots`` at a time.

    Parameters
    ----------
    slots : int
        Workers (and so calls running at once; further calls wait for a worker, and the wait
        is not counted in the time limit).
    timeout_s : float
        Longest a call may run, in seconds; a worker still running then is killed and
        :class:`~index.errors.FitTimeLimit` raised.
    """

    def __init__(self, *, slots: int, timeout_s: float) -> None:
        if slots < 1 or not timeout_s > 0:
            raise ValueError(f"slots must be >= 1 and timeout_s > 0, got {slots}, {timeout_s}")
        self.timeout_s = float(timeout_s)
        self._slots = threading.BoundedSemaphore(slots)
        self._idle: list[_Worker] = []
        #: Processes of the workers running a call now.
        self._live: set[Any] = set()
        self._lock = threading.Lock()
        self._closed = False

    def prepare(self, task: FileTask) -> Prepared:
        """Fit ``task`` in a worker; the fit's own errors come back in ``Prepared.error``.

        Raises
        ------
        FitTimeLimit, ShuttingDown, StoreError
            As :meth:`run`.
        """
        out: Prepared = self.run(prepare, task, core=task.core)
        return out

    def run(self, fn: Callable[..., T], *args: Any, core: str,
            report: Callable[[Any], None] | None = None) -> T:
        """``fn(*args)`` in a worker (``fn`` and ``args`` picklable; ``core`` is the module
        the forkserver preloads); an exception of ``fn`` is raised here.  With ``report``,
        ``fn`` is called with ``report=`` too, and what it reports (picklable) reaches
        ``report`` here, in this thread, as it comes.

        Raises
        ------
        FitTimeLimit
            The call ran longer than ``timeout_s`` (the worker is killed).
        ShuttingDown
            :meth:`close` ran (the worker was killed).
        StoreError
            The worker died without an answer (killed, out of memory).
        """
        with self._slots:
            if self._closed:
                raise ShuttingDown("the server is shutting down; no new fits")
            w = self._take(core)
            keep = False
            try:
                w.conn.send((fn, args, report is not None))
                w.calls += 1
                ok, value = self._answer(w, report)
                keep = w.calls < MAX_CALLS and not self._closed  # it answered: healthy
            finally:
                with self._lock:
                    self._live.discard(w.proc)
                    if keep:
                        self._idle.append(w)
                if not keep:
                    self._stop(w)
        if not ok:
            raise value
        return value  # type: ignore[no-any-return]

    def _take(self, core: str) -> _Worker:
        """An idle worker of ``core``, or a new one (marked busy)."""
        stale = []
        try:
            with self._lock:
                while self._idle:
                    w = self._idle.pop()
                    if w.core == core and w.proc.is_alive():
                        self._live.add(w.proc)
                        return w
                    stale.append(w)  # another core's, or dead: replaced
        finally:
            for old in stale:  # reaped outside the lock
                self._stop(old)
        ctx: Any = worker_context(core)  # Process and Pipe of its start method
        here, there = ctx.Pipe(duplex=True)
        proc = ctx.Process(target=_serve, args=(there,), name="shapelib-fit", daemon=True)
        w = _Worker(proc=proc, conn=here, core=core)
        with self._lock:
            self._live.add(proc)
        try:
            proc.start()
        except BaseException:
            with self._lock:
                self._live.discard(proc)
            raise
        finally:
            there.close()
        if self._closed:  # close() ran while the worker was starting
            with self._lock:
                self._live.discard(proc)
            self._stop(w)
            raise ShuttingDown("the server is shutting down; no new fits")
        return w

    def _answer(self, w: _Worker, report: Callable[[Any], None] | None) -> tuple[bool, Any]:
        """``(True, result)`` or ``(False, the call's exception)``; raises when there is no
        answer (time limit, shutdown, a dead worker)."""
        deadline = time.monotonic() + self.timeout_s
        while True:  # progress messages until the answer
            # True on a message or on the worker's exit
            if not w.conn.poll(max(0.0, deadline - time.monotonic())):
                raise FitTimeLimit(
                    f"the fit ran past the time limit of {self.timeout_s:g} s and was "
                    "stopped; nothing was stored (ask for fewer evaluations, generations "
                    "or control points)")
            try:
                ok, value = w.conn.recv()
            except (EOFError, OSError):
                if self._closed:
                    raise ShuttingDown("the server is shutting down; the fit was stopped "
                                       "and nothing was stored") from None
                w.proc.join(_REAP_S)
                raise StoreError(f"the fit process exited without an answer (exit code "
                                 f"{w.proc.exitcode}; killed or out of memory)") from None
            if ok is None:
                if report is not None:
                    report(value)
                continue
            return bool(ok), value

    @staticmethod
    def _stop(w: _Worker) -> None:
        w.conn.close()
        if w.proc.pid is not None:
            if w.proc.is_alive():
                w.proc.kill()
            w.proc.join(_REAP_S)

    def close(self) -> None:
        """Refuse new fits and kill every worker (callers of running fits get an error)."""
        self._closed = True
        with self._lock:
            busy, idle = list(self._live), list(self._idle)
            self._idle.clear()
        for proc in busy:
            if proc.pid is not None and proc.is_alive():  # started; the others see _closed
                proc.kill()
        for w in idle:
            self._stop(w)


__all__ = ["IsolatedFits", "MAX_CALLS"]
