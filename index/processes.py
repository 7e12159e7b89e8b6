"""Processes the package starts import the package, never the caller's main script.

``multiprocessing`` starts a ``spawn`` or ``forkserver`` child by sending it *preparation
data* (:func:`multiprocessing.spawn.get_preparation_data`): the parent's ``sys.path``,
``sys.argv``, working directory, and where its ``__main__`` came from
(``init_main_from_path`` for a script, ``init_main_from_name`` for ``python -m``).  The child
runs that main module again as ``__mp_main__`` (``spawn._fixup_main_from_path``) before it
unpickles its target, so that functions defined in the caller's script can be found.  A
script that ingests at its top level, without ``if __name__ == "__main__":``, thus ingests
again in every worker; multiprocessing refuses to start processes from there and the pool
breaks.

Every target this package sends to a child is importable from the package
(:func:`index.worker.prepare`, the pool's and Dask's worker loops), so its children do not
need the caller's main module.  :func:`package_context` gives a start-method context whose
processes are named :data:`PREFIX` ``...``; the preparation data of a process with such a
name (and of the Dask worker processes of a LocalCluster the package runs, see
:func:`package_processes`) has the two main-module keys removed, so the child imports only
what it unpickles.  Everything else is the standard start method (``sys.path`` included: a
core module next to the caller's script is still found); processes anyone else starts are
not touched.  This works from a script without the guard, ``python -c``, standard input and
notebooks alike.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from multiprocessing import context as _mp
from multiprocessing import get_all_start_methods, spawn
from multiprocessing.context import BaseContext
from typing import Any

#: Name prefix of the processes started from :func:`package_context`.
PREFIX = "shapelib-"
#: The preparation-data keys that make a child re-run the parent's ``__main__``.
MAIN_KEYS = ("init_main_from_path", "init_main_from_name")

_lock = threading.Lock()
_extra_names: Counter[str] = Counter()


def is_package_process(name: str) -> bool:
    """Whether the process called ``name`` is started without the caller's main module."""
    return name.startswith(PREFIX) or _extra_names[name] > 0


def _install() -> None:
    """Wrap :func:`multiprocessing.spawn.get_preparation_data` once (the forkserver and spawn
    starters look it up on the module each time they start a process)."""
    with _lock:
        current = spawn.get_preparation_data
        if getattr(current, "_shapelib", False):
            return

        def get_preparation_data(name: str) -> dict[str, Any]:
            data = current(name)
            if is_package_process(name):
                for key in MAIN_KEYS:
                    data.pop(key, None)
            return data

        get_preparation_data._shapelib = True  # type: ignore[attr-defined]
        spawn.get_preparation_data = get_preparation_data


@contextmanager
def package_processes(name: str) -> Iterator[None]:
    """While the block runs, processes called ``name`` (which this package starts through a
    library, e.g. Dask's ``"Dask Worker process (from Nanny)"``) start without the caller's
    main module too."""
    _install()
    with _lock:
        _extra_names[name] += 1
    try:
        yield
    finally:
        with _lock:
            _extra_names[name] -= 1


class _Named:
    """Mixin of a start method's process class: its name starts with :data:`PREFIX`."""

    name: str

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not self.name.startswith(PREFIX):
            self.name = f"{PREFIX}{self.name}"


class SpawnProcess(_Named, _mp.SpawnProcess):  # type: ignore[misc]
    """A ``spawn`` process that imports only the package."""


class SpawnContext(_mp.SpawnContext):  # type: ignore[misc]
    Process = SpawnProcess


_CONTEXTS: dict[str, type[BaseContext]] = {"spawn": SpawnContext}

if hasattr(_mp, "ForkServerProcess"):  # POSIX
    class ForkServerProcess(_Named, _mp.ForkServerProcess):  # type: ignore[misc,name-defined]
        """A ``forkserver`` process that imports only the package."""

    class ForkServerContext(_mp.ForkServerContext):  # type: ignore[misc,name-defined]
        Process = ForkServerProcess

    _CONTEXTS["forkserver"] = ForkServerContext


@cache
def package_context(method: str) -> BaseContext:
    """The ``multiprocessing`` context of ``method`` (``forkserver`` or ``spawn``) whose
    processes are named :data:`PREFIX` ``...`` and so start without the main module."""
    _install()
    return _CONTEXTS[method]()


def default_method() -> str:
    """``forkserver`` where the platform has it, else ``spawn``."""
    return "forkserver" if "forkserver" in get_all_start_methods() else "spawn"


__all__ = ["MAIN_KEYS", "PREFIX", "default_method", "is_package_process", "package_context",
           "package_processes"]
