"""SQLAlchemy models of the store: specimens, scans, experiments and the index state.

The database is the source of truth; the FAISS files are caches of ``experiments.signature``
that can always be rebuilt.  Integer primary keys never get reused (``AUTOINCREMENT`` on
SQLite) because experiment ids are the vector ids in the index.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Constraint names are deterministic so that Alembic batch migrations on SQLite can find them.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    """Current time, timezone-aware UTC."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """Declarative base carrying the naming convention."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Specimen(Base):
    """A physical (or synthetic) object; it has one or more scans."""

    __tablename__ = "specimens"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255), unique=True)
    label: Mapped[str | None] = mapped_column(String(255), index=True)
    meta: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    scans: Mapped[list[Scan]] = relationship(
        back_populates="specimen", cascade="all, delete-orphan", passive_deletes=True
    )


class Scan(Base):
    """One point array exactly as fitted, stored compressed so that fits can be rerun.

    ``sha256`` is :func:`index.codec.points_sha256` of the array (float64, C order, with its
    shape); it identifies the scan across databases.
    """

    __tablename__ = "scans"
    __table_args__ = {"sqlite_autoincrement": True}

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    specimen_id: Mapped[int] = mapped_column(
        ForeignKey("specimens.id", ondelete="CASCADE"), index=True
    )
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    n_points: Mapped[int] = mapped_column(Integer)
    dim: Mapped[int] = mapped_column(Integer)
    source_name: Mapped[str | None] = mapped_column(String(1024))
    source_format: Mapped[str | None] = mapped_column(String(64))
    sampling: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    info: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    points_codec: Mapped[str] = mapped_column(String(32))
    points: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    specimen: Mapped[Specimen] = relationship(back_populates="scans")
    experiments: Mapped[list[Experiment]] = relationship(
        back_populates="scan", cascade="all, delete-orphan", passive_deletes=True,
        foreign_keys="Experiment.scan_id",
    )


class Experiment(Base):
    """One fit of one scan, with everything needed to reproduce and audit it.

    ``dedup_key`` hashes the requested model, seed and options of an original fit; it is
    ``NULL`` for reruns, so ``(scan_id, dedup_key)`` makes ingest idempotent while reruns
    accumulate.  ``signature`` is the little-endian float32 signature vector.
    """

    __tablename__ = "experiments"
    __table_args__ = (
        UniqueConstraint("scan_id", "dedup_key"),
        Index("ix_experiments_space_id", "signature_space", "id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    uid: Mapped[str] = mapped_column(String(32), unique=True)
    scan_id: Mapped[int] = mapped_column(ForeignKey("scans.id", ondelete="CASCADE"), index=True)
    rerun_of: Mapped[int | None] = mapped_column(
        ForeignKey("experiments.id", ondelete="SET NULL"), index=True
    )
    model: Mapped[str] = mapped_column(String(64))
    dedup_key: Mapped[str | None] = mapped_column(String(64))
    fit_kwargs: Mapped[dict[str, Any]] = mapped_column(JSON)
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    seed: Mapped[int | None] = mapped_column(Integer)
    versions: Mapped[dict[str, Any]] = mapped_column(JSON)
    host: Mapped[str] = mapped_column(String(255))
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    runtime_s: Mapped[float] = mapped_column(Float)
    nfev: Mapped[int | None] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(32))
    success: Mapped[bool] = mapped_column(Boolean)
    message: Mapped[str] = mapped_column(Text, default="")
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    eof: Mapped[float | None] = mapped_column(Float)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    signature: Mapped[bytes] = mapped_column(LargeBinary)
    signature_space: Mapped[str] = mapped_column(String(64))
    signature_version: Mapped[int] = mapped_column(Integer)
    signature_dim: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    scan: Mapped[Scan] = relationship(back_populates="experiments", foreign_keys=[scan_id])


class ImportedId(Base):
    """One id an import could not keep: the row ``kind`` (``specimen``/``scan``/``fit``) had
    ``source_id`` in the exported database and is ``new_id`` here (that id was taken).

    Written by :func:`index.exchange.import_`, one ``import_uid`` per import; no foreign keys,
    so the record outlives deletions.
    """

    __tablename__ = "imported_ids"
    __table_args__ = (Index("ix_imported_ids_kind_source", "kind", "source_id"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    import_uid: Mapped[str] = mapped_column(String(32), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    source_id: Mapped[int] = mapped_column(Integer)
    new_id: Mapped[int] = mapped_column(Integer)
    source: Mapped[str | None] = mapped_column(String(1024))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class IndexState(Base):
    """Per signature space: the change counters the vector index files are checked against.

    ``seq`` is bumped in the same transaction as every insert or delete of an experiment of
    the space, ``delete_seq`` on deletes only.  ``uid`` is random per database and space, so
    index files left over from another database (same ids, other vectors) are never trusted.
    ``index_type`` / ``index_options`` choose the FAISS index: ``auto`` (the default: by
    size, see :func:`index.vectors.auto_index_type`) or a pinned ``flat``/``hnsw``/``ivf``.
    """

    __tablename__ = "index_state"

    space: Mapped[str] = mapped_column(String(64), primary_key=True)
    uid: Mapped[str] = mapped_column(String(32))
    dim: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(Integer)
    seq: Mapped[int] = mapped_column(Integer, default=0)
    delete_seq: Mapped[int] = mapped_column(Integer, default=0)
    index_type: Mapped[str] = mapped_column(String(16), default="auto")
    index_options: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
