"""numba decorators shared by the kernel modules (plain functions when numba is missing)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

from ..defaults import TOL

try:  # numba is a core dependency; the numpy path covers platforms without wheels
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False

TINY = TOL.tiny


#: Kernels chosen for the current call (:func:`use`); ``None``: ``SHAPELIB_KERNELS`` decides.
_CHOICE: ContextVar[str | None] = ContextVar("shapelib_kernels", default=None)
KERNELS = ("numba", "numpy")


def enabled() -> bool:
    """True when the compiled kernels are in use (numba present, not switched off)."""
    choice = _CHOICE.get()
    if choice is None:
        choice = os.environ.get("SHAPELIB_KERNELS", "numba").lower()
    return HAVE_NUMBA and choice != "numpy"


def state() -> str:
    """``"numba"`` when the compiled kernels are in use, else ``"numpy"``."""
    return "numba" if enabled() else "numpy"


@contextmanager
def use(kernels: str | None) -> Iterator[None]:
    """Run the block with ``kernels`` (``"numba"`` or ``"numpy"``; ``None``: unchanged).

    A context variable, so other threads' fits keep their own choice.
    """
    if kernels is None:
        yield
        return
    token = _CHOICE.set(kernels)
    try:
        yield
    finally:
        _CHOICE.reset(token)


def jit(f):  # type: ignore[no-untyped-def]
    """A compiled entry point or helper (cached machine code, no GIL)."""
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy")(f)


def jit_fast(f):  # type: ignore[no-untyped-def]
    """:func:`jit` allowing reassociation (for reductions LLVM should vectorise)."""
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy",
                      fastmath={"reassoc", "contract", "nsz"})(f)


def inline(f):  # type: ignore[no-untyped-def]
    """A helper inlined into its callers (so their point loops stay vectorisable)."""
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(f)
