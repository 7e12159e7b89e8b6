"""Where the server's CPU goes under issue 17's load, per route and per process role, A/B.

Run from the repository root::

    OMP_NUM_THREADS=1 python tests/bench/profile_load.py [--base /tmp/base-checkout]
        [--rounds 2] [--specimens 100] [--workers 2] [--mix-seconds 20] [--spy]

For each round and each checkout (this one, and ``--base`` when given, interleaved in the
same minutes: ``new, base, base, new, ...``), ``shapelib serve --workers N`` of that
checkout serves a temporary database seeded with ``--specimens`` distinct real scans (PSB
models as XYZ, as ``bench_load.py --mix issue17``).  Then, one route at a time, a fixed
number of requests at a small concurrency, and the CPU seconds of the server's processes
are read before and after (psutil), split by role:

* ``server``: the serving processes (uvicorn's supervisor and workers: HTTP, multipart and
  file parsing, SQLite writes, index syncs and searches, JSON);
* ``fit``: the fit workers and their forkservers (fit, signature, their pipes).

``first POST /search`` is the first query fit of each server process on its own (one-time
costs a process pays mid-load).  Then ``--mix-seconds`` of the issue17 mix (32 clients)
gives the CPU per stored upload of everything the mix does, and the latencies (noisy on a
shared machine: the CPU figures are the comparable ones).  ``--spy`` also samples the
serving processes (not the fit workers) with py-spy during the mix and keeps the functions
with the most samples.

Prints a table and writes ``results/profile_load.json``; ``--render`` only rewrites the
generated section of docs/reliability.md from it.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))

import httpx  # noqa: E402
from _common import HOST, free_port, table, wait_up, write_json  # noqa: E402
from bench_load import MIXES, Shapes, role_cpu_s, run_load, seed_library  # noqa: E402

#: (route, requests, concurrency) of the per-route phase.
ROUTES = (("POST /specimens", 40, 4), ("GET /search", 400, 8), ("POST /search", 20, 2),
          ("GET /specimens", 100, 4))
DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- profile-load:begin (profile_load.py) -->", "<!-- profile-load:end -->"


def start(repo: Path, db: Path, port: int, workers: int) -> subprocess.Popen[bytes]:
    """``shapelib serve`` of the checkout ``repo`` (its code on PYTHONPATH), clean env."""
    code = "import sys; from api.cli import main; sys.argv[0] = 'shapelib'; main()"
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPELIB_")}
    env["PYTHONPATH"] = str(repo)
    return subprocess.Popen([sys.executable, "-c", code, "serve", "--db", str(db), "--host",
                             HOST, "--port", str(port), "--workers", str(workers),
                             "--log-level", "warning"], env=env, cwd=str(repo))


def server_pids(pid: int) -> list[int]:
    """The serving processes of the tree (not forkservers, fit workers or trackers)."""
    import psutil

    keep = []
    for p in [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]:
        try:
            cmd = " ".join(p.cmdline())
        except psutil.Error:
            continue
        if "multiprocessing.forkserver" not in cmd and "resource_tracker" not in cmd:
            keep.append(p.pid)
    return keep


async def burst(base: str, route: str, n: int, conc: int, bodies: list[bytes], query: bytes,
                fit_ids: list[int], tag: str) -> None:
    """``n`` requests of ``route`` from ``conc`` clients; every answer must be a success."""
    todo = list(range(n))
    async with httpx.AsyncClient(base_url=base, timeout=300) as c:
        async def client() -> None:
            while todo:
                i = todo.pop()
                if route == "POST /specimens":
                    r = await c.post("/specimens", files={"file": (f"{tag}{i}.xyz", bodies[i])},
                                     data={"name": f"{tag}-{i}", "label": "load"})
                elif route == "GET /search":
                    r = await c.get("/search", params={"fit_id": fit_ids[i % len(fit_ids)],
                                                       "k": 10})
                elif route == "POST /search":
                    r = await c.post("/search", files={"file": ("q.xyz", query)},
                                     data={"k": "10"})
                else:
                    r = await c.get("/specimens", params={"limit": 50})
                if r.status_code not in (200, 201):
                    raise SystemExit(f"{route}: {r.status_code} {r.text[:200]}")
        await asyncio.gather(*(client() for _ in range(conc)))


#: Frames of the server's plumbing (event loop, threads, ASGI middleware): on every stack.
_PLUMBING = ("threading.py", "runners.py", "base_events.py", "events.py", "_asyncio.py",
             "spawn.py", "process.py", "_subprocess.py", "multiprocess.py", "server.py",
             "_compat.py", "httptools_impl.py", "proxy_headers.py", "applications.py",
             "errors.py", "_asgi.py", "_body_limit.py", "exceptions.py",
             "_exception_handler.py", "asyncexitstack.py", "main.py", "core.py",
             "common.py", "serve_cmds.py", "<string>", "concurrency.py", "to_thread.py")


def spy_summary(raw: Path, top: int = 30) -> dict[str, Any]:
    """Functions with the most py-spy samples (inclusive, the plumbing of every stack left
    out), and the innermost frames (self), from a ``--format raw`` file."""
    funcs: collections.Counter[str] = collections.Counter()
    leaves: collections.Counter[str] = collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        n = int(count)
        total += n
        seen = set()
        frames = []
        for fr in stack.split(";"):
            name, sep, loc = fr.rpartition(" (")
            if not sep or ".py" not in loc and "<string>" not in loc:
                continue
            file = loc.split(":")[0].split("/")[-1]
            frames.append((f"{name.strip()} ({file})", file))
        if frames:
            leaves[frames[-1][0]] += n
        for key, file in frames:
            if key not in seen and file not in _PLUMBING:
                seen.add(key)
                funcs[key] += n
    share = max(1, total)
    return {"samples": total,
            "inclusive": [{"function": k, "share": v / share} for k, v in funcs.most_common(top)],
            "self": [{"function": k, "share": v / share} for k, v in leaves.most_common(15)]}


def one_run(repo: Path, label: str, args: argparse.Namespace, shapes: Shapes,
            round_no: int) -> dict[str, Any]:
    n_up = {r: n for r, n, _ in ROUTES}["POST /specimens"]
    first = args.specimens
    bodies = [shapes.upload(i + 1, first) for i in range(n_up)]
    query = shapes.query()
    out: dict[str, Any] = {"checkout": label, "round": round_no, "routes": []}
    with tempfile.TemporaryDirectory(prefix="profile-load-") as t:
        port = free_port()
        base = f"http://{HOST}:{port}"
        proc = start(repo, Path(t) / "load.db", port, args.workers)
        try:
            wait_up(base, proc)
            fit_ids = asyncio.run(seed_library(base, args.specimens, shapes))
            for _ in range(2 * args.workers):
                httpx.get(base + "/search", params={"fit_id": fit_ids[0]}, timeout=120)
            out["loadavg_before"] = os.getloadavg()[0]
            # the first query fit of every server process, alone: enough sequential requests
            # that each process answers at least one (connections spread over the processes)
            a = role_cpu_s(proc.pid)
            for _ in range(2 * args.workers):
                with httpx.Client(base_url=base, timeout=300) as c:  # a new connection each
                    r = c.post("/search", files={"file": ("q.xyz", query)}, data={"k": "10"})
                    assert r.status_code == 200, r.text
            b = role_cpu_s(proc.pid)
            out["routes"].append(_row("first POST /search", 2 * args.workers, a, b, 0.0))
            for route, n, conc in ROUTES:
                a, t0 = role_cpu_s(proc.pid), time.perf_counter()
                asyncio.run(burst(base, route, n, conc, bodies, query, fit_ids, f"r{round_no}"))
                wall = time.perf_counter() - t0
                out["routes"].append(_row(route, n, a, role_cpu_s(proc.pid), wall))
            spy = None
            if args.spy:
                raw = Path(t) / "spy.txt"
                # one serving process, only while a thread of it holds the interpreter lock
                pyspy = str(Path(sys.executable).with_name("py-spy"))
                spy = subprocess.Popen(
                    [pyspy, "record", "--rate", "100", "--gil", "--format", "raw", "-o",
                     str(raw), "--pid", str(server_pids(proc.pid)[-1])],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                time.sleep(1.0)
            spy_t0 = time.perf_counter()
            res = asyncio.run(run_load(
                base, fit_ids, clients=32, seconds=args.mix_seconds, max_requests=200_000,
                mix=MIXES["issue17"], shapes=_Offset(shapes, n_up + 1), server_pid=proc.pid))
            roles = res["server_cpu_by_role_s"]  # the load phase only
            if spy is not None:
                spy.send_signal(2)
                spy.wait(60)
                spy_s = time.perf_counter() - spy_t0
                if args.spy_raw is not None and raw.is_file():
                    args.spy_raw.write_bytes(raw.read_bytes())
                out["spy"] = spy_summary(raw) if raw.is_file() else {}
                if out["spy"]:  # samples are taken only while a thread holds the lock
                    out["spy"]["lock_held_share"] = out["spy"]["samples"] / (100 * spy_s)
            ups = max(1, res["uploads_201"])
            out["mix"] = {
                "uploads": res["uploads_201"], "requests": res["total_requests"],
                "errors": res["total_errors"], "lost": len(res["lost"]), "wall_s": res["wall_s"],
                "server_ms_per_upload": roles["server"] / ups * 1e3,
                "fit_ms_per_upload": roles["fit"] / ups * 1e3,
                "cores_used": (roles["server"] + roles["fit"]) / res["wall_s"],
                "rows": res["rows"], "loadavg_after": os.getloadavg()[0]}
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    return out


class _Offset:
    """``shapes`` with the mix's uploads after the per-route phase's (all distinct)."""

    def __init__(self, shapes: Shapes, skip: int) -> None:
        self.shapes, self.skip = shapes, skip

    def encode_uploads(self, first: int) -> None:
        self.shapes.encode_uploads(first + self.skip)

    def query(self) -> bytes:
        return self.shapes.query()

    def queries(self, varied: bool, seeded: int) -> list[bytes]:
        return self.shapes.queries(varied, seeded)

    def exhausted(self, seq: int, first: int) -> bool:
        return self.shapes.exhausted(seq + self.skip, first)

    def upload(self, seq: int, first: int) -> bytes:
        return self.shapes.upload(seq + self.skip, first)


def _row(route: str, n: int, a: dict[str, float], b: dict[str, float],
         wall: float) -> dict[str, Any]:
    return {"route": route, "requests": n, "wall_s": wall,
            "server_ms": (b["server"] - a["server"]) / n * 1e3,
            "fit_ms": (b["fit"] - a["fit"]) / n * 1e3}


def summary(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median over rounds per (checkout, route), and the mix's per-upload figures."""
    rows = []
    for label in dict.fromkeys(r["checkout"] for r in runs):
        mine = [r for r in runs if r["checkout"] == label]
        for route in [x["route"] for x in mine[0]["routes"]]:
            vals = [next(x for x in r["routes"] if x["route"] == route) for r in mine]
            rows.append({"checkout": label, "what": route,
                         "server_ms": float(np.median([v["server_ms"] for v in vals])),
                         "fit_ms": float(np.median([v["fit_ms"] for v in vals]))})
        rows.append({"checkout": label, "what": "mix, per stored upload",
                     "server_ms": float(np.median([r["mix"]["server_ms_per_upload"]
                                                   for r in mine])),
                     "fit_ms": float(np.median([r["mix"]["fit_ms_per_upload"] for r in mine]))})
    for r in rows:
        r["total_ms"] = r["server_ms"] + r["fit_ms"]
    return rows


def render(payload: dict[str, Any]) -> str:
    cfg, m = payload["config"], payload.get("machine", {})
    out = [f"`python tests/bench/profile_load.py --rounds {cfg['rounds']} --specimens "
           f"{cfg['specimens']} --workers {cfg['workers']} --mix-seconds "
           f"{cfg['mix_seconds']:g}{' --base <main>' if cfg.get('base') else ''}` "
           f"({m.get('cores', '?')} cores, {m.get('date', '?')}, load average "
           f"{payload['loadavg'][0]:.1f}-{payload['loadavg'][1]:.1f}; medians over the "
           "rounds; CPU milliseconds per request of the serving processes and of the fit "
           "workers):", "",
           "| checkout | what | server ms | fit workers ms | total ms |",
           "| --- | --- | --- | --- | --- |"]
    for r in payload["summary"]:
        out.append(f"| {r['checkout']} | {r['what']} | {r['server_ms']:.1f} | "
                   f"{r['fit_ms']:.1f} | {r['total_ms']:.1f} |")
    held = [(r["checkout"], r["spy"]["lock_held_share"]) for r in payload["runs"]
            if r.get("spy", {}).get("lock_held_share") is not None]
    if held:
        out += ["", "Share of the mix's time a thread of one serving process held its "
                "interpreter lock (py-spy --gil): " + ", ".join(
                    f"{c} {h:.0%}" for c, h in held) + "."]
    return "\n".join(out)


def update_doc(payload: dict[str, Any]) -> None:
    text = DOC.read_text()
    head, sep, rest = text.partition(BEGIN)
    if not sep:
        raise SystemExit(f"{DOC} has no {BEGIN} marker")
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n{render(payload)}\n{END}{tail}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, default=None,
                    help="another checkout (e.g. a worktree of main) to compare with")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--specimens", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mix-seconds", type=float, default=20.0)
    ap.add_argument("--spy", action="store_true", help="sample the server with py-spy")
    ap.add_argument("--spy-raw", type=Path, default=None,
                    help="also keep py-spy's raw samples (of the last run) here")
    ap.add_argument("--render", action="store_true",
                    help="only rewrite docs/reliability.md from results/profile_load.json")
    args = ap.parse_args()
    if args.render:
        update_doc(json.loads((HERE / "results" / "profile_load.json").read_text()))
        return
    shapes = Shapes(real=True)
    order = [("branch", REPO)] + ([("main", args.base.resolve())] if args.base else [])
    runs, load0 = [], os.getloadavg()[0]
    for i in range(args.rounds):
        for label, repo in (order if i % 2 == 0 else order[::-1]):
            run = one_run(repo, label, args, shapes, i)
            runs.append(run)
            print(f"round {i} {label}: " + ", ".join(
                f"{x['route']} {x['server_ms']:.1f}+{x['fit_ms']:.1f} ms" for x in run["routes"])
                + f"; mix {run['mix']['uploads']} uploads, "
                  f"{run['mix']['server_ms_per_upload']:.1f}+"
                  f"{run['mix']['fit_ms_per_upload']:.1f} ms per upload", flush=True)
    rows = summary(runs)
    payload = {"config": {"rounds": args.rounds, "specimens": args.specimens,
                          "workers": args.workers, "mix_seconds": args.mix_seconds,
                          "base": str(args.base) if args.base else None,
                          "routes": [list(r) for r in ROUTES], "spy": args.spy,
                          "spy_raw": None if args.spy_raw is None else str(args.spy_raw)},
               "loadavg": [load0, os.getloadavg()[0]], "summary": rows, "runs": runs}
    print(table(rows, ["checkout", "what", "server_ms", "fit_ms", "total_ms"]))
    print(f"written {write_json('profile_load', payload)}")


if __name__ == "__main__":
    main()
