"""The ``shapelib`` command-line program.

A thin layer: every command calls the library and turns library errors (``ShapelibError``,
``StoreError``) into one clean line on stderr and a non-zero exit, never a traceback.  Commands
live in topic modules that register themselves on :data:`cli` when imported.
"""

from __future__ import annotations

import click

from . import bench_cmds, catalog_cmds, db_cmds, fit_cmds, serve_cmds  # noqa: F401  (register commands)
from .common import cli, main

__all__ = ["cli", "click", "main"]
