"""Shared pieces of the CLI: the root group, JSON output and central error translation."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from functools import wraps
from typing import Any

import click

import shapelib
from shapelib.errors import ShapelibError

#: Top-level modules of the optional extras (``pip install 'shapelib[EXTRA]'``): a command
#: that meets one missing says which extra it needs, in one line.
EXTRA_OF_MODULE = {
    "matplotlib": "plot",
    "skimage": "image",
    "fastapi": "web", "starlette": "web", "uvicorn": "web", "pydantic_settings": "web",
    "multipart": "web", "python_multipart": "web", "orjson": "web", "plotly": "web",
    "dask": "dask", "distributed": "dask",
    "psycopg": "postgres", "psycopg2": "postgres",
    "pyefd": "compare",
}

#: Exception types that are turned into a one-line message (the index layer adds its own).
CLEAN_ERRORS: list[type[BaseException]] = [ShapelibError]


def register_clean_error(exc_type: type[BaseException]) -> None:
    """Make ``exc_type`` print as one clean line instead of a traceback."""
    if exc_type not in CLEAN_ERRORS:
        CLEAN_ERRORS.append(exc_type)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(shapelib.__version__, prog_name="shapelib")
def cli() -> None:
    """shapelib: fit superquadrics to scans, store canonical signatures, search by shape."""


def emit_json(obj: Any) -> None:
    """Print ``obj`` as JSON (and nothing else) on stdout."""
    click.echo(json.dumps(obj, indent=2, sort_keys=False, default=_json_default))


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def clean_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: library errors become ``Error: <message>`` on stderr and exit status 1."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except tuple(CLEAN_ERRORS) as exc:
            raise click.ClickException(str(exc).splitlines()[0] if str(exc) else
                                       type(exc).__name__) from None
        except ModuleNotFoundError as exc:
            message = missing_extra_message(exc)
            if message is None:
                raise
            raise click.ClickException(message) from None

    return wrapper


def missing_extra_message(exc: ModuleNotFoundError) -> str | None:
    """``"shapelib plot needs the plot extra ..."`` when ``exc`` is a missing optional
    dependency, else ``None`` (a missing required module is a broken install: traceback)."""
    root = (exc.name or "").partition(".")[0]
    extra = EXTRA_OF_MODULE.get(root)
    if extra is None:
        return None
    ctx = click.get_current_context(silent=True)
    what = ctx.command_path if ctx is not None else "this command"
    return (f"{what} needs the {extra} extra (module {root!r} is not installed): "
            f"pip install 'shapelib[{extra}]'")


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``shapelib`` console script."""
    cli.main(args=argv, prog_name="shapelib", standalone_mode=True)


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
