"""Storage and search of shapelib fits: SQL (source of truth) plus FAISS indexes.

Use :class:`ShapeDB`::

    from index import ShapeDB
    with ShapeDB("shapelib.db") as db:
        db.ingest(["scans/"], label="molar", jobs=2)
        hits = db.query(path="query.ply", k=5)["results"]
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import BadRequest, Conflict, IndexCorrupt, NotFound, SchemaOutdated, StoreError

if TYPE_CHECKING:
    from .settings import StoreSettings, load_settings
    from .store import ShapeDB, expand_paths


def __getattr__(name: str) -> Any:
    """PEP 562: the store (SQLAlchemy, FAISS, every service module) and the settings
    (SQLAlchemy's URL parser) are imported on first use, so that ingest worker processes,
    which only need :mod:`index.worker`, and the CLI's ``--version`` start lighter."""
    if name in ("ShapeDB", "expand_paths"):
        from . import store

        return getattr(store, name)
    if name in ("StoreSettings", "load_settings"):
        from . import settings

        return getattr(settings, name)
    raise AttributeError(f"module 'index' has no attribute {name!r}")


__all__ = [
    "BadRequest",
    "Conflict",
    "IndexCorrupt",
    "NotFound",
    "SchemaOutdated",
    "ShapeDB",
    "StoreError",
    "StoreSettings",
    "expand_paths",
    "load_settings",
]
