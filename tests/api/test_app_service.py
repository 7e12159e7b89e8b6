"""Service routes: health, OpenAPI, offline docs, the web UI shell and its assets, errors."""

from __future__ import annotations

import re

import pytest

import shapelib


def test_health(client):
    r = client.get("/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": shapelib.__version__}


def test_openapi_lists_every_resource(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/health", "/specimens", "/specimens/{specimen_id}", "/jobs/{job_id}",
              "/fits/{fit_id}", "/fits/{fit_id}/mesh", "/fits/{fit_id}/plot.png", "/search",
              "/fits/{fit_id}/rerun", "/generate", "/fit"):
        assert p in paths, p
    assert "post" in paths["/search"] and "get" in paths["/search"]
    assert "delete" in paths["/specimens/{specimen_id}"]


@pytest.mark.parametrize("path", ["/docs", "/docs/routes", "/ui"])
def test_pages_load_nothing_from_the_network(client, path):
    r = client.get(path)
    assert r.status_code == 200
    assert "text/html" in r.headers["content-type"]
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:)?//""", r.text), path
    for ref in re.findall(r"""(?:src|href)\s*=\s*["'](/[^"']+)["']""", r.text):
        if ref.startswith("/openapi.json"):
            continue
        assert client.get(ref).status_code == 200, ref


def test_docs_routes_lists_the_schema(client):
    text = client.get("/docs/routes").text
    assert "/specimens/{specimen_id}" in text and "DELETE" in text


def test_plotly_is_served_from_the_installed_package(client):
    r = client.get("/vendor/plotly.min.js")
    assert r.status_code == 200
    assert "javascript" in r.headers["content-type"]
    assert len(r.content) > 1_000_000


def test_root_redirects_to_ui(client):
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/ui"


def test_unknown_route_and_method_use_the_error_shape(client, h):
    h.assert_error(client.get("/nope"), 404)
    h.assert_error(client.put("/health"), 405)


def test_validation_errors_are_422_naming_the_field(client, h):
    h.assert_error(client.get("/specimens", params={"limit": 0}), 422, "limit")
    h.assert_error(client.get("/fits/0"), 422, "fit_id")


def test_settings_from_environment(monkeypatch):
    from api.settings import load_api_settings

    monkeypatch.setenv("SHAPELIB_API_KEY", "k1")
    monkeypatch.setenv("SHAPELIB_API_KEY_READS", "1")
    monkeypatch.setenv("SHAPELIB_MAX_UPLOAD_MB", "2.5")
    s = load_api_settings()
    assert s.key() == "k1" and s.api_key_reads and s.max_upload_bytes == 2_500_000
    assert s.host == "127.0.0.1"
    assert "k1" not in repr(s)
    monkeypatch.setenv("SHAPELIB_API_KEY", "")
    assert load_api_settings().key() is None


def test_serve_command_is_registered_with_help():
    from click.testing import CliRunner

    import api.cli  # noqa: F401
    from api.cli import serve_cmds  # noqa: F401
    from api.cli.common import cli

    out = CliRunner().invoke(cli, ["serve", "--help"])
    assert out.exit_code == 0
    for opt in ("--host", "--port", "--db", "--workers"):
        assert opt in out.output


def test_serve_workers_refuses_an_in_memory_database():
    from click.testing import CliRunner

    import api.cli  # noqa: F401
    from api.cli.common import cli

    out = CliRunner().invoke(cli, ["serve", "--db", "sqlite://", "--workers", "2"])
    assert out.exit_code != 0 and "in-memory database" in out.output
    assert "Traceback" not in out.output


def _serve_two_workers(tmp_path, **env_extra):
    """``shapelib serve --workers 2`` as a real subprocess on a free loopback port, clean env:
    ``(process, port)``."""
    import os
    import socket
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPELIB_")}
    env["PYTHONPATH"] = str(repo)
    env.update(env_extra)
    proc = subprocess.Popen(
        [sys.executable, "-c", "from api.cli import main; main()", "serve", "--db",
         str(tmp_path / "w.db"), "--port", str(port), "--workers", "2",
         "--log-level", "warning"], env=env, cwd=str(repo))
    return proc, port


@pytest.mark.slow
def test_serve_with_two_workers_answers(tmp_path):
    """``shapelib serve --workers 2`` (a real subprocess on loopback) serves the API."""
    import time
    from pathlib import Path

    import httpx

    proc, port = _serve_two_workers(tmp_path)
    try:
        deadline = time.monotonic() + 180  # three interpreters start (slow on busy cores)
        while True:
            assert proc.poll() is None, "the server exited"
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/specimens", timeout=2)
                if r.status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.2)
        assert r.json()["specimens"] == []
        workers = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
        if workers.exists():  # Linux: the supervisor and its two worker processes
            assert len(workers.read_text().split()) >= 2
    finally:
        proc.terminate()
        proc.wait(30)


def _worker_pids(pid: int) -> list[int]:
    from pathlib import Path

    f = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in f.read_text().split()] if f.exists() else []


def _fd_targets(pid: int) -> list[str]:
    import contextlib
    import os

    out = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):  # closed since the listing
            out.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
    return out


@pytest.mark.slow
@pytest.mark.skipif(not __import__("os").path.exists("/proc/net/tcp"), reason="needs Linux /proc")
def test_serve_workers_share_keep_alive_connections_evenly(tmp_path):
    """16 clients connecting at once to ``serve --workers 2`` end up about 8 and 8 (they were
    11/5 in two of three trials before the accept board); the board file goes with the server."""
    import asyncio
    import collections
    import glob
    import time
    from pathlib import Path

    proc, port = _serve_two_workers(tmp_path, TMPDIR=str(tmp_path))
    try:
        deadline = time.monotonic() + 180
        while True:  # both workers up, each holding the board
            assert proc.poll() is None, "the server exited"
            kids = _worker_pids(proc.pid)
            boards = [k for k in kids
                      if any(t.endswith(".board") for t in _fd_targets(k))]
            if len(boards) >= 2:
                break
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.2)
        import httpx

        while True:  # and answering
            try:
                if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "the server did not answer"
            time.sleep(0.2)
        time.sleep(1.0)  # let the other worker finish starting too

        async def connect():
            r, w = await asyncio.open_connection("127.0.0.1", port)
            w.write(b"GET /health HTTP/1.1\r\nHost: t\r\n\r\n")
            await w.drain()
            assert (await r.readline()).startswith(b"HTTP/1.1 200")
            return r, w

        async def spread():
            conns = await asyncio.gather(*[connect() for _ in range(16)])
            inode_of = {}
            for kid in boards:
                for t in _fd_targets(kid):
                    if t.startswith("socket:["):
                        inode_of[t[8:-1]] = kid
            per = collections.Counter()
            for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
                f = line.split()
                if int(f[1].split(":")[1], 16) == port and f[3] == "01" and f[9] in inode_of:
                    per[inode_of[f[9]]] += 1
            for _, w in conns:
                w.close()
            return per

        per = asyncio.run(spread())
        assert sum(per.values()) == 16, per
        assert max(per.values()) <= 10 and len(per) == 2, per
    finally:
        proc.terminate()
        proc.wait(30)
    assert glob.glob(str(tmp_path / "shapelib-accept-*")) == []


def test_internal_errors_are_500_in_the_error_shape(make_client, h, monkeypatch):
    c = make_client()
    c2 = type(c)(c.app, raise_server_exceptions=False)
    monkeypatch.setattr(c.app.state.services.library, "spaces",
                        lambda: (_ for _ in ()).throw(RuntimeError("boom")))
    err = h.assert_error(c2.get("/spaces"), 500)
    assert "boom" not in err["message"]
