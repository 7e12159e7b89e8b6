"""``shapelib serve``: run the HTTP API and web interface with uvicorn (loopback by default)."""

from __future__ import annotations

import click

from .common import cli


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
              help="Key required in X-API-Key for writes.")
@click.option("--max-upload-mb", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Largest request body in MB (default 100, SHAPELIB_MAX_UPLOAD_MB).")
@click.option("--log-level", type=click.Choice(["critical", "error", "warning", "info",
                                                "debug"]), default="info", show_default=True)
def serve(host: str | None, port: int | None, db_path: str | None, index_dir: str | None,
          api_key: str | None, max_upload_mb: float | None, log_level: str) -> None:
    """Serve the HTTP API (/docs) and the web interface (/ui)."""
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
                                     api_key=api_key, max_upload_mb=max_upload_mb)
        app = create_app(settings)
    except (StoreError, ShapelibError, ValueError) as exc:
        raise click.ClickException(str(exc).splitlines()[0]) from None
    click.echo(f"shapelib serving http://{settings.host}:{settings.port}/ui "
               f"(API docs at /docs)", err=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=log_level,
                access_log=log_level == "debug")
