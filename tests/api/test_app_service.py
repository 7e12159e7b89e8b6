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


def _serve_two_workers(tmp_path):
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


def test_internal_errors_are_500_in_the_error_shape(make_client, h, monkeypatch):
    c = make_client()
    c2 = type(c)(c.app, raise_server_exceptions=False)
    monkeypatch.setattr(c.app.state.services.library, "spaces",
                        lambda: (_ for _ in ()).throw(RuntimeError("boom")))
    err = h.assert_error(c2.get("/spaces"), 500)
    assert "boom" not in err["message"]
