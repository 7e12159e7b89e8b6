"""Server CPU per ``GET /search`` through the whole ASGI app, in process, on one pinned core.

Run from the repository root::

    python tests/bench/bench_api_cpu.py [--db PATH] [--fits N] [--requests 2000] [--rounds 5]

No network and no load generator: each request is one call of the app (middleware, routing,
FastAPI's dependency solving and validation, the search, the JSON response), so the number
is what a search costs a server worker, steadier than ``bench_api.py``'s latencies on a shared
machine.  ``--db`` reuses a database filled by ``bench_api.py --keep DIR`` (``DIR/api.db``);
without it one of ``--fits`` synthetic fits is built first.  Prints the CPU ms per search of
each round and writes ``tests/bench/results/api_cpu.json``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import pin_one_core, write_json  # noqa: E402


def _scope(query: bytes) -> dict[str, Any]:
    return {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
            "method": "GET", "scheme": "http", "path": "/search", "raw_path": b"/search",
            "query_string": query, "root_path": "", "headers": [(b"host", b"bench")],
            "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 80)}


async def _call(app: Any, query: bytes) -> int:
    status = 0

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: dict[str, Any]) -> None:
        nonlocal status
        if message["type"] == "http.response.start":
            status = message["status"]

    await app(_scope(query), receive, send)
    return status


async def _measure(app: Any, n_fits: int, *, requests: int, rounds: int,
                   label: str | None) -> list[float]:
    """CPU ms per search of each round (after 300 warm-up searches)."""
    rng = np.random.default_rng(0)
    tail = f"&label={label}" if label else ""
    queries = [f"fit_id={int(i)}&k=10{tail}".encode()
               for i in rng.integers(1, n_fits, requests)]
    for q in queries[:300]:  # the index file, the label's id set
        if await _call(app, q) != 200:
            raise RuntimeError(f"GET /search?{q.decode()} failed")
    out = []
    for _ in range(rounds):
        t = time.process_time()
        for q in queries:
            if await _call(app, q) != 200:
                raise RuntimeError(f"GET /search?{q.decode()} failed")
        out.append((time.process_time() - t) / requests * 1e3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, default=None, help="a database from bench_api.py --keep")
    ap.add_argument("--fits", type=int, default=100_000)
    ap.add_argument("--requests", type=int, default=2000, help="searches per round")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    pinned = pin_one_core()
    from api.app import close_services, create_app
    from api.settings import ApiSettings

    with tempfile.TemporaryDirectory(prefix="bench-api-cpu-") as t:
        db = args.db
        if db is None:
            from bench_api import fill

            db = Path(t) / "api.db"
            fill(db, args.fits)
        app = create_app(ApiSettings(db=str(db)))
        try:
            res = {}
            for label in (None, "even"):
                rounds = asyncio.run(_measure(app, args.fits, requests=args.requests,
                                              rounds=args.rounds, label=label))
                key = "get_search" if label is None else "get_search_label"
                res[key] = {"cpu_ms_per_search": rounds, "min": min(rounds),
                            "median": float(np.median(rounds))}
                print(f"{key}: CPU ms per search min {min(rounds):.3f} median "
                      f"{np.median(rounds):.3f} (rounds "
                      + " ".join(f"{r:.3f}" for r in rounds) + ")", flush=True)
        finally:
            close_services(app.state.services)
    out = write_json("api_cpu", {"setup": {"db": str(args.db) if args.db else None,
                                           "fits": args.fits, "requests": args.requests,
                                           "rounds": args.rounds, "pinned": pinned},
                                 "results": res})
    print(f"wrote {out.relative_to(REPO)}")


if __name__ == "__main__":
    main()
