"""Issue 17: read commands work on a read-only database; writes are one clear error (507
over HTTP) that changes nothing; a 0-byte file is not a database.

Read-only is the kernel's answer, not a flag: the commands run in a child process that cannot
write the files (``chmod a-w``; as root, which ignores permission bits, the child also drops
``CAP_DAC_OVERRIDE`` from its capability bounding set before it executes).
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from process_trials import drop_write_override
from store_helpers import FAKE, HERE, REPO, cloud

from index import ShapeDB

CLI = "from api.cli import main; main()"


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("SHAPELIB_") or k == "SHAPELIB_TEST_PG_URL"}
    env.update(SHAPELIB_CORE=FAKE, OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(HERE), str(REPO)]))
    return env


def run(*args: str, code: str = CLI) -> subprocess.CompletedProcess[str]:
    """Run the CLI (or ``code``) as a process that the file permissions bind."""
    return subprocess.run([sys.executable, "-c", code, *args], env=_env(), text=True,
                          capture_output=True, timeout=120, preexec_fn=drop_write_override)


def _state(root: Path) -> dict[str, str]:
    """Every file under ``root`` with the SHA-256 of its bytes (what must never change)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _set_writable(paths: list[Path], writable: bool) -> None:
    for p in paths:
        mode = p.stat().st_mode
        p.chmod(mode | stat.S_IWUSR if writable else mode & ~(stat.S_IWUSR | stat.S_IWGRP
                                                                | stat.S_IWOTH))


@pytest.fixture
def library(tmp_path: Path) -> Iterator[Path]:
    """A database of five specimens in its own folder (indexes saved), handed out
    read-only: the file, its index folder and the folder; writable again afterwards."""
    root = tmp_path / "lib"
    root.mkdir()
    with ShapeDB(root / "lib.db", core=FAKE) as db:
        for i in range(5):
            db.ingest_points(cloud(i), name=f"s{i}", label="a" if i % 2 else "b")
    paths = [root / "lib.db", *sorted((root / "lib.db.faiss").iterdir()),
             root / "lib.db.faiss", root]
    _set_writable(paths, False)
    probe = run(str(root / "lib.db"), code="import os, sys; sys.exit(os.access(sys.argv[1], "
                                           "os.W_OK))")
    if probe.returncode != 0:
        _set_writable(paths, True)
        pytest.skip("this process cannot make a file read-only for a child (root without "
                    "CAP_SETPCAP)")
    yield root
    _set_writable([root, *root.rglob("*")], True)  # what is there now (tmp_path cleanup)


READS = [["list"], ["list", "--all-fits", "--label", "a"], ["show", "s1"],
         ["show", "--fit", "2"], ["query", "--fit", "1", "-k", "3"], ["specimens"],
         ["check"], ["check", "--quick"], ["spaces"]]


def test_read_commands_work_on_a_read_only_database(library: Path) -> None:
    before = _state(library)
    db = str(library / "lib.db")
    outs = {}
    for cmd in READS:
        res = run(*cmd, "--db", db, "--json")
        assert res.returncode == 0, (cmd, res.stderr)
        outs[" ".join(cmd)] = json.loads(res.stdout)
    assert [f["name"] for f in outs["list"]["fits"]] == [f"s{i}" for i in range(5)]
    assert {f["name"] for f in outs["list --all-fits --label a"]["fits"]} == {"s1", "s3"}
    assert outs["show s1"]["name"] == "s1"
    hits = outs["query --fit 1 -k 3"]["results"]
    assert len(hits) == 3 and all(h["name"] != "s0" for h in hits)
    assert outs["check"]["ok"] and outs["check"]["read_only"]
    assert outs["check"]["counts"] == {"specimens": 5, "scans": 5, "fits": 5}
    assert _state(library) == before  # no side file, lock file or index written


def test_query_catches_up_in_memory_when_the_index_files_are_stale(library: Path,
                                                                    tmp_path: Path) -> None:
    """A fit stored after the index files were saved is found; the files stay as they were."""
    _set_writable([library, library / "lib.db"], True)
    with ShapeDB(library / "lib.db", core=FAKE, index_dir=tmp_path / "elsewhere") as db:
        fit = db.ingest_points(cloud(0) * 1.001, name="s9")["fit_ids"][0]  # next to s0
    _set_writable([library / "lib.db", library], False)
    before = _state(library)
    res = run("query", "--fit", "1", "-k", "1", "--db", str(library / "lib.db"), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["results"][0]["fit_id"] == fit
    assert _state(library) == before


@pytest.mark.parametrize("cmd", [["ingest", "NEW"], ["label", "s1", "x"], ["delete", "s1"],
                                 ["delete", "--fit", "2"], ["rerun", "1"], ["rerun", "--all"],
                                 ["reindex"], ["import", "NEW"], ["db", "upgrade"],
                                 ["db", "upgrade", "--json"]])
def test_writes_are_one_clear_error_and_change_nothing(library: Path, tmp_path: Path,
                                                       cmd: list[str]) -> None:
    new = tmp_path / "new.npy"
    np.save(new, cloud(42))
    args = [str(new) if a == "NEW" else a for a in cmd]
    before = _state(library)
    res = run(*args, "--db", str(library / "lib.db"))
    assert res.returncode == 1, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "read-only" in lines[0], lines
    assert "Traceback" not in res.stderr
    assert _state(library) == before


def test_db_current_reads_a_read_only_database(library: Path) -> None:
    before = _state(library)
    res = run("db", "current", "--db", str(library / "lib.db"), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["current"] is True
    assert _state(library) == before


def test_db_upgrade_of_an_outdated_read_only_database_is_the_read_only_error(
        library: Path) -> None:
    """The read-only line, not the schema's: the upgrade asked for cannot happen here."""
    _set_writable([library, library / "lib.db"], True)
    with sqlite3.connect(library / "lib.db") as c:
        c.execute("UPDATE alembic_version SET version_num = 'older'")
    _set_writable([library / "lib.db", library], False)
    before = _state(library)
    res = run("db", "upgrade", "--db", str(library / "lib.db"))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "is read-only here" in lines[0], lines
    assert _state(library) == before
    with sqlite3.connect(f"file:{library / 'lib.db'}?mode=ro", uri=True) as c:
        assert c.execute("SELECT version_num FROM alembic_version").fetchall() == [("older",)]


@pytest.mark.parametrize("cmd", [["db", "upgrade"], ["ingest", "NEW"], ["import", "NEW"]])
def test_a_new_database_in_a_read_only_folder_is_the_read_only_error(library: Path,
                                                                    tmp_path: Path,
                                                                    cmd: list[str]) -> None:
    new = tmp_path / "new.npy"
    np.save(new, cloud(42))
    before = _state(library)
    res = run(*[str(new) if a == "NEW" else a for a in cmd], "--db", str(library / "new.db"))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "is read-only here" in lines[0], lines
    assert "new database" in lines[0]
    assert _state(library) == before and not (library / "new.db").exists()


def test_a_read_only_file_in_a_writable_folder_leaves_no_side_files(library: Path) -> None:
    """SQLite's read-only WAL readers create ``-shm``/``-wal`` files with the database's
    (read-only) permissions, which would break the writer after a ``chmod u+w``."""
    _set_writable([library], True)
    res = run("list", "--db", str(library / "lib.db"))
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in library.iterdir()) == ["lib.db", "lib.db.faiss"]
    _set_writable([library / "lib.db", library / "lib.db.faiss"], True)
    new = library.parent / "new.npy"
    np.save(new, cloud(43))
    res = run("ingest", str(new), "--db", str(library / "lib.db"))
    assert res.returncode == 0, res.stderr
    assert "1 stored" in res.stdout


def test_server_reads_work_and_writes_are_507(library: Path) -> None:
    import socket

    import httpx

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    before = _state(library)
    proc = subprocess.Popen([sys.executable, "-c", CLI, "serve", "--port", str(port), "--db",
                             str(library / "lib.db"), "--log-level", "warning"], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=drop_write_override)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url + "/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, "no server"
            time.sleep(0.1)
        for route in ("/spaces", "/fits", "/fits/1", "/specimens", "/specimens/2",
                      "/search?fit_id=1&k=3", "/search?fit_id=1&k=2&label=a"):
            r = httpx.get(url + route, timeout=30)
            assert r.status_code == 200, (route, r.text)
        assert len(httpx.get(url + "/search?fit_id=1&k=3").json()["results"]) == 3
        up = {"file": ("n.npy", _npy(cloud(44)))}
        for method, route, kw in [("DELETE", "/specimens/2", {}),
                                  ("PATCH", "/specimens/2", {"json": {"label": "z"}}),
                                  ("POST", "/fits/1/rerun", {}),
                                  ("POST", "/specimens", {"files": up, "data": {"name": "n"}})]:
            r = httpx.request(method, url + route, timeout=30, **kw)  # type: ignore[arg-type]
            assert r.status_code == 507, (route, r.status_code, r.text)
            err = r.json()["error"]
            assert err["status"] == 507 and "read-only" in err["message"]
        assert httpx.get(url + "/health").status_code == 200
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    assert "Traceback" not in err
    assert _state(library) == before


def _npy(a: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


@pytest.mark.parametrize("cmd", [["list"], ["query", "--fit", "1"], ["check"], ["show", "s1"],
                                 ["ingest", "NEW"]])
def test_a_zero_byte_file_is_not_a_database(tmp_path: Path, cmd: list[str]) -> None:
    db = tmp_path / "lib.db"
    db.write_bytes(b"")
    new = tmp_path / "new.npy"
    np.save(new, cloud(1))
    res = run(*[str(new) if a == "NEW" else a for a in cmd], "--db", str(db))
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "empty file (0 bytes), not a shapelib database" in lines[0]
    assert db.stat().st_size == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib.db", "new.npy"]


def test_zero_byte_file_in_python_too(tmp_path: Path) -> None:
    from index import BadRequest

    db = tmp_path / "lib.db"
    db.write_bytes(b"")
    for create in (True, False):
        with pytest.raises(BadRequest, match=r"empty file \(0 bytes\)"):
            ShapeDB(db, core=FAKE, create=create)
    assert db.stat().st_size == 0


def test_a_read_of_a_foreign_sqlite_file_adds_no_tables(tmp_path: Path) -> None:
    db = tmp_path / "other.db"
    with sqlite3.connect(db) as c:
        c.execute("PRAGMA user_version = 7")  # a valid, table-less SQLite file
    size = db.stat().st_size
    res = run("list", "--db", str(db))
    assert res.returncode == 1 and "not a shapelib database" in res.stderr
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT name FROM sqlite_master").fetchall() == []
    assert db.stat().st_size == size
