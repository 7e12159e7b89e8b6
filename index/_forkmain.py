"""Imported by the ingest forkserver only (see :mod:`index.executors`): runs the parent's main
script there once, as ``__mp_main__``, so that the workers forked from it find it loaded.

Python 3.11's forkserver means to do this itself (its preload list starts with ``__main__``)
but looks for the script under a preparation key that is never set, so every worker re-ran
the parent's script and its imports (measured ~0.5 s of CPU per worker for the benchmark
script, ~0.6 s for the ``shapelib`` command).  The parent names the script in
``SHAPELIB_FORKSERVER_MAIN`` while it starts the forkserver.  Importing this module anywhere
else does nothing.
"""

from __future__ import annotations

import os
from multiprocessing import process, spawn

#: Environment variable holding the parent's main script while the forkserver starts.
ENV = "SHAPELIB_FORKSERVER_MAIN"


def _load_main() -> None:
    path = os.environ.pop(ENV, None)
    if not path:
        return
    current = process.current_process()
    current._inheriting = True  # type: ignore[attr-defined]  # as the forkserver does
    try:
        spawn.import_main_path(path)
    except BaseException:  # noqa: BLE001, S110 - never take the forkserver down; a worker
        pass  # then runs the script itself, as it did before
    finally:
        del current._inheriting  # type: ignore[attr-defined]


_load_main()
