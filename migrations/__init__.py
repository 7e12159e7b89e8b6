"""Alembic migrations of the shapelib store (configured programmatically by :mod:`index.migrate`)."""
