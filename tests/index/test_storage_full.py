"""Issue 17: a full disk mid-batch is one clear error (507 over HTTP) that says how many
specimens were stored, and every stored one was reported as it was committed."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import event, text

from index import ShapeDB
from index.errors import StorageFull


def _fill_after(db: ShapeDB, extra_pages: int) -> None:
    """Let the database grow by ``extra_pages`` pages, then fail like a full disk
    (SQLite's SQLITE_FULL, "database or disk is full")."""
    with db.engine.connect() as c:
        pages = int(c.execute(text("PRAGMA page_count")).scalar_one())

    def limit(dbapi_conn: Any, _rec: Any) -> None:
        dbapi_conn.execute(f"PRAGMA max_page_count = {pages + extra_pages}")

    event.listen(db.engine, "connect", limit)
    db.engine.dispose()  # new connections get the limit


def _files(tmp_path: Path, n: int) -> list[Path]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        p = tmp_path / "in" / f"s{i:02d}.npy"
        p.parent.mkdir(exist_ok=True)
        np.save(p, rng.normal(size=(2000, 3)) * [3, 2, 1])  # ~45 kB of points each
        out.append(p)
    return out


def test_disk_full_mid_batch(tmp_path: Path) -> None:
    files = _files(tmp_path, 12)
    seen: list[dict[str, Any]] = []
    with ShapeDB(tmp_path / "lib.db", core="store_fakecore") as db:
        _fill_after(db, 40)  # 40 x 4 kB pages: room for a few scans, not twelve
        with pytest.raises(StorageFull, match=r"disk is full.*\((\d+) specimen\(s\) of this "
                                              r"batch were stored") as info:
            db.ingest(files, progress=lambda done, total, item: seen.append(item))
        assert StorageFull.status == 507
    found = re.search(r"\((\d+) specimen", str(info.value))
    assert found is not None
    stored_msg = int(found.group(1))
    with ShapeDB(tmp_path / "lib.db", core="store_fakecore") as db:
        names = {s["name"] for s in db.list_specimens(limit=100)["specimens"]}
    reported = {i["name"] for i in seen if i["status"] == "stored"}
    assert 0 < len(names) < 12
    assert reported == names and stored_msg == len(names)


def test_cli_reports_each_item_and_one_error_line(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    from api.cli import cli

    files = _files(tmp_path, 12)
    monkeypatch.setenv("SHAPELIB_CORE", "store_fakecore")
    db_file = tmp_path / "lib.db"
    ShapeDB(db_file).close()
    real_init = ShapeDB.__init__

    def init(self: ShapeDB, *a: Any, **k: Any) -> None:
        real_init(self, *a, **k)
        _fill_after(self, 40)

    monkeypatch.setattr(ShapeDB, "__init__", init)
    res = CliRunner().invoke(cli, ["ingest", *map(str, files), "--db", str(db_file), "--json"])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    err_lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    items = [json.loads(ln) for ln in err_lines[:-1]]
    assert err_lines[-1].startswith("Error: the database's disk is full")
    assert items and all(i["status"] == "stored" for i in items)
    monkeypatch.setattr(ShapeDB, "__init__", real_init)
    with ShapeDB(db_file) as db:
        names = {s["name"] for s in db.list_specimens(limit=100)["specimens"]}
    assert {i["name"] for i in items} == names
