"""Issue 15 through the CLI (fake core): read commands never create a database, a failed
first write leaves nothing behind, empty inputs are errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from store_helpers import FAKE, write_clouds

READ_COMMANDS = [
    ["list"], ["specimens"], ["show", "1"], ["query", "--fit", "1"], ["check"],
    ["reindex"], ["delete", "x"], ["export", "out.jsonl"], ["rerun", "1"],
]


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    monkeypatch.setenv("SHAPELIB_CORE", FAKE)
    for var in ("SHAPELIB_DB", "SHAPELIB_INDEX_DIR"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _one_error_line(res: Any, *needles: str) -> None:
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith("Error:"), res.stderr
    for n in needles:
        assert n in lines[-1], lines[-1]


@pytest.mark.parametrize("args", READ_COMMANDS, ids=lambda a: a[0])
def test_read_commands_never_create_a_database(cli_runner: Any, fake: Path,
                                               args: list[str]) -> None:
    db = fake / "typo.db"
    res = cli_runner(*args, "--db", str(db))
    _one_error_line(res, "no database at", str(db))
    assert sorted(p.name for p in fake.iterdir()) == []


def test_default_database_is_not_created_by_a_read(cli_runner: Any, fake: Path) -> None:
    _one_error_line(cli_runner("list"), "no database at", "shapelib.db")
    assert not (fake / "shapelib.db").exists()


def test_failed_first_ingest_leaves_nothing(cli_runner: Any, fake: Path) -> None:
    (fake / "in").mkdir()
    (fake / "in" / "broken.txt").write_text("nope\n")
    res = cli_runner("ingest", str(fake / "in"), "--db", str(fake / "new.db"))
    _one_error_line(res, "failed")
    assert sorted(p.name for p in fake.iterdir()) == ["in"]


def test_failed_ingest_into_existing_database_keeps_it(cli_runner: Any, fake: Path) -> None:
    write_clouds(fake / "ok", 2)
    assert cli_runner("ingest", str(fake / "ok"), "--db", "a.db").exit_code == 0
    (fake / "bad.txt").write_text("nope\n")
    _one_error_line(cli_runner("ingest", "bad.txt", "--db", "a.db"), "bad.txt")
    fits = json.loads(cli_runner("list", "--db", "a.db", "--json").stdout)["fits"]
    assert len(fits) == 2


@pytest.mark.parametrize("pattern", ["empty", "empty/*.stl", "nothing-*.ply"])
def test_empty_directory_or_glob_is_an_error(cli_runner: Any, fake: Path,
                                             pattern: str) -> None:
    (fake / "empty").mkdir()
    (fake / "empty" / "notes.md").write_text("not a shape\n")
    res = cli_runner("ingest", pattern, "--db", "new.db")
    _one_error_line(res, pattern)
    assert not (fake / "new.db").exists() and not (fake / "new.db.faiss").exists()


def test_failed_first_import_leaves_nothing(cli_runner: Any, fake: Path) -> None:
    (fake / "bad.jsonl").write_text("{not json\n")
    _one_error_line(cli_runner("import", "bad.jsonl", "--db", "new.db"), "line 1")
    assert sorted(p.name for p in fake.iterdir()) == ["bad.jsonl"]
