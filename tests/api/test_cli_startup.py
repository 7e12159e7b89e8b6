"""CLI start-up: importing the CLI loads no numerical core, numba, trimesh, scipy, FAISS,
SQLAlchemy or Alembic; read commands load only what they use (speed: tests/bench/bench_cli.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("numba", "trimesh", "scipy", "faiss", "sqlalchemy", "alembic", "numpy",
         "shapelib.fit", "matplotlib", "fastapi")


def _loaded(code: str, *args: str, cwd: Path | None = None) -> set[str]:
    """Heavy modules in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = (f"import sys, json\n{code}\n"
             f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)), "
             "file=sys.stderr)")
    res = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True,
                         cwd=cwd or REPO, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin"},
                         timeout=120)
    return set(json.loads(res.stderr.strip().splitlines()[-1]))


def test_import_cli_is_light() -> None:
    assert _loaded("import api.cli") == set()


def test_version_loads_nothing_heavy() -> None:
    code = ("from api.cli import main\ntry:\n    main(sys.argv[1:])\n"
            "except SystemExit:\n    pass")
    assert _loaded(code, "--version") == set()


def test_list_loads_no_fit_faiss_or_alembic(tmp_path: Path) -> None:
    from index import ShapeDB

    ShapeDB(tmp_path / "a.db").close()  # an empty database at head
    code = ("from api.cli import main\ntry:\n    main(sys.argv[1:])\n"
            "except SystemExit:\n    pass")
    loaded = _loaded(code, "list", "--db", str(tmp_path / "a.db"))
    assert loaded & {"numba", "trimesh", "scipy", "faiss", "alembic", "shapelib.fit"} == set()
    assert "sqlalchemy" in loaded  # the probe did run the command


def test_check_of_a_database_at_head_loads_no_alembic(tmp_path: Path) -> None:
    from index import ShapeDB

    ShapeDB(tmp_path / "a.db").close()  # an empty database at head
    code = ("from api.cli import main\ntry:\n    main(sys.argv[1:])\n"
            "except SystemExit:\n    pass")
    loaded = _loaded(code, "check", "--db", str(tmp_path / "a.db"))
    assert "alembic" not in loaded and "sqlalchemy" in loaded, loaded
