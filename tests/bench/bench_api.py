"""Benchmark of the HTTP API (issue 6): search latency at 100,000 stored fits under load.

Run from the repository root::

    python tests/bench/bench_api.py [--quick] [--fits N] [--clients 16] [--seconds 10]

The server (uvicorn, one process) and the load generator (httpx, asyncio) both run on this
machine and talk over loopback only; every loop is bounded by a request count and a duration.
Synthetic signatures are inserted straight through the index layer's models (as in
``bench_index.py``).  Prints a table and writes ``tests/bench/results/api.json``.

Targets: ``GET /search?fit_id`` p50 <= 10 ms and p99 <= 50 ms with 16 concurrent clients, no
errors; ``POST /search`` with a 4,000-point file p50 <= 100 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import httpx  # noqa: E402
from _common import free_port, machine, start_server, table, wait_up, write_json  # noqa: E402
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
    return {"fits": n_fits, "space": space, "dim": dim, "fill_s": time.perf_counter() - t0}


def stats(lat: list[float], errors: int, wall: float) -> dict[str, Any]:
    a = np.asarray(lat) * 1e3
    return {"requests": len(lat), "errors": errors, "wall_s": wall,
            "rps": len(lat) / wall if wall else 0.0,
            "p50_ms": float(np.percentile(a, 50)) if a.size else float("nan"),
            "p90_ms": float(np.percentile(a, 90)) if a.size else float("nan"),
            "p99_ms": float(np.percentile(a, 99)) if a.size else float("nan"),
            "max_ms": float(a.max()) if a.size else float("nan")}


async def load(base: str, make_request, *, clients: int, max_requests: int,
               seconds: float, interval: float = 0.0) -> dict[str, Any]:
    """``clients`` concurrent loops until ``max_requests`` or ``seconds`` (whichever first).

    ``interval`` > 0: each client starts a request every ``interval`` seconds (paced, open
    loop per client); 0: back to back (closed loop, the server's saturation point).
    """
    lat: list[float] = []
    errors = 0
    issued = 0
    stop = time.monotonic() + seconds
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=base, timeout=30, limits=limits) as c:
        async def worker(w: int) -> None:
            nonlocal errors, issued
            rng = np.random.default_rng(w)
            nxt = time.monotonic() + (rng.uniform(0, interval) if interval else 0.0)
            while issued < max_requests and time.monotonic() < stop:
                if interval:
                    delay = nxt - time.monotonic()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    nxt += interval
                issued += 1
                t = time.perf_counter()
                try:
                    r = await make_request(c, rng)
                    ok = r.status_code == 200
                except httpx.HTTPError:
                    ok = False
                dt = time.perf_counter() - t
                if ok:
                    lat.append(dt)
                else:
                    errors += 1
        t0 = time.perf_counter()
        await asyncio.gather(*(worker(w) for w in range(clients)))
        wall = time.perf_counter() - t0
    return stats(lat, errors, wall)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10,000 fits, short runs")
    ap.add_argument("--fits", type=int, default=None)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=None, help="duration of each load phase")
    args = ap.parse_args()
    n_fits = args.fits or (10_000 if args.quick else 100_000)
    seconds = args.seconds or (4.0 if args.quick else 15.0)
    with tempfile.TemporaryDirectory(prefix="bench-api-") as t:
        db_path = Path(t) / "api.db"
        info = fill(db_path, n_fits)
        port = free_port()
        base = f"http://{HOST}:{port}"
        proc = start_server(db_path, port)
        try:
            wait_up(base, proc)
            t0 = time.perf_counter()
            r = httpx.get(base + "/search", params={"fit_id": 1, "k": 10}, timeout=120)
            r.raise_for_status()
            info["first_search_s"] = time.perf_counter() - t0  # builds the index from SQL
            pts = shapelib.generate("superquadric", size=(1, 0.7, 0.5), eps=(0.6, 1.2),
                                    n=4000, seed=3)
            buf = io.StringIO()
            np.savetxt(buf, pts, fmt="%.8g")
            payload = buf.getvalue().encode()

            async def get_search(c: httpx.AsyncClient, rng: np.random.Generator):
                return await c.get("/search", params={"fit_id": int(rng.integers(1, n_fits)),
                                                      "k": 10})

            async def get_search_label(c: httpx.AsyncClient, rng: np.random.Generator):
                return await c.get("/search", params={"fit_id": int(rng.integers(1, n_fits)),
                                                      "k": 10, "label": "even"})

            async def post_search(c: httpx.AsyncClient, rng: np.random.Generator):
                return await c.post("/search", files={"file": ("q.xyz", payload)},
                                    data={"k": "10"})

            res: dict[str, Any] = {}
            asyncio.run(load(base, get_search, clients=4, max_requests=200, seconds=5))  # warm
            res["get_search_16"] = asyncio.run(load(base, get_search, clients=args.clients,
                                                    max_requests=50_000, seconds=seconds))
            res["get_search_16_paced_20rps"] = asyncio.run(load(
                base, get_search, clients=args.clients, max_requests=50_000, seconds=seconds,
                interval=0.05))
            res["get_search_1"] = asyncio.run(load(base, get_search, clients=1,
                                                   max_requests=2_000, seconds=seconds / 2))
            res["get_search_label_16"] = asyncio.run(load(
                base, get_search_label, clients=args.clients, max_requests=20_000,
                seconds=seconds / 2))
            res["post_search_1"] = asyncio.run(load(base, post_search, clients=1,
                                                    max_requests=300, seconds=seconds))
            res["post_search_16"] = asyncio.run(load(base, post_search, clients=args.clients,
                                                     max_requests=1_000, seconds=seconds))
        finally:
            proc.terminate()
            proc.wait(30)
    g, p = res["get_search_16"], res["post_search_1"]
    gp = res["get_search_16_paced_20rps"]
    checks = [
        {"metric": f"GET /search?fit_id p50, {args.clients} paced clients (20 req/s each)",
         "value": gp["p50_ms"], "target": "<= 10 ms", "ok": gp["p50_ms"] <= 10},
        {"metric": f"GET /search?fit_id p99, {args.clients} paced clients (20 req/s each)",
         "value": gp["p99_ms"], "target": "<= 50 ms", "ok": gp["p99_ms"] <= 50},
        {"metric": f"GET /search?fit_id p50, {args.clients} back-to-back clients, {n_fits:,} fits",
         "value": g["p50_ms"], "target": "<= 10 ms", "ok": g["p50_ms"] <= 10},
        {"metric": f"GET /search?fit_id p99, {args.clients} back-to-back clients",
         "value": g["p99_ms"], "target": "<= 50 ms", "ok": g["p99_ms"] <= 50},
        {"metric": "GET /search errors (all phases)",
         "value": g["errors"] + gp["errors"], "target": "0",
         "ok": g["errors"] + gp["errors"] == 0},
        {"metric": "POST /search p50, 4,000-point file, 1 client", "value": p["p50_ms"],
         "target": "<= 100 ms", "ok": p["p50_ms"] <= 100},
    ]
    rows = [{"phase": k, **v} for k, v in res.items()]
    print(table(rows, ["phase", "requests", "errors", "rps", "p50_ms", "p90_ms", "p99_ms",
                       "max_ms"]))
    print()
    print(table(checks, ["metric", "value", "target", "ok"]))
    out = write_json("api", {"setup": {**info, "clients": args.clients, "seconds": seconds,
                                       "server": "uvicorn, 1 process", "machine": machine()},
                             "phases": res, "checks": checks})
    print(f"\nwrote {out.relative_to(REPO)}")


if __name__ == "__main__":
    main()
