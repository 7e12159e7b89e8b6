"""Storage settings, read from arguments and ``SHAPELIB_*`` environment variables.

Built by :func:`load_settings` when asked, never at import, so tests pass their own database.

Environment
-----------
``SHAPELIB_DB``
    A bare path to a SQLite file (default ``./shapelib.db``) or any SQLAlchemy URL, e.g.
    ``postgresql+psycopg://user:password@host:5432/shapelib`` (needs ``psycopg``:
    ``pip install 'shapelib[postgres]'``; the role must be allowed to create tables in the
    database the first time, when the schema is migrated).
``SHAPELIB_INDEX_DIR``
    Directory of the FAISS index files (default: ``<sqlite file>.faiss/`` next to the
    database; ``./shapelib.faiss/`` for server databases; in memory for ``sqlite://``).  The
    files are a per-host cache of the database: several hosts or processes may share one
    PostgreSQL database, each with its own index directory; each catches up from SQL.
``SHAPELIB_CORE``
    Module implementing the core contract (default ``shapelib``; tests use a fake).
``SHAPELIB_FIT_TIMEOUT_S``
    Longest a fit may run, in seconds (default 120): every fit of a rerun
    (:meth:`index.ShapeDB.rerun`, ``shapelib rerun``) runs in a fit worker
    (:class:`index.isolated.IsolatedFits`) that is killed past it, and the rerun stops with
    :class:`~index.errors.FitTimeLimit` (the reruns before it stay stored).  The server reads
    the same variable for every fit it runs (see :mod:`api.settings`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from .errors import BadRequest

#: Default database when neither ``--db`` nor ``SHAPELIB_DB`` is given.
DEFAULT_DB = "shapelib.db"
#: Default of ``SHAPELIB_FIT_TIMEOUT_S``, seconds (the server's default too).
DEFAULT_FIT_TIMEOUT_S = 120.0
#: The start of the URL of a SQLite file given by its path.
SQLITE_FILE_PREFIX = "sqlite:///"
#: Characters that would make a URL's path part mean more than a file name (a query string,
#: escapes, credentials): such URLs are left to ``make_url``.
_URL_SYNTAX = frozenset("?#%@")


@dataclass(frozen=True)
class StoreSettings:
    """Where the store lives and how it behaves.

    Attributes
    ----------
    url : str
        SQLAlchemy URL of the database.
    index_dir : Path or None
        Directory of the index files; ``None`` keeps indexes in memory only.
    busy_timeout_s : float
        How long a SQLite writer waits for the lock held by another process.
    core : str
        Module that fits and loads points (``shapelib``, or a fake in tests).
    fit_timeout_s : float
        Longest a rerun's fit may run, seconds (``SHAPELIB_FIT_TIMEOUT_S``).
    """

    url: str
    index_dir: Path | None
    busy_timeout_s: float = 60.0
    core: str = "shapelib"
    fit_timeout_s: float = DEFAULT_FIT_TIMEOUT_S

    @property
    def sqlite_path(self) -> Path | None:
        """The SQLite file, or ``None`` for in-memory SQLite and server databases."""
        return sqlite_file(self.url)


def to_url(db: str | os.PathLike[str]) -> str:
    """A SQLAlchemy URL for ``db``: URLs pass through, bare paths become ``sqlite:///<abs>``."""
    s = os.fspath(db)
    if "://" in s:
        from sqlalchemy.engine import make_url

        make_url(s)  # raises ArgumentError on garbage
        return s
    return SQLITE_FILE_PREFIX + str(Path(s).expanduser().resolve())


def sqlite_file(url: str) -> Path | None:
    """The file of a SQLite URL, or ``None`` (memory, or not SQLite).

    The URL :func:`to_url` makes of a bare path is read without SQLAlchemy (whose import
    costs ~0.3 s of a CLI start-up); any other URL is parsed by ``make_url``.
    """
    own = url.removeprefix(SQLITE_FILE_PREFIX)
    if own != url and own.startswith("/") and not _URL_SYNTAX.intersection(own):
        return Path(own)
    from sqlalchemy.engine import make_url

    u = make_url(url)
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    if u.database.startswith("file:"):
        return None
    return Path(u.database)


def load_settings(
    db: str | os.PathLike[str] | None = None,
    *,
    index_dir: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
) -> StoreSettings:
    """Build the settings from explicit arguments, then the environment, then defaults.

    Parameters
    ----------
    db : str or path, optional
        Database path or URL (``--db``); falls back to ``SHAPELIB_DB``, then ``./shapelib.db``.
    index_dir : str or path, optional
        Index directory; falls back to ``SHAPELIB_INDEX_DIR``, then next to the database.
    env : mapping, optional
        Environment to read (default ``os.environ``).
    """
    env = os.environ if env is None else env
    raw = db if db is not None else env.get("SHAPELIB_DB") or DEFAULT_DB
    url = to_url(raw)
    idx = index_dir if index_dir is not None else env.get("SHAPELIB_INDEX_DIR") or None
    if idx is not None:
        index_path: Path | None = Path(idx).expanduser().resolve()
    else:
        f = sqlite_file(url)
        if f is not None:
            index_path = f.with_name(f.name + ".faiss")
        elif _backend(url) == "sqlite":
            index_path = None  # in-memory database: in-memory indexes
        else:
            index_path = Path("shapelib.faiss").resolve()
    return StoreSettings(url=url, index_dir=index_path,
                         core=env.get("SHAPELIB_CORE") or "shapelib",
                         fit_timeout_s=fit_timeout(env.get("SHAPELIB_FIT_TIMEOUT_S")))


def fit_timeout(raw: str | None) -> float:
    """``SHAPELIB_FIT_TIMEOUT_S`` as seconds (unset or empty: the default).

    Raises
    ------
    index.errors.BadRequest
        Not a positive finite number.
    """
    if raw is None or not raw.strip():
        return DEFAULT_FIT_TIMEOUT_S
    try:
        val = float(raw)
    except ValueError:
        val = math.nan
    if not (math.isfinite(val) and val > 0):
        raise BadRequest(f"SHAPELIB_FIT_TIMEOUT_S must be a positive number of seconds, "
                         f"got {raw!r}")
    return val


def _backend(url: str) -> str:
    from sqlalchemy.engine import make_url

    return str(make_url(url).get_backend_name())
