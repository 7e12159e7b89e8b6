"""Fixtures of the storage tests: a fresh database per test, a fake core, sample files."""

from __future__ import annotations

import hashlib
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
if str(HERE) not in sys.path:  # the fake core must be importable by worker processes too
    sys.path.insert(0, str(HERE))

FAKE = "store_fakecore"


def _import_cli() -> None:
    # api.cli imports the fit commands of the core; until they exist, stand in for them so the
    # storage commands can be tested alone.
    try:
        import api.cli  # noqa: F401
    except ImportError as exc:
        if "fit_cmds" not in str(exc):
            raise
        for name in [m for m in sys.modules if m == "api.cli" or m.startswith("api.cli.")]:
            del sys.modules[name]
        sys.modules["api.cli.fit_cmds"] = types.ModuleType("api.cli.fit_cmds")
        import api.cli  # noqa: F401


def real_core_ready() -> bool:
    """True when shapelib implements the whole contract the store needs."""
    try:
        import shapelib

        shapelib.signature_spaces()
        return hasattr(shapelib, "fit") and hasattr(shapelib, "load_points_info")
    except (ImportError, AttributeError):
        return False


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """Environment pointing the store at the fake core and a temporary database."""
    monkeypatch.setenv("SHAPELIB_CORE", FAKE)
    monkeypatch.setenv("SHAPELIB_DB", str(tmp_path / "env.db"))
    monkeypatch.delenv("SHAPELIB_INDEX_DIR", raising=False)
    pp = [str(HERE), str(REPO)]
    monkeypatch.setenv("PYTHONPATH", ":".join(pp))
    return tmp_path


@pytest.fixture
def db(tmp_path: Path) -> Any:
    from index import ShapeDB

    store = ShapeDB(tmp_path / "t.db", core=FAKE)
    yield store
    store.close()


def cloud(seed: int, n: int = 200, dim: int = 3) -> np.ndarray:
    """A seeded anisotropic Gaussian cloud (distinct signature per seed)."""
    rng = np.random.default_rng(seed)
    scale = 1.0 + rng.uniform(0, 3, size=dim)
    return rng.standard_normal((n, dim)) * scale


def write_clouds(directory: Path, n: int, *, start: int = 0, prefix: str = "s") -> list[Path]:
    """``n`` .npy files of :func:`cloud`."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(start, start + n):
        p = directory / f"{prefix}{i:03d}.npy"
        np.save(p, cloud(i))
        out.append(p)
    return out


def snapshot(store: Any) -> dict[str, Any]:
    """Every row of every table, plus the index files' names and checksums."""
    from sqlalchemy import text

    out: dict[str, Any] = {}
    with store.engine.connect() as c:
        for t in ("specimens", "scans", "experiments", "index_state"):
            out[t] = [tuple(r) for r in c.execute(text(f"SELECT * FROM {t} ORDER BY 1"))]
    d = store.settings.index_dir
    if d is not None and Path(d).is_dir():
        out["files"] = sorted((p.name, hashlib.sha256(p.read_bytes()).hexdigest())
                              for p in Path(d).iterdir() if p.name != ".lock")
    return out


@pytest.fixture
def cli_runner() -> Any:
    from click.testing import CliRunner

    _import_cli()
    import api.cli.db_cmds  # noqa: F401
    from api.cli.common import cli

    runner = CliRunner()

    def run(*args: str) -> Any:
        return runner.invoke(cli, list(args), catch_exceptions=False)

    return run
