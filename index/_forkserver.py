"""Imported by the ingest forkserver only (see :mod:`index.executors`): gets it ready so that
every worker forked from it starts warm.  Importing this module anywhere else does nothing.

Two things, each named by an environment variable the parent sets while it starts the
forkserver:

``SHAPELIB_FORKSERVER_MAIN``
    The parent's main script, run here once as ``__mp_main__``.  Python 3.11's forkserver
    means to do this itself (its preload list starts with ``__main__``) but looks for the
    script under a preparation key that is never set, so every worker re-ran the parent's
    script and its imports (measured ~0.5 s of CPU per worker for the benchmark script,
    ~0.6 s for the ``shapelib`` command).
``SHAPELIB_FORKSERVER_CORE``
    The core module, which fits one small synthetic cloud here: whatever the core loads on
    its first fit (shapelib: the compiled kernels from numba's cache, ~0.4 s of CPU, and its
    one-off garbage-collector freeze) is then in every worker from the start.

Failures are ignored: a worker then does the same work itself, as it did before.
"""

from __future__ import annotations

import os
from importlib import import_module
from multiprocessing import process, spawn

import numpy as np

MAIN_ENV = "SHAPELIB_FORKSERVER_MAIN"
CORE_ENV = "SHAPELIB_FORKSERVER_CORE"


def _load_main(path: str) -> None:
    current = process.current_process()
    current._inheriting = True  # type: ignore[attr-defined]  # as the forkserver does
    try:
        spawn.import_main_path(path)
    finally:
        del current._inheriting  # type: ignore[attr-defined]


def _warm_core(name: str) -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    import_module(name).fit(d * np.array([1.0, 0.7, 0.5]), seed=0)


def _prepare() -> None:
    for env, step in ((CORE_ENV, _warm_core), (MAIN_ENV, _load_main)):
        value = os.environ.pop(env, None)
        if value:
            try:
                step(value)
            except BaseException:  # noqa: BLE001, S110 - never take the forkserver down
                pass


_prepare()
