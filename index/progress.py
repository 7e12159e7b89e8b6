"""Progress of the long calls (:meth:`~index.ShapeDB.ingest`, ``reindex``, ``rerun``).

Each takes ``progress=``:

``None`` (default)
    A progress bar on standard error when it is an interactive terminal, else nothing
    (scripts writing to files, CI, servers and notebooks stay quiet).
``True``
    The bar wherever standard error goes (rich renders it in a notebook too; in a file the
    final state is written once at the end).
``False``
    Nothing.
a callable
    Called as ``progress(done, total, item)`` after each item, in order: ``done`` runs
    1..``total``, ``item`` is the call's per-item report (an ingest item, a rerun report, a
    reindex row).  It runs in the calling process and thread.

The bar is itself such a callable (:class:`Bar`); the CLI shows the same bar next to its
per-item lines.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from .errors import BadRequest

#: ``progress(done, total, item)``.
ProgressFn = Callable[[int, int, dict[str, Any]], None]
#: What a long call's ``progress=`` accepts.
ProgressArg = ProgressFn | bool | None


def _item_name(item: dict[str, Any]) -> str:
    for key in ("name", "space", "fit_id"):
        if item.get(key) is not None:
            return str(item[key])
    return ""


class Bar:
    """A rich progress bar on standard error, used as ``progress(done, total, item)``.

    Started on the first call, stopped by :meth:`close` (or at the end of a ``with``
    block); transient on a terminal.  While it runs on a terminal, lines printed to standard
    output appear above it when standard output is that terminal too.

    Parameters
    ----------
    description : str
        The bar's title, e.g. ``"ingest"``; the name of the last item follows it.
    """

    def __init__(self, description: str) -> None:
        self.description = description
        self._progress: Any = None
        self._task: Any = None

    def __call__(self, done: int, total: int, item: dict[str, Any]) -> None:
        if self._progress is None:
            from rich.console import Console
            from rich.progress import Progress

            console = Console(stderr=True)
            self._progress = Progress(console=console, transient=console.is_terminal,
                                      redirect_stdout=sys.stdout.isatty())
            self._task = self._progress.add_task(self.description, total=total)
            self._progress.start()
        self._progress.update(self._task, completed=done, total=total,
                              description=f"{self.description} {_item_name(item)}".rstrip())

    def close(self) -> None:
        """Stop the bar (nothing when it never started)."""
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def __enter__(self) -> Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def resolve(progress: ProgressArg, description: str) -> ProgressFn | None:
    """The callable ``progress=`` stands for (see the module doc), or ``None``.

    Raises
    ------
    BadRequest
        ``progress`` is none of None, True, False or a callable.
    """
    if progress is None:
        return Bar(description) if sys.stderr.isatty() else None
    if progress is True:
        return Bar(description)
    if progress is False:
        return None
    if not callable(progress):
        raise BadRequest("progress must be None, True, False or a callable(done, total, "
                         f"item), got {type(progress).__name__}")
    return progress


@contextmanager
def reporting(fn: ProgressFn | None, total: int) -> Iterator[Callable[[dict[str, Any]], None]]:
    """``step(item)`` for a loop of ``total`` items: calls ``fn(done, total, item)``; a bar
    is closed when the block ends, however it ends."""
    done = 0

    def step(item: dict[str, Any]) -> None:
        nonlocal done
        done += 1
        if fn is not None:
            fn(done, total, item)

    try:
        yield step
    finally:
        if isinstance(fn, Bar):
            fn.close()


__all__ = ["Bar", "ProgressArg", "ProgressFn", "reporting", "resolve"]
