"""numba decorators shared by the kernel modules (plain functions when numba is missing)."""

from __future__ import annotations

import hashlib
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

_HERE = os.path.dirname(os.path.abspath(__file__))
#: Stamp of the kernel sources whose machine code the in-tree numba cache holds.
_STAMP = "shapelib-kernels.sha256"


def sources_digest() -> str:
    """SHA-256 of every kernel module's source and of :mod:`shapelib.defaults` (whose
    constants the kernels compile in)."""
    h = hashlib.sha256()
    names = sorted(f for f in os.listdir(_HERE) if f.endswith(".py"))
    for path in [os.path.join(_HERE, f) for f in names] + [
            os.path.join(os.path.dirname(_HERE), "defaults.py")]:
        h.update(os.path.basename(path).encode())
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


def drop_stale_cache(cache_dir: str | None = None) -> bool:
    """Delete the kernels' cached machine code when any kernel source changed since it was
    written; True if it did.

    numba checks a cached function against its own file only: an entry point keeps the
    machine code of helpers it inlined from other modules after those change (a merge or a
    checkout that edits ``contour.py`` but not ``extended.py`` left ``ext_residuals_jacobian``
    running the old foot search, next to a numpy reference running the new one).  One digest
    over all kernel sources closes that gap.  Best effort: an unwritable cache is left alone.
    """
    cache_dir = cache_dir or os.path.join(_HERE, "__pycache__")
    stamp = os.path.join(cache_dir, _STAMP)
    digest = sources_digest()
    try:
        with open(stamp) as fh:
            if fh.read().strip() == digest:
                return False
    except OSError:
        pass
    try:
        os.makedirs(cache_dir, exist_ok=True)
        names = os.listdir(cache_dir)
    except OSError:
        return False
    dropped = False
    for f in names:
        if f.endswith((".nbi", ".nbc")):
            try:
                os.remove(os.path.join(cache_dir, f))
                dropped = True
            except OSError:
                pass
    try:
        with open(stamp, "w") as fh:
            fh.write(digest + "\n")
    except OSError:
        pass
    return dropped


if HAVE_NUMBA:
    drop_stale_cache()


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


def jit_fma(f):  # type: ignore[no-untyped-def]
    """:func:`jit` allowing fused multiply-add (``contract``) and nothing else.

    For the plain EOFs' point loops (:mod:`.eof_columns`), whose cost is the Horner
    polynomials of :mod:`.vecmath`: one FMA per term instead of a multiply and an add
    (measured 17% off a 2,048-point evaluation).  Each fused operation rounds once instead
    of twice, so values move by an ulp or so; no reassociation, so a reduction's order is
    the source's.
    """
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})(f)


def inline(f):  # type: ignore[no-untyped-def]
    """A helper inlined into its callers (so their point loops stay vectorisable)."""
    if not HAVE_NUMBA:
        return f
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(f)
