"""Settings of the HTTP API, read from arguments and ``SHAPELIB_*`` environment variables.

Built by :func:`load_api_settings` (or passed to :func:`api.app.create_app`), never at import.

Environment
-----------
``SHAPELIB_DB``, ``SHAPELIB_INDEX_DIR``
    Where the store lives (see :mod:`index.settings`).
``SHAPELIB_API_KEY``
    When set, every write (upload, delete, rerun, save) needs it in the ``X-API-Key`` header.
``SHAPELIB_API_KEY_READS``
    ``1``: reads of stored data need the key too (the UI shell, assets, docs and ``/health``
    stay open).
``SHAPELIB_MAX_UPLOAD_MB``
    Largest request body accepted, in MB (default 100); enforced while the body streams in.
``SHAPELIB_BODY_TIMEOUT_S``
    A request body that sends nothing for this many seconds is answered 408 (default 30).
``SHAPELIB_SYNC_MAX_POINTS``
    Uploads with more points than this are fitted in a background job (202) instead of in the
    request (201).
``SHAPELIB_JOB_WORKERS``
    Background fit threads (default 1).
``SHAPELIB_WORKERS``
    Processes ``shapelib serve`` starts (default 1).
``SHAPELIB_FIT_PROCESSES``, ``SHAPELIB_FIT_TIMEOUT_S``
    Uploads are fitted in at most this many child processes at once (default 2; 0: in the
    server's threads, with no time limit), each stopped after this many seconds (default
    120; the request is then answered 422 and nothing is stored).  ``shapelib rerun`` and
    :meth:`index.ShapeDB.rerun` read the same ``SHAPELIB_FIT_TIMEOUT_S`` (see
    :mod:`index.settings`).
``SHAPELIB_JOB_RETENTION_H``
    Hours a finished job is kept (default 24; see :mod:`api.jobs`).
``SHAPELIB_JOBS_PATH``
    SQLite file of the job table (default ``<index dir>/jobs.sqlite``; in memory when the store
    is in memory).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from index.settings import DEFAULT_FIT_TIMEOUT_S


class ApiSettings(BaseSettings):
    """Everything the server is configured with (one documented place).

    Attributes
    ----------
    db : str or None
        Database path or SQLAlchemy URL (``None``: ``SHAPELIB_DB`` or ``./shapelib.db``).
    index_dir : str or None
        Directory of the FAISS files (``None``: next to the database).
    api_key : SecretStr or None
        Key required in ``X-API-Key`` for writes (and reads when ``api_key_reads``).
    api_key_reads : bool
        Require the key for reads of stored data too.
    max_upload_mb : float
        Largest request body, MB (10^6 bytes).
    body_timeout_s : float
        Longest pause between two chunks of a request body, seconds.
    sync_max_points : int
        Uploads with more points are fitted in a background job.
    job_workers : int
        Threads running background fits.
    job_retention_h : float
        Hours a finished job (and an unsaved preview's points) is kept.
    jobs_path : str or None
        SQLite file of the jobs table.
    mesh_samples : int
        Surface samples drawn from an uploaded mesh (the store's default, 4096).
    plot_cache : int
        Rendered plots kept in memory (LRU).
    preview_points : int
        Data points sent back with a fit preview (a seeded subsample), for drawing.
    fit_processes : int
        Child processes fitting uploads at once (0: fit in the server's threads).
    fit_timeout_s : float
        Longest fit of an upload, seconds (with ``fit_processes`` > 0).
    host, port : str, int
        Where ``shapelib serve`` listens (loopback by default).
    workers : int
        Server processes ``shapelib serve`` starts (each opens the store and loads the index
        files; the database keeps them coherent).
    """

    model_config = SettingsConfigDict(env_prefix="SHAPELIB_", extra="ignore",
                                      populate_by_name=True)

    db: str | None = None
    index_dir: str | None = None
    api_key: SecretStr | None = None
    api_key_reads: bool = False
    max_upload_mb: float = Field(100.0, gt=0)
    body_timeout_s: float = Field(30.0, gt=0)
    sync_max_points: int = Field(20_000, ge=1)
    job_workers: int = Field(1, ge=1, le=32)
    job_retention_h: float = Field(24.0, gt=0)
    jobs_path: str | None = None
    mesh_samples: int = Field(4096, ge=1)
    plot_cache: int = Field(64, ge=0)
    preview_points: int = Field(2000, ge=10)
    fit_processes: int = Field(2, ge=0, le=64)
    fit_timeout_s: float = Field(DEFAULT_FIT_TIMEOUT_S, gt=0)
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    workers: int = Field(1, ge=1, le=64)

    @field_validator("api_key", mode="before")
    @classmethod
    def _empty_key_is_none(cls, v: Any) -> Any:
        return None if v is None or (isinstance(v, str) and not v.strip()) else v

    @property
    def max_upload_bytes(self) -> int:
        """The upload limit in bytes."""
        return int(self.max_upload_mb * 1_000_000)

    def key(self) -> str | None:
        """The API key in clear, or ``None`` when writes are open."""
        return self.api_key.get_secret_value() if self.api_key is not None else None

    def jobs_file(self, index_dir: Path | None) -> Path | None:
        """The jobs SQLite file (``None``: keep jobs in memory)."""
        if self.jobs_path:
            return Path(self.jobs_path).expanduser().resolve()
        return None if index_dir is None else index_dir / "jobs.sqlite"


def load_api_settings(**overrides: Any) -> ApiSettings:
    """Settings from the environment, with ``overrides`` (``None`` values ignored) on top."""
    return ApiSettings(**{k: v for k, v in overrides.items() if v is not None})


__all__ = ["ApiSettings", "load_api_settings"]
