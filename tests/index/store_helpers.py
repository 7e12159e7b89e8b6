"""Helpers of the storage tests (imported by name: ``from store_helpers import ...``).

Not in conftest.py: several test packages have a conftest.py, and under pytest's default
import mode only one module can be called ``conftest``, so test modules import these from
here.  :class:`Backend` hands out fresh databases: SQLite files, or new PostgreSQL databases
on the server of ``SHAPELIB_TEST_PG_URL`` (``eval "$(.ci/postgres.sh)"``).
"""

from __future__ import annotations

import hashlib
import os
import sys
import uuid
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
if str(HERE) not in sys.path:  # the fake core must be importable by worker processes too
    sys.path.insert(0, str(HERE))

FAKE = "store_fakecore"


#: URL of a PostgreSQL database whose role may create databases (unset: SQLite only).
PG_URL = os.environ.get("SHAPELIB_TEST_PG_URL") or None
#: Backends every ``backend`` test runs on (PostgreSQL only when a server is given).
BACKENDS = ["sqlite", "postgresql"] if PG_URL else ["sqlite"]


class Backend:
    """Fresh databases of one backend for one test, named like files (``"t"``, ``"o"``).

    ``url(name)`` is the same for the same name within a test; ``index_dir(name)`` is
    ``<tmp>/<name>.db.faiss`` on both backends (where SQLite puts it by default).
    """

    def __init__(self, name: str, tmp: Path, admin_url: str | None = None) -> None:
        self.name = name
        self.tmp = tmp
        self.admin_url = admin_url
        self.prefix = f"shapelib_t_{uuid.uuid4().hex[:10]}"
        self._urls: dict[str, str] = {}
        self._admin: Any = None

    @property
    def is_sqlite(self) -> bool:
        return self.name == "sqlite"

    def _exec(self, sql: str) -> None:
        from sqlalchemy import create_engine
        from sqlalchemy.pool import NullPool

        if self._admin is None:
            self._admin = create_engine(self.admin_url, isolation_level="AUTOCOMMIT",
                                        poolclass=NullPool)
        with self._admin.connect() as c:
            c.exec_driver_sql(sql)

    def _dbname(self, name: str) -> str:
        return f"{self.prefix}_{name}".lower()

    def url(self, name: str = "t") -> str:
        """URL of the database ``name`` (created empty on first use)."""
        if name not in self._urls:
            if self.is_sqlite:
                self._urls[name] = f"sqlite:///{self.tmp / (name + '.db')}"
            else:
                from sqlalchemy.engine import make_url

                db = self._dbname(name)
                self._exec(f'CREATE DATABASE "{db}"')
                assert self.admin_url is not None
                self._urls[name] = make_url(self.admin_url).set(database=db).render_as_string(
                    hide_password=False)
        return self._urls[name]

    def index_dir(self, name: str = "t") -> Path:
        return self.tmp / f"{name}.db.faiss"

    def open(self, name: str = "t", **kwargs: Any) -> Any:
        """A :class:`ShapeDB` on database ``name`` with the fake core."""
        from index import ShapeDB

        kwargs.setdefault("core", FAKE)
        kwargs.setdefault("index_dir", self.index_dir(name))
        return ShapeDB(self.url(name), **kwargs)

    def reset(self, name: str = "t") -> None:
        """Replace database ``name`` by a new empty one at the same URL (index files stay)."""
        if self.is_sqlite:
            f = self.tmp / f"{name}.db"
            for p in (f, Path(str(f) + "-wal"), Path(str(f) + "-shm")):
                p.unlink(missing_ok=True)
        else:
            db = self._dbname(name)
            self._exec(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)')
            self._exec(f'CREATE DATABASE "{db}"')

    def cleanup(self) -> None:
        if not self.is_sqlite:
            for name in self._urls:
                self._exec(f'DROP DATABASE IF EXISTS "{self._dbname(name)}" WITH (FORCE)')
            if self._admin is not None:
                self._admin.dispose()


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
