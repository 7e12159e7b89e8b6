"""Storage and search of shapelib fits: SQL (source of truth) plus FAISS indexes.

Use :class:`ShapeDB`::

    from index import ShapeDB
    with ShapeDB("shapelib.db") as db:
        db.ingest(["scans/"], label="molar", jobs=2)
        hits = db.query(path="query.ply", k=5)["results"]
"""

from __future__ import annotations

from .errors import BadRequest, Conflict, IndexCorrupt, NotFound, SchemaOutdated, StoreError
from .settings import StoreSettings, load_settings
from .store import ShapeDB, expand_paths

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
