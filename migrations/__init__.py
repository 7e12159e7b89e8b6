"""Alembic migrations of the shapelib store (configured in code by :mod:`index.migrate`)."""
