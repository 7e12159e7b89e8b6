"""Exceptions of the numerical core.

Every error the core raises on bad input is a :class:`ShapelibError`; the CLI and the HTTP
API turn it into one clean line (and a 4xx status), never a traceback.  Each class's docstring says
what it means; ``status`` is the HTTP status the API layer should use.
"""

from __future__ import annotations


class ShapelibError(Exception):
    """Base class of every error :mod:`shapelib` raises for bad input or an impossible request."""

    status: int = 400


class InvalidPointsError(ShapelibError, ValueError):
    """The point array cannot be fitted (empty, NaN/inf, degenerate, wrong shape...)."""

    status = 422


class UnsupportedFormatError(ShapelibError, ValueError):
    """The file's format is unknown or the file cannot be parsed."""

    status = 415


class FileTooLargeError(ShapelibError, ValueError):
    """The file (or a count its header claims) exceeds the configured limits."""

    status = 413


class InvalidParameterError(ShapelibError, ValueError):
    """An argument to a shapelib function is out of range or of the wrong kind."""

    status = 422
