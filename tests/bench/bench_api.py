"""Benchmark of the HTTP API (issue 6): search latency at 100,000 stored fits under load.

Run from the repository root::

    python tests/bench/bench_api.py [--quick] [--fits N] [--clients 16] [--seconds 10]
                                    [--workers 2]

The server is started exactly as ``shapelib serve --workers N`` starts it; it and the load
generator run on this machine and talk over loopback only; every loop is bounded by a request
count and a duration.  The load generator is lean on purpose (it shares the two cores with the
server): each client is one keep-alive HTTP/1.1 connection driven by asyncio streams (uvloop
when installed), sending a request, reading the response (status line, ``content-length``,
body) and only then the next one -- a closed loop, so ``clients`` requests are in flight at
any moment.  A response counts as an error unless it is a 200 whose body is the JSON object
the route returns.  Synthetic signatures are inserted straight through the index layer's
models (as in ``bench_index.py``) and the index file is built before the server starts, as
ingest leaves it.  Prints a table and writes ``tests/bench/results/api.json`` with the load
average before and after.

Targets: ``GET /search?fit_id`` p50 <= 10 ms and p99 <= 50 ms with 16 concurrent clients, no
errors; ``POST /search`` with a 4,000-point file p50 <= 100 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import os
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import httpx  # noqa: E402
from _common import (  # noqa: E402
    free_port,
    machine,
    process_cpu_s,
    start_serve,
    table,
    wait_up,
    write_json,
)
from sqlalchemy import insert  # noqa: E402

import shapelib  # noqa: E402
from index import ShapeDB  # noqa: E402
from index.codec import signature_bytes  # noqa: E402
from index.db import write_session  # noqa: E402
from index.models import Experiment, Scan, Specimen, utcnow  # noqa: E402
from index.sync import bump_state  # noqa: E402

HOST = "127.0.0.1"  # loopback only


def fill(db_path: Path, n_fits: int, seed: int = 1) -> dict[str, Any]:
    """Insert ``n_fits`` synthetic fits (random signatures) of the real 3D space."""
    spaces = shapelib.signature_spaces()
    space = "superquadric-3d-v1" if "superquadric-3d-v1" in spaces else sorted(spaces)[0]
    dim, version = int(spaces[space]["dim"]), int(spaces[space].get("version", 1))
    rng = np.random.default_rng(seed)
    vecs = rng.standard_normal((n_fits, dim)).astype(np.float32)
    now = utcnow()
    t0 = time.perf_counter()
    with ShapeDB(db_path) as db, write_session(db.engine) as s:
        specs = [Specimen(name=f"synthetic-{j}", label="even" if j % 2 == 0 else "odd",
                          meta={}) for j in range(100)]
        s.add_all(specs)
        s.flush()
        scans = [Scan(specimen_id=sp.id, sha256=f"{j:064x}", n_points=1, dim=3,
                      source_name=None, source_format=None, sampling={"n_samples": 4096,
                                                                      "seed": 0},
                      info={}, points_codec="zlib-f8le", points=b"")
                 for j, sp in enumerate(specs)]
        s.add_all(scans)
        s.flush()
        rows = [{"uid": uuid.uuid4().hex, "scan_id": scans[i % 100].id, "model": "superquadric",
                 "dedup_key": f"k{i}", "fit_kwargs": {"model": "superquadric", "seed": 0},
                 "config": {}, "seed": 0, "versions": {}, "host": "bench", "started_at": now,
                 "finished_at": now, "runtime_s": 0.0, "nfev": 0, "status": "ok",
                 "success": True, "message": "", "params": {}, "eof": 0.0, "metrics": {},
                 "signature": signature_bytes(v), "signature_space": space,
                 "signature_version": version, "signature_dim": dim, "created_at": now}
                for i, v in enumerate(vecs)]
        for i in range(0, n_fits, 10_000):
            s.execute(insert(Experiment), rows[i:i + 10_000])
        bump_state(s, space=space, dim=dim, version=version, count=n_fits)
    fill_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ShapeDB(db_path) as db:  # the index file, as an ingest leaves it
        vi = db.index.get(space)
        kind = vi.index_type
    return {"fits": n_fits, "space": space, "dim": dim, "fill_s": fill_s,
            "index_type": kind, "index_build_s": time.perf_counter() - t0}


def stats(lat: list[float], errors: int, wall: float) -> dict[str, Any]:
    a = np.asarray(lat) * 1e3
    return {"requests": len(lat), "errors": errors, "wall_s": wall,
            "rps": len(lat) / wall if wall else 0.0,
            "p50_ms": float(np.percentile(a, 50)) if a.size else float("nan"),
            "p90_ms": float(np.percentile(a, 90)) if a.size else float("nan"),
            "p99_ms": float(np.percentile(a, 99)) if a.size else float("nan"),
            "max_ms": float(a.max()) if a.size else float("nan")}


Request = Callable[[np.random.Generator], bytes]


async def _exchange(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                    request: bytes) -> tuple[int, bytes]:
    """Send one request on a keep-alive connection; ``(status, body)`` of the response."""
    writer.write(request)
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head[9:12])
    length = 0
    for line in head.split(b"\r\n")[1:]:
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
            break
    body = await reader.readexactly(length) if length else b""
    return status, body


async def load(make_request: Request, *, port: int, clients: int, max_requests: int,
               seconds: float, interval: float = 0.0, cpu_pid: int | None = None,
               timeout: float = 30.0) -> dict[str, Any]:
    """``clients`` concurrent connections until ``max_requests`` or ``seconds``.

    ``interval`` > 0: each client starts a request every ``interval`` seconds (paced);
    0: back to back (closed loop).  Latency is from writing the request to the last byte of
    the response.
    """
    lat: list[float] = []
    errors = 0
    issued = 0
    stop = time.monotonic() + seconds

    async def client(w: int) -> None:
        nonlocal errors, issued
        rng = np.random.default_rng(w)
        reader, writer = await asyncio.open_connection(HOST, port)
        nxt = time.monotonic() + (rng.uniform(0, interval) if interval else 0.0)
        try:
            while issued < max_requests and time.monotonic() < stop:
                if interval:
                    delay = nxt - time.monotonic()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    nxt += interval
                issued += 1
                req = make_request(rng)
                t = time.perf_counter()
                try:
                    status, body = await asyncio.wait_for(_exchange(reader, writer, req),
                                                          timeout)
                    ok = status == 200 and body[:1] == b"{" and body[-1:] == b"}"
                except (TimeoutError, OSError, asyncio.IncompleteReadError, ValueError):
                    ok = False
                dt = time.perf_counter() - t
                if ok:
                    lat.append(dt)
                else:
                    errors += 1
                    writer.close()
                    reader, writer = await asyncio.open_connection(HOST, port)
        finally:
            writer.close()

    cpu0 = process_cpu_s(cpu_pid) if cpu_pid else None
    t0 = time.perf_counter()
    await asyncio.gather(*(client(w) for w in range(clients)))
    wall = time.perf_counter() - t0
    out = stats(lat, errors, wall)
    cpu1 = process_cpu_s(cpu_pid) if cpu_pid else None
    if cpu0 is not None and cpu1 is not None and lat:
        out["server_cpu_ms_per_req"] = (cpu1 - cpu0) * 1e3 / (len(lat) + errors)
    return out


def _run(coro: Any) -> Any:
    try:
        import uvloop
    except ImportError:
        return asyncio.run(coro)
    return uvloop.run(coro)


def get_request(n_fits: int, label: str | None = None) -> Request:
    tail = f"&label={label}" if label else ""

    def make(rng: np.random.Generator) -> bytes:
        fid = int(rng.integers(1, n_fits))
        return (f"GET /search?fit_id={fid}&k=10{tail} HTTP/1.1\r\nHost: {HOST}\r\n\r\n"
                .encode())
    return make


def post_request(payload: bytes) -> Request:
    boundary = uuid.uuid4().hex
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"k\"\r\n\r\n10\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
            f"filename=\"q.xyz\"\r\nContent-Type: application/octet-stream\r\n\r\n"
            ).encode() + payload + f"\r\n--{boundary}--\r\n".encode()
    req = (f"POST /search HTTP/1.1\r\nHost: {HOST}\r\nContent-Type: multipart/form-data; "
           f"boundary={boundary}\r\nContent-Length: {len(body)}\r\n\r\n").encode() + body

    def make(rng: np.random.Generator) -> bytes:
        return req
    return make


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10,000 fits, short runs")
    ap.add_argument("--fits", type=int, default=None)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=None, help="duration of each load phase")
    ap.add_argument("--workers", type=int, default=2,
                    help="shapelib serve --workers (default 2, one per core here)")
    ap.add_argument("--db", type=Path, default=None,
                    help="reuse this filled database (made by an earlier run with --keep)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the filled database here")
    args = ap.parse_args()
    n_fits = args.fits or (10_000 if args.quick else 100_000)
    seconds = args.seconds or (4.0 if args.quick else 15.0)
    with tempfile.TemporaryDirectory(prefix="bench-api-") as t:
        db_path = args.db or (args.keep or Path(t)) / "api.db"
        if args.db is None:
            info = fill(db_path, n_fits)
        else:
            info = {"fits": n_fits, "reused_db": str(db_path)}
        port = free_port()
        base = f"http://{HOST}:{port}"
        load_before = os.getloadavg()
        proc = start_serve(db_path, port, workers=args.workers)
        try:
            wait_up(base, proc)
            t0 = time.perf_counter()
            r = httpx.get(base + "/search", params={"fit_id": 1, "k": 10}, timeout=300)
            r.raise_for_status()
            info["first_search_s"] = time.perf_counter() - t0  # loads the index file
            pts = shapelib.generate("superquadric", size=(1, 0.7, 0.5), eps=(0.6, 1.2),
                                    n=4000, seed=3)
            buf = io.StringIO()
            np.savetxt(buf, pts, fmt="%.8g")
            get, post = get_request(n_fits), post_request(buf.getvalue().encode())
            get_label = get_request(n_fits, label="even")

            def phase(make: Request, clients: int, n: int, secs: float,
                      interval: float = 0.0, timeout: float = 30.0) -> dict[str, Any]:
                return _run(load(make, port=port, clients=clients, max_requests=n,
                                 seconds=secs, interval=interval, cpu_pid=proc.pid,
                                 timeout=timeout))

            res: dict[str, Any] = {}
            phase(get, 16, 400, 30)  # warm: every worker loads the index file
            res["get_search_16"] = phase(get, args.clients, 200_000, seconds)
            res["get_search_16_paced_20rps"] = phase(get, args.clients, 50_000, seconds,
                                                     interval=0.05)
            res["get_search_1"] = phase(get, 1, 20_000, seconds / 2)
            phase(get_label, 2, 4, 60, timeout=120)  # warm: each worker's label id set
            res["get_search_label_16"] = phase(get_label, args.clients, 100_000, seconds / 2)
            # warm: each worker's first fit loads (or, after a change, compiles) the kernels
            phase(post, 2, 6, 600, timeout=600)
            res["post_search_1"] = phase(post, 1, 300, seconds)
            res["post_search_16"] = phase(post, args.clients, 1_000, seconds)
        finally:
            proc.terminate()
            proc.wait(60)
    load_after = os.getloadavg()
    g, p = res["get_search_16"], res["post_search_1"]
    gp = res["get_search_16_paced_20rps"]
    n_err = sum(v["errors"] for k, v in res.items() if k.startswith("get"))
    checks = [
        {"metric": f"GET /search?fit_id p50, {args.clients} back-to-back clients, {n_fits:,} fits",
         "value": g["p50_ms"], "target": "<= 10 ms", "ok": g["p50_ms"] <= 10},
        {"metric": f"GET /search?fit_id p99, {args.clients} back-to-back clients",
         "value": g["p99_ms"], "target": "<= 50 ms", "ok": g["p99_ms"] <= 50},
        {"metric": f"GET /search?fit_id p50, {args.clients} paced clients (20 req/s each)",
         "value": gp["p50_ms"], "target": "<= 10 ms", "ok": gp["p50_ms"] <= 10},
        {"metric": f"GET /search?fit_id p99, {args.clients} paced clients (20 req/s each)",
         "value": gp["p99_ms"], "target": "<= 50 ms", "ok": gp["p99_ms"] <= 50},
        {"metric": "GET /search errors (all phases)", "value": n_err, "target": "0",
         "ok": n_err == 0},
        {"metric": "POST /search p50, 4,000-point file, 1 client", "value": p["p50_ms"],
         "target": "<= 100 ms", "ok": p["p50_ms"] <= 100},
    ]
    rows = [{"phase": k, **v} for k, v in res.items()]
    print(table(rows, ["phase", "requests", "errors", "rps", "p50_ms", "p90_ms", "p99_ms",
                       "max_ms", "server_cpu_ms_per_req"]))
    print()
    print(table(checks, ["metric", "value", "target", "ok"]))
    print(f"\nload average before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    out = write_json("api", {"setup": {**info, "clients": args.clients, "seconds": seconds,
                                       "server": f"shapelib serve --workers {args.workers}",
                                       "load_before": load_before, "load_after": load_after,
                                       "machine": machine()},
                             "phases": res, "checks": checks})
    print(f"wrote {out.relative_to(REPO)}")


if __name__ == "__main__":
    main()
