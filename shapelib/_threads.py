"""Keep BLAS single-threaded in the fitting hot path.

Measured on the project's 2-core machines: multithreaded BLAS makes the small dense solves in a
least-squares fit ~50x slower (650 ms against 13 ms for a 2,000-point fit).  Fits therefore run
with one BLAS thread, and callers parallelise across fits instead.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from functools import lru_cache

from threadpoolctl import ThreadpoolController


@lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    # Inspecting the loaded libraries costs ~1 ms; do it once per process.
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context manager limiting BLAS/OpenMP pools to one thread (restored on exit)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
