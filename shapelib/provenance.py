"""Where a fit was computed: library versions, the source revision, platform and kernels."""

from __future__ import annotations

import platform
import subprocess
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, _kernels


def versions() -> dict[str, str]:
    """Versions of shapelib and the numerical libraries a fit depends on."""
    import scipy
    import trimesh

    out = {"shapelib": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
           "trimesh": trimesh.__version__, "python": platform.python_version()}
    if _kernels.HAVE_NUMBA:
        import numba

        out["numba"] = numba.__version__
    return out


@cache
def git_revision() -> str | None:
    """``<commit>`` (``<commit>-dirty`` with uncommitted changes to tracked files) of the
    checkout shapelib is imported from; ``None`` when it is not a git checkout (a wheel).

    Asked once per process (two short ``git`` calls).
    """
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():  # a directory, or a file in a worktree
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no", "--", "shapelib"],
                               capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}-dirty" if dirty.strip() else head or None


def provenance() -> dict[str, Any]:
    """Versions (:func:`versions`), ``git_revision``, ``platform``, ``machine`` and the
    ``kernels`` in use (``"numba"`` or ``"numpy"``) of a fit computed now."""
    return {**versions(), "git_revision": git_revision(), "platform": platform.platform(),
            "machine": platform.machine(), "kernels": _kernels.state()}


__all__ = ["git_revision", "provenance", "versions"]
