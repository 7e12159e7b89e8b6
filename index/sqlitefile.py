"""How this process may open a SQLite file: read-only, immutable (no SQLAlchemy, so the read
path of the CLI stays light; :mod:`index.db` and :mod:`index.reads` both use it)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote


@dataclass(frozen=True)
class FileAccess:
    """How this process may open a SQLite file (see :func:`file_access`).

    Attributes
    ----------
    read_only : bool
        The file, or the folder its WAL side files live in, cannot be written.
    immutable : bool
        Read-only and no ``-wal`` file: no writer is active (a WAL writer keeps one), so
        SQLite reads the file as it is, without creating side files (it could not create
        them in a read-only folder, and side files it created next to a read-only database
        would be read-only too and break the writer that comes after a ``chmod``).
    """

    read_only: bool
    immutable: bool

    def uri(self, path: Path) -> str:
        """The ``file:`` URI that opens ``path`` read-only (``mode=ro``, ``immutable=1``)."""
        return f"file:{quote(str(path))}?mode=ro" + ("&immutable=1" if self.immutable else "")


def file_access(path: Path) -> FileAccess:
    """Can this process write the existing SQLite file ``path``?

    A WAL database is written through ``<file>-wal`` and ``<file>-shm`` next to it, so it is
    read-only when the file is, when a side file is there but read-only, and when one is
    missing and the folder cannot be written (a read-only mount, a folder without write
    permission).
    ``os.access`` asks the kernel, so permissions, read-only mounts and dropped capabilities
    all count.
    """
    sides = [path.with_name(path.name + s) for s in ("-wal", "-shm")]
    present = [p for p in sides if p.exists()]
    read_only = (not os.access(path, os.W_OK)
                 or any(not os.access(p, os.W_OK) for p in present)
                 or (len(present) < len(sides) and not os.access(path.parent, os.W_OK)))
    return FileAccess(read_only=read_only, immutable=read_only and not sides[0].exists())


__all__ = ["FileAccess", "file_access"]
