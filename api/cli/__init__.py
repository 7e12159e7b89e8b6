"""The ``shapelib`` command-line program.

A thin layer: every command calls the library and turns library errors (``ShapelibError``,
``StoreError``) into one clean line on stderr and a non-zero exit, never a traceback.  Commands
live in topic modules that register themselves on :data:`cli`.
"""

from __future__ import annotations

import click

# Topic modules register their commands on ``cli`` when imported.
from . import fit_cmds  # noqa: E402,F401  (registers fit, generate)
from .common import cli, main

try:  # the storage commands arrive with the index package
    from . import db_cmds  # noqa: F401
except ModuleNotFoundError as exc:  # pragma: no cover - only while index/ is absent
    if exc.name not in {"api.cli.db_cmds", "index"}:
        raise

__all__ = ["cli", "click", "main"]
