"""Fixtures of the storage tests: a fresh database per test, a fake core, sample files.

Database backends: every test that takes ``backend`` (or ``db`` / ``env``, built on it) runs
against SQLite and, when ``SHAPELIB_TEST_PG_URL`` is set (``eval "$(.ci/postgres.sh)"``),
against PostgreSQL too; each test gets its own new PostgreSQL database, dropped afterwards.
Helpers live in store_helpers.py (test modules import them from there, not from conftest).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # store_helpers and the fake core (worker processes too)
    sys.path.insert(0, str(HERE))

from store_helpers import (  # noqa: E402
    BACKENDS,
    FAKE,
    PG_URL,
    REPO,
    Backend,
)


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest, tmp_path: Path) -> Any:
    """SQLite, and PostgreSQL when ``SHAPELIB_TEST_PG_URL`` is set."""
    if request.param == "postgresql" and PG_URL is None:  # only when parametrized by hand
        pytest.skip("SHAPELIB_TEST_PG_URL not set (eval \"$(.ci/postgres.sh)\")")
    b = Backend(request.param, tmp_path, PG_URL if request.param == "postgresql" else None)
    yield b
    b.cleanup()


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, backend: Backend) -> Path:
    """Environment pointing the store at the fake core and a temporary database."""
    monkeypatch.setenv("SHAPELIB_CORE", FAKE)
    monkeypatch.setenv("SHAPELIB_DB", backend.url("env"))
    if backend.is_sqlite:  # the default placement next to the file
        monkeypatch.delenv("SHAPELIB_INDEX_DIR", raising=False)
    else:
        monkeypatch.setenv("SHAPELIB_INDEX_DIR", str(backend.index_dir("env")))
    pp = [str(HERE), str(REPO)]
    monkeypatch.setenv("PYTHONPATH", ":".join(pp))
    return tmp_path


@pytest.fixture
def db(backend: Backend) -> Any:
    store = backend.open("t")
    yield store
    store.close()


@pytest.fixture
def cli_runner() -> Any:
    from click.testing import CliRunner

    import api.cli  # noqa: F401  (registers every command)
    from api.cli.common import cli

    runner = CliRunner()

    def run(*args: str) -> Any:
        return runner.invoke(cli, list(args), catch_exceptions=False)

    return run
