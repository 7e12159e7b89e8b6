"""Exceptions of the storage layer.

Every error :mod:`index` raises on a bad request is a :class:`StoreError`.  ``status`` is the
HTTP status the API layer should answer with; the CLI prints the message as one line.  Each
class's docstring says what it means.
"""

from __future__ import annotations


class StoreError(Exception):
    """Base class of every error raised by :mod:`index`."""

    status: int = 500


class BadRequest(StoreError, ValueError):
    """The request is malformed (bad argument, unreadable file, invalid import line...)."""

    status = 400


class NotFound(StoreError, LookupError):
    """No specimen, fit or signature space with that id or name."""

    status = 404


class Conflict(StoreError):
    """The request contradicts stored data (e.g. a specimen name with another label)."""

    status = 409


class SchemaOutdated(StoreError):
    """The database schema is older than this shapelib; run ``shapelib db upgrade``."""

    status = 409


class IndexCorrupt(StoreError):
    """A vector index file does not match its sidecar or cannot be read (it is rebuilt)."""

    status = 500


class FitTimeLimit(StoreError):
    """A fit ran past its time limit and was stopped; nothing was stored."""

    status = 422


class StorageFull(StoreError):
    """The database's disk is full (or over quota); nothing more can be written."""

    status = 507


class ReadOnlyStorage(StoreError):
    """The database cannot be written (a read-only file, folder or mount); reads still work.

    507 as a full disk: the server cannot store anything, however the request is repeated."""

    status = 507


class ShuttingDown(StoreError):
    """The store is closing: work still running was stopped, and no new work is taken."""

    status = 503
