"""The storage commands through click's CliRunner (fake core, fresh database per test)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from store_helpers import write_clouds

COMMANDS = ["ingest", "query", "rerun", "list", "specimens", "show", "check", "reindex",
            "delete", "export", "import", "db", "label", "spaces"]


def test_every_command_has_help(cli_runner: Any) -> None:
    for cmd in COMMANDS:
        res = cli_runner(cmd, "--help")
        assert res.exit_code == 0 and "--json" in res.output or cmd == "db", cmd
    assert "upgrade" in cli_runner("db", "--help").output


def test_workflow_json(cli_runner: Any, env: Path, backend: Any) -> None:
    write_clouds(env / "in", 6)
    (env / "in" / "broken.txt").write_text("nope\n")
    res = cli_runner("ingest", str(env / "in"), "--label", "a", "--meta", "site=X", "--json")
    assert res.exit_code == 1
    rep = json.loads(res.stdout)
    assert rep["stored"] == 6 and rep["failed"] == 1
    # stderr: one JSON line per file as it was committed (issue 17), then the one error line
    *items, last = res.stderr.strip().splitlines()
    assert "broken.txt" in last and last.startswith("Error: ")
    assert sorted(json.loads(ln)["status"] for ln in items) == ["failed"] + ["stored"] * 6
    again = json.loads(cli_runner("ingest", str(env / "in" / "s00*.npy"), "--json").stdout)
    assert again["exists"] == 6
    q = json.loads(cli_runner("query", "--fit", "1", "-k", "3", "--json").stdout)
    assert len(q["results"]) == 3
    assert set(q["results"][0]) >= {"fit_id", "specimen_id", "name", "label", "distance"}
    q2 = json.loads(cli_runner("query", str(env / "in" / "s003.npy"), "--where", "site=X",
                               "-k", "1", "--json").stdout)
    assert q2["results"][0]["name"] == "s003" and q2["results"][0]["distance"] < 1e-6
    fits = json.loads(cli_runner("list", "--label", "a", "--json").stdout)["fits"]
    assert len(fits) == 6
    show = json.loads(cli_runner("show", "--fit", "1", "--json").stdout)
    assert show["scan"]["sha256"] and show["versions"]
    rr = json.loads(cli_runner("rerun", "--all", "--json").stdout)
    assert rr["match"] and len(rr["reruns"]) == 6
    chk = cli_runner("check", "--json")
    assert chk.exit_code == 0 and json.loads(chk.stdout)["ok"]
    ri = json.loads(cli_runner("reindex", "--type", "hnsw", "--json").stdout)
    assert ri["spaces"][0]["index_type"] == "hnsw"
    d = json.loads(cli_runner("delete", "s000", "--json").stdout)
    assert d["fits"] == 2
    ex = json.loads(cli_runner("export", str(env / "x.jsonl"), "--json").stdout)
    assert ex["specimens"] == 5
    im = json.loads(cli_runner("import", str(env / "x.jsonl"), "--db", backend.url("o"),
                               "--index-dir", str(backend.index_dir("o")), "--json").stdout)
    assert im["fits"] == 10
    up = json.loads(cli_runner("db", "upgrade", "--json").stdout)
    assert up["revision"] == up["head"]
    page = json.loads(cli_runner("specimens", "--limit", "2", "--json").stdout)
    assert len(page["specimens"]) == 2 and page["next_after"] is not None


def test_errors_are_one_line(cli_runner: Any, env: Path) -> None:
    for args in (["show", "99"], ["query", str(env / "missing.ply")], ["delete", "ghost"],
                 ["import", str(env / "missing.jsonl")], ["rerun", "5"],
                 ["query", "--fit", "1", "--db", str(env / "no" / "dir.db")]):
        res = cli_runner(*args, "--json")
        assert res.exit_code != 0, args
        assert res.stdout == "", args
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_check_fails_on_problems(cli_runner: Any, env: Path, backend: Any) -> None:
    from sqlalchemy import create_engine

    write_clouds(env / "in", 2)
    cli_runner("ingest", str(env / "in"))
    engine = create_engine(backend.url("env"))
    with engine.begin() as c:
        c.exec_driver_sql("UPDATE scans SET sha256 = 'x' WHERE id = 1")
    engine.dispose()
    res = cli_runner("check", "--json")
    assert res.exit_code == 1
    assert any("SHA-256" in p for p in json.loads(res.stdout)["problems"])


def test_human_output(cli_runner: Any, env: Path) -> None:
    write_clouds(env / "in", 3)
    assert "3 stored" in cli_runner("ingest", str(env / "in")).output
    assert "fit 2" in cli_runner("query", "--fit", "1").output
    assert "s001" in cli_runner("list").output
    assert "sha256" in cli_runner("show", "--fit", "1").output
    assert cli_runner("check").output.startswith("ok")
