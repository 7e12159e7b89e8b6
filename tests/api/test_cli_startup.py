"""CLI start-up: importing the CLI loads no numerical core, numba, trimesh, scipy, FAISS,
SQLAlchemy or Alembic; read commands load only what they use (speed: tests/bench/bench_cli.py).

On a SQLite file at the current schema, ``list`` and ``show`` load neither SQLAlchemy nor
numpy, ``query --fit`` and ``check`` only numpy and FAISS (they search, and compare
indexes): every read goes over :mod:`index.reads` (``sqlite3``).  Import assertions, not
timings: a regression here costs ~0.45 s (the ORM) or ~0.3 s (numpy and FAISS) per command.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("numba", "trimesh", "scipy", "faiss", "sqlalchemy", "sqlalchemy.orm", "alembic",
         "numpy", "shapelib.fit", "matplotlib", "fastapi")
RUN = ("from api.cli import main\ntry:\n    main(sys.argv[1:])\n"
       "except SystemExit as exc:\n    code = exc.code")


def _probe(code: str, *args: str, cwd: Path | None = None) -> tuple[set[str], int, str]:
    """Heavy modules in ``sys.modules`` after running ``code`` in a fresh interpreter, with
    the exit status and standard output of the command it ran."""
    probe = (f"import sys, json\ncode = 0\n{code}\n"
             f"print(json.dumps([sorted(m for m in {HEAVY!r} if m in sys.modules), code]), "
             "file=sys.stderr)")
    res = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True,
                         cwd=cwd or REPO, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin"},
                         timeout=120)
    loaded, status = json.loads(res.stderr.strip().splitlines()[-1])
    return set(loaded), int(status or 0), res.stdout


def _loaded(code: str, *args: str) -> set[str]:
    return _probe(code, *args)[0]


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite database with three specimens fitted by the fake core (index files saved)."""
    sys.path.insert(0, str(REPO / "tests" / "index"))
    from store_helpers import FAKE, write_clouds

    from index import ShapeDB

    tmp = tmp_path_factory.mktemp("startup")
    with ShapeDB(tmp / "s.db", core=FAKE) as db:
        assert db.ingest(write_clouds(tmp / "scans", 3))["stored"] == 3
    return tmp / "s.db"


def test_import_cli_is_light() -> None:
    assert _loaded("import api.cli") == set()


def test_version_loads_nothing_heavy() -> None:
    assert _loaded(RUN, "--version") == set()


@pytest.mark.parametrize("args", [["list"], ["list", "--all-fits", "--json"],
                                  ["show", "--fit", "1"], ["show", "s000", "--json"],
                                  ["show", "2"], ["specimens"]])
def test_list_and_show_load_no_sqlalchemy_numpy_or_faiss(stored: Path, args: list[str]) -> None:
    loaded, status, out = _probe(RUN, *args, "--db", str(stored))
    assert status == 0 and out.strip(), (args, status, out)  # the command did run
    assert loaded == set(), (args, loaded)


@pytest.mark.parametrize("args", [["query", "--fit", "1", "--json"], ["check"],
                                  ["check", "--quick", "--json"]])
def test_query_and_check_load_numpy_and_faiss_only(stored: Path, args: list[str]) -> None:
    loaded, status, out = _probe(RUN, *args, "--db", str(stored))
    assert status == 0 and out.strip(), (args, status, out)
    assert loaded == {"numpy", "faiss"}, (args, loaded)


def test_an_empty_database_at_head_is_listed_without_sqlalchemy(tmp_path: Path) -> None:
    from index import ShapeDB

    ShapeDB(tmp_path / "a.db").close()  # an empty database at head
    loaded, status, out = _probe(RUN, "list", "--json", "--db", str(tmp_path / "a.db"))
    assert status == 0 and json.loads(out) == {"fits": []}
    assert loaded == set(), loaded


def test_check_of_a_database_at_head_loads_no_alembic(tmp_path: Path) -> None:
    from index import ShapeDB

    ShapeDB(tmp_path / "a.db").close()  # an empty database at head
    loaded, status, out = _probe(RUN, "check", "--db", str(tmp_path / "a.db"))
    assert status == 0 and out.startswith("ok"), out
    assert "alembic" not in loaded and "sqlalchemy" not in loaded, loaded


def test_an_outdated_database_still_goes_through_alembic(tmp_path: Path) -> None:
    """The light path is taken only at head: anything else is opened by the engine and
    :func:`index.migrate.ensure_schema`, which names the problem (proof that the import
    probe sees SQLAlchemy when it is loaded)."""
    from index import ShapeDB
    from index.db import make_engine
    from index.migrate import downgrade

    ShapeDB(tmp_path / "a.db").close()
    engine = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    downgrade(engine, "0001")
    engine.dispose()
    loaded, status, _ = _probe(RUN, "list", "--db", str(tmp_path / "a.db"))
    assert status == 1 and {"sqlalchemy", "alembic"} <= loaded, (status, loaded)
