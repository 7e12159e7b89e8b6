"""Interfaces over :mod:`index` and :mod:`shapelib`: the ``shapelib`` CLI and the HTTP API."""
