"""Issue 17 over HTTP: decoded-size bombs, parse errors, overflowing ids, deep or non-finite
JSON, repeated form fields and fit budgets are 4xx that store nothing; fits run outside the
write lock in child processes that are stopped at the time limit and with the app."""

from __future__ import annotations

import json
import struct
import threading
import time
from typing import Any

import pytest
import trimesh

pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")

from click.testing import CliRunner  # noqa: E402

from api.cli import cli  # noqa: E402


def n_specimens(client: Any) -> int:
    r = client.get("/specimens", params={"limit": 1000})
    assert r.status_code == 200, r.text
    return len(r.json()["specimens"])


def glb_bomb(n: int) -> bytes:
    """A GLB whose scene draws one 642-vertex sphere from ``n`` nodes (the issue's file)."""
    data = bytes(trimesh.creation.icosphere(subdivisions=3).export(file_type="glb"))
    (k,) = struct.unpack_from("<I", data, 12)
    g = json.loads(data[20:20 + k])
    g["nodes"] = [{"mesh": 0, "translation": [i, 0, 0]} for i in range(n)]
    g["scenes"] = [{"nodes": list(range(n))}]
    js = json.dumps(g).encode()
    js += b" " * (-len(js) % 4)
    rest = data[20 + k:]
    chunks = struct.pack("<I4s", len(js), b"JSON") + js + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


GLB_5000 = glb_bomb(5000)
GLB_200000 = glb_bomb(200_000)  # 10 MB
JUNK_PLY = (b"ply\nformat binary_little_endian 1.0\nelement junk 1\nelement vertex 4\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n"
            + b"\0" * 48)


@pytest.mark.parametrize("route", ["/specimens", "/search"])
@pytest.mark.parametrize("case", ["glb-5000", "glb-200000", "junk-ply"])
def test_bombs_and_parse_errors_are_fast_4xx(h: Any, make_client: Any, route: str,
                                             case: str) -> None:
    client = make_client(api_key="k")  # /search needs no key, /specimens does
    headers = {"X-API-Key": "k"} if route == "/specimens" else {}
    if route == "/search":  # a stored fit, so that the search gets to the file
        h.upload(client, "ref", h.cloud(1, n=300), headers={"X-API-Key": "k"})
    before = n_specimens(client)
    name, data = {"glb-5000": ("b.glb", GLB_5000), "glb-200000": ("b.glb", GLB_200000),
                  "junk-ply": ("j.ply", JUNK_PLY)}[case]
    t0 = time.process_time()  # client and server: the app runs in this process
    r = client.post(route, files={"file": (name, data)}, headers=headers)
    dt = time.process_time() - t0
    assert r.status_code in (413, 415), r.text
    h.assert_error(r, r.status_code)
    assert dt < 1.0, dt
    assert n_specimens(client) == before


def test_out_of_range_ids_are_422(h: Any, client: Any) -> None:
    for url in ("/fits?specimen_id=9223372036854775808", "/fits?after=9223372036854775808",
                "/specimens/9223372036854775808", "/search?fit_id=99999999999999999999"):
        h.assert_error(client.get(url), 422)


@pytest.mark.parametrize("field,value,words", [
    ("meta", '{"a": ' + "[" * 5000 + "]" * 5000 + "}", ("nested",)),
    ("options", '{"a": ' + "[" * 5000 + "]" * 5000 + "}", ("nested",)),
    ("meta", '{"a": NaN}', ("NaN",)),
    ("meta", '{"a": 1e999}', ("overflows",)),
    ("options", '{"optimizer": "ga", "generations": 1000000, "population": 1000000}',
     ("population",)),
    ("options", '{"optimizer": "ga", "generations": 3000, "population": 100}',
     ("300,000", "evaluations")),
    ("options", '{"max_nfev": 100000000}', ("max_nfev",)),
    ("options", '{"control_points": [1, 10000]}', ("control_points",)),
])
def test_bad_json_fields_are_422(h: Any, client: Any, field: str, value: str,
                                 words: tuple[str, ...]) -> None:
    pts = h.cloud(2, n=300)
    r = client.post("/specimens", files={"file": ("a.xyz", h.xyz_bytes(pts))},
                    data={field: value})
    h.assert_error(r, 422, *words)
    assert n_specimens(client) == 0


def test_two_files_in_one_field_are_422(h: Any, client: Any) -> None:
    a, b = h.xyz_bytes(h.cloud(3, n=300)), h.xyz_bytes(h.cloud(4, n=300))
    r = client.post("/specimens", files=[("file", ("a.xyz", a)), ("file", ("b.xyz", b))])
    h.assert_error(r, 422, "file", "more than once")
    r = client.post("/specimens", files={"file": ("a.xyz", a)},
                    data={"name": ["x", "y"]})
    h.assert_error(r, 422, "name", "more than once")
    assert n_specimens(client) == 0


# a GA fit of ~5 s of one core, inside the option budgets
SLOW_GA = json.dumps({"optimizer": "ga", "population": 2000, "generations": 100})


def test_fit_over_the_time_limit_is_stopped(h: Any, make_client: Any) -> None:
    client = make_client()
    pts = h.cloud(5, n=600)
    h.upload(client, "warm", h.cloud(6, n=300))  # starts the forkserver and a fit worker
    client.app.state.services.library.fits.timeout_s = 2.0  # (the warm-up is not timed)
    t0 = time.perf_counter()
    r = client.post("/specimens", files={"file": ("slow.xyz", h.xyz_bytes(pts))},
                    data={"options": SLOW_GA})
    dt = time.perf_counter() - t0
    h.assert_error(r, 422, "time limit of 2 s")
    assert 2.0 <= dt < 4.0, dt
    assert n_specimens(client) == 1
    assert client.app.state.services.library.fits._live == set()


def test_a_long_fit_does_not_block_writes(h: Any, make_client: Any) -> None:
    client = make_client()
    h.upload(client, "first", h.cloud(7, n=300))
    sid = client.get("/specimens").json()["specimens"][0]["id"]
    slow: dict[str, Any] = {}

    def long_upload() -> None:
        slow["r"] = client.post("/specimens", data={"options": SLOW_GA},
                                files={"file": ("slow.xyz", h.xyz_bytes(h.cloud(8, n=600)))})

    t = threading.Thread(target=long_upload)
    t.start()
    lib = client.app.state.services.library
    deadline = time.monotonic() + 30
    while not any(p.pid for p in lib.fits._live) and time.monotonic() < deadline:
        time.sleep(0.01)  # until the slow fit's child has started
    assert lib.fits._live, "the slow fit never started"
    t0 = time.perf_counter()
    r = client.delete(f"/specimens/{sid}")
    assert r.status_code == 200, r.text
    dt = time.perf_counter() - t0
    still = bool(lib.fits._live)
    t.join(60)
    assert still, "the slow fit ended before the delete: the test proves nothing"
    assert dt < 1.0, f"the delete waited {dt:.1f} s for the fit"
    assert slow["r"].status_code == 201, slow["r"].text


def test_closing_the_app_kills_running_fits(h: Any, make_client: Any) -> None:
    client = make_client()
    lib = client.app.state.services.library
    out: dict[str, Any] = {}

    def long_upload() -> None:
        out["r"] = client.post("/specimens", data={"options": SLOW_GA},
                               files={"file": ("slow.xyz", h.xyz_bytes(h.cloud(9, n=600)))})

    t = threading.Thread(target=long_upload)
    t.start()
    deadline = time.monotonic() + 30
    while not any(p.pid for p in lib.fits._live) and time.monotonic() < deadline:
        time.sleep(0.01)  # until the child has started
    procs = list(lib.fits._live)
    assert procs and procs[0].is_alive()
    t0 = time.perf_counter()
    lib.fits.close()
    t.join(10)
    assert not t.is_alive() and time.perf_counter() - t0 < 2.0
    assert all(not p.is_alive() for p in procs)
    h.assert_error(out["r"], 503, "shutting down")
    assert n_specimens(client) == 0


def test_cli_fit_of_a_junk_ply_is_one_error_line(tmp_path: Any) -> None:
    p = tmp_path / "junk.ply"
    p.write_bytes(JUNK_PLY)
    res = CliRunner().invoke(cli, ["fit", str(p)])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "no properties" in lines[0]


def test_disk_full_is_507_and_stores_nothing(h: Any, make_client: Any) -> None:
    from sqlalchemy import event, text

    client = make_client()
    h.upload(client, "first", h.cloud(10, n=300))
    engine = client.app.state.services.library.writer.engine
    with engine.connect() as c:
        pages = int(c.execute(text("PRAGMA page_count")).scalar_one())
    event.listen(engine, "connect",
                 lambda conn, _r: conn.execute(f"PRAGMA max_page_count = {pages}"))
    engine.dispose()
    r = client.post("/specimens", files={"file": ("big.xyz", h.xyz_bytes(h.cloud(11, n=5000)))})
    h.assert_error(r, 507, "disk is full")
    assert n_specimens(client) == 1


def test_key_is_checked_before_the_body_is_read(h: Any, make_client: Any) -> None:
    """No key: 401 without the server reading the (never-ending) upload.  Driven at the ASGI
    level: the test client would read the whole body before the app sees it."""
    import asyncio

    client = make_client(api_key="k")
    pulled = {"n": 0}
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        pulled["n"] += 1
        return {"type": "http.request", "body": b"\0" * 65536, "more_body": True}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": "/specimens", "raw_path": b"/specimens",
             "root_path": "", "query_string": b"", "server": ("test", 80),
             "client": ("c", 1), "headers": [(b"content-type", b"multipart/form-data; boundary=x"),
                                             (b"transfer-encoding", b"chunked")]}
    asyncio.run(asyncio.wait_for(client.app(scope, receive, send), 5))
    assert sent[0]["status"] == 401 and pulled["n"] == 0
    assert json.loads(sent[1]["body"])["error"]["status"] == 401
    # a read route with a body still works without the key
    h.upload(client, "ok", h.cloud(12, n=300), headers={"X-API-Key": "k"})
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(13, n=300)))})
    assert r.status_code == 200, r.text
    h.assert_error(client.post("/specimens", files={"file": ("q.xyz", b"1 2 3\n")}), 401)


def test_a_stalled_body_is_408(h: Any, make_client: Any) -> None:
    """A body that stops arriving is answered 408 after the body timeout (ASGI level: the
    test client sends whole bodies)."""
    import asyncio

    client = make_client(body_timeout_s=0.3)
    calls = {"n": 0}
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        calls["n"] += 1
        if calls["n"] == 1:
            return {"type": "http.request", "body": b"--x\r\n", "more_body": True}
        await asyncio.sleep(30)  # the client stalls
        return {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": "/specimens", "raw_path": b"/specimens",
             "root_path": "", "query_string": b"", "server": ("test", 80),
             "client": ("c", 1), "headers": [(b"content-type", b"multipart/form-data; boundary=x"),
                                             (b"transfer-encoding", b"chunked")]}
    t0 = time.perf_counter()
    asyncio.run(asyncio.wait_for(client.app(scope, receive, send), 10))
    assert time.perf_counter() - t0 < 3.0
    assert sent[0]["status"] == 408, sent
    assert "stalled" in json.loads(sent[1]["body"])["error"]["message"]
    assert n_specimens(client) == 0


def test_api_key_argument_warns(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--api-key`` is visible in ``ps``: the server says so (the environment is quiet)."""
    bad_db = str(tmp_path / "missing" / "x.db")  # fails before serving
    res = CliRunner().invoke(cli, ["serve", "--api-key", "k", "--db", bad_db])
    assert "process list" in res.stderr and res.exit_code == 1
    monkeypatch.setenv("SHAPELIB_API_KEY", "k")
    res = CliRunner().invoke(cli, ["serve", "--db", bad_db])
    assert "process list" not in res.stderr and res.exit_code == 1
