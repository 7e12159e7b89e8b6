"""Keep Python's cyclic garbage collector off the long-lived objects of the imports.

numba, scipy and trimesh leave ~150,000 container objects alive after import.  Each full
collection rescans all of them; measured here, such collections landed inside fits as pauses
of 20-180 ms (a 2D fit takes 3-5 ms), which is what the p99 of a fit benchmark saw.
``gc.freeze()`` moves every object alive at that moment into a permanent generation that
collections skip.  :func:`freeze_once` does it once, after the first fit (when the lazily
imported modules are in), following a full collection.  Objects alive at that moment are
never collected afterwards even if they become cyclic garbage, so set
``SHAPELIB_GC_FREEZE=0`` to opt out in a program where that matters.
"""

from __future__ import annotations

import gc
import os

_done = False


def freeze_once() -> bool:
    """Collect, then freeze the objects alive now; only the first call acts.  True if done."""
    global _done
    if _done or os.environ.get("SHAPELIB_GC_FREEZE", "1") == "0":
        return False
    _done = True
    gc.collect()
    gc.freeze()
    return True
