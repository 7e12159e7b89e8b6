"""The FastAPI application factory.

Nothing is built at import: :func:`create_app` takes the settings (tests pass a temporary
database) and opens the store, the job table and the job threads; they are closed when the
app shuts down (``with TestClient(app)`` or the server stopping)::

    from api.app import create_app
    from api.settings import ApiSettings
    app = create_app(ApiSettings(db="lib.db"))
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

import shapelib

from . import fitting
from .deps import LRU, BodyLimitMiddleware, KeyFirstMiddleware, Services
from .errors import install_handlers
from .jobs import JobRunner, JobStore
from .routes import ROUTERS
from .routes.ui import STATIC, swagger_dir
from .settings import ApiSettings, load_api_settings
from .storage import Library

log = logging.getLogger("shapelib.api")

DESCRIPTION = """Fit superquadrics to scans, store canonical signatures, search by shape.

Every error has the body `{"error": {"code", "message", "status"}}`.  When the server has an
API key (`SHAPELIB_API_KEY`), writes need it in the `X-API-Key` header.  The web interface is
at [/ui](/ui)."""


def build_services(settings: ApiSettings) -> Services:
    """Open the store and the job table, start the job threads (resuming unfinished jobs)."""
    library = Library(settings)
    jobs_file = settings.jobs_file(library.index_dir)
    if jobs_file is not None and library.read_only and not settings.jobs_path:
        # next to a read-only database the index folder is read-only too (or should stay
        # untouched): keep the jobs (previews; uploads are refused with 507) in memory
        log.warning("the database is read-only: serving reads only, jobs kept in memory")
        jobs_file = None
    try:
        store = JobStore(jobs_file)
    except Exception:
        library.close()
        raise

    def fit_job(points: Any, req: dict[str, Any], report: Any) -> dict[str, Any]:
        return fitting.preview(points, req, report, settings.preview_points, library)

    def ingest_job(points: Any, req: dict[str, Any], report: Any) -> dict[str, Any]:
        return fitting.ingest(library, points, req, report)

    runner = JobRunner(store, {"fit": fit_job, "ingest": ingest_job},
                       workers=settings.job_workers,
                       retention_s=settings.job_retention_h * 3600.0)
    resumed = runner.start()
    if resumed:
        log.info("resumed %d unfinished job(s)", resumed)
    return Services(settings=settings, library=library, job_store=store, jobs=runner,
                    cache=LRU(settings.plot_cache))


def close_services(svc: Services) -> None:
    """Stop the job threads (running jobs resume at the next start) and close the store."""
    try:
        svc.jobs.shutdown(wait=False)
    finally:
        try:
            svc.library.close()
        finally:
            svc.job_store.close()


def create_app(settings: ApiSettings | None = None) -> FastAPI:
    """Build the app.

    Parameters
    ----------
    settings : ApiSettings, optional
        Default: :func:`api.settings.load_api_settings` (``SHAPELIB_*`` environment).

    Returns
    -------
    FastAPI
        ``app.state.services`` holds the store, the jobs and the settings.
    """
    settings = settings or load_api_settings()
    services = build_services(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        try:
            yield
        finally:
            close_services(app.state.services)

    app = FastAPI(title="shapelib", version=shapelib.__version__, description=DESCRIPTION,
                  docs_url=None, redoc_url=None, lifespan=lifespan)
    app.state.services = services
    install_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes,
                       idle_s=settings.body_timeout_s)
    app.add_middleware(KeyFirstMiddleware, fastapi_app=app,  # outermost: before the body
                       routes=[r for router in ROUTERS for r in router.routes])
    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    sw = swagger_dir()
    if sw is not None:
        app.mount("/docs/assets", StaticFiles(directory=sw), name="docs-assets")
    return app


__all__ = ["build_services", "close_services", "create_app"]
