"""``shapelib serve``: run the HTTP API and web interface with uvicorn (loopback by default)."""

from __future__ import annotations

import os
from typing import Any

import click

from .common import cli

#: Seconds running requests get to finish when the server is asked to stop (SIGTERM).
SHUTDOWN_GRACE_S = 3


@cli.command()
@click.option("--host", default=None,
              help="Interface to bind (default 127.0.0.1, SHAPELIB_HOST); anything but "
                   "loopback exposes the server.")
@click.option("--port", type=click.IntRange(1, 65535), default=None,
              help="TCP port (default 8000, SHAPELIB_PORT).")
@click.option("--db", "db_path", default=None, metavar="PATH|URL",
              help="SQLite file or SQLAlchemy URL (default SHAPELIB_DB or ./shapelib.db).")
@click.option("--index-dir", type=click.Path(file_okay=False), default=None,
              help="Directory of the index files (default SHAPELIB_INDEX_DIR or <db>.faiss/).")
@click.option("--api-key", default=None, envvar="SHAPELIB_API_KEY", show_envvar=True,
              help="Key required in X-API-Key for writes (prefer the environment variable: "
                   "an argument is visible in the process list).")
@click.option("--max-upload-mb", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Largest request body in MB (default 100, SHAPELIB_MAX_UPLOAD_MB).")
@click.option("--workers", type=click.IntRange(1, 64), default=None,
              help="Server processes (default 1, SHAPELIB_WORKERS).  Each loads the index "
                   "files and serves requests on its own core; 2 on a 2-core machine doubles "
                   "the searches served (see the README's HTTP API benchmark).")
@click.option("--log-level", type=click.Choice(["critical", "error", "warning", "info",
                                                "debug"]), default="info", show_default=True)
def serve(host: str | None, port: int | None, db_path: str | None, index_dir: str | None,
          api_key: str | None, max_upload_mb: float | None, workers: int | None,
          log_level: str) -> None:
    """Serve the HTTP API (/docs) and the web interface (/ui)."""
    src = click.get_current_context().get_parameter_source("api_key")
    if api_key and src == click.core.ParameterSource.COMMANDLINE:
        click.echo("Warning: --api-key on the command line is visible to every user in the "
                   "process list; set SHAPELIB_API_KEY in the environment instead.", err=True)
    try:
        import uvicorn

        from ..app import create_app
        from ..settings import load_api_settings
    except ImportError as exc:  # the web extra is optional
        raise click.ClickException(f"the server needs the web extra ({exc}); "
                                   "pip install 'shapelib[web]'") from None
    from index.errors import StoreError
    from shapelib.errors import ShapelibError

    try:
        settings = load_api_settings(host=host, port=port, db=db_path, index_dir=index_dir,
                                     api_key=api_key, max_upload_mb=max_upload_mb,
                                     workers=workers)
        if settings.workers == 1:
            app: Any = create_app(settings)
        else:
            app = _worker_factory(settings)
    except (StoreError, ShapelibError, ValueError) as exc:
        raise click.ClickException(str(exc).splitlines()[0]) from None
    click.echo(f"shapelib serving http://{settings.host}:{settings.port}/ui "
               f"(API docs at /docs, {settings.workers} worker process"
               f"{'es' if settings.workers > 1 else ''})", err=True)
    # timeout_graceful_shutdown: on SIGTERM, requests still running after it are cancelled
    # (their fits are killed with the app), so the server stops within a few seconds
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=log_level,
                timeout_graceful_shutdown=SHUTDOWN_GRACE_S,
                access_log=log_level == "debug", workers=settings.workers,
                factory=settings.workers > 1)


def _worker_factory(settings: Any) -> str:
    """Prepare ``settings.workers`` processes: check and migrate the database once here (not
    in every worker at the same moment), and hand the settings to the workers through the
    environment they inherit.  Returns the import string of the app factory."""
    from index import BadRequest, ShapeDB, load_settings

    store = load_settings(settings.db, index_dir=settings.index_dir)
    if store.sqlite_path is None and store.url.startswith("sqlite"):
        raise BadRequest("an in-memory database cannot be shared by several workers; "
                         "use --workers 1 or a database file")
    ShapeDB(settings=store).close()  # opens (and migrates) the database, or fails cleanly
    env = {"SHAPELIB_DB": store.url, "SHAPELIB_INDEX_DIR": str(store.index_dir or ""),
           "SHAPELIB_MAX_UPLOAD_MB": repr(settings.max_upload_mb)}
    key = settings.key()
    if key is not None:
        env["SHAPELIB_API_KEY"] = key
    if not env["SHAPELIB_INDEX_DIR"]:
        del env["SHAPELIB_INDEX_DIR"]
    os.environ.update(env)
    return "api.app:create_app"
