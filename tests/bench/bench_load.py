"""Load test of the HTTP API (issues 7 and 17): mixed reads and writes from many clients.

Run from the repository root::

    python tests/bench/bench_load.py [--seconds 60] [--clients 32] [--mix issue7|issue17]
                                     [--workers N]

A server on a free loopback port (``shapelib serve --workers N`` in a subprocess) serves a
temporary database seeded with ``--specimens`` specimens (really fitted, through the API).
Then ``--clients`` asyncio clients (httpx, 127.0.0.1 only) loop for ``--seconds`` (and at
most ``--max-requests`` requests in all) over a mix:

``issue7`` (default; synthetic clouds, one server process)
    ``GET /search?fit_id=...`` 70 %, ``POST /search`` with a 500-point XYZ file 15 %,
    ``POST /specimens`` with a fresh 300-point synthetic cloud 15 %.
``issue17`` (real scans; use ``--workers 2``)
    ``GET /search?fit_id=...`` 65 %, ``POST /specimens`` of distinct real scans 25 %,
    ``POST /search`` with a real scan 5 %, ``GET /specimens`` 5 %.  The scans are Princeton
    Shape Benchmark training models (2,048 surface points each, ``../shared/data``), as XYZ
    files: the seeded specimens and every upload are different models.  Each ``POST
    /search`` sends the next seeded model in turn (``--query varied``, the default: what a
    user looking up stored specimens sends); ``--query fixed`` sends the last PSB model
    every time, as runs before 2026-12-22 did.  That model is the costliest fit of the 904
    (211 ms of CPU against a median of 33 ms, ``bench_real.py``), so a fixed query makes 5 %
    of the requests take about half of the fit workers' CPU.

The load phase ends early when every distinct real scan has been uploaded (``issue17``: 703
after 200 seeded; the JSON says ``scans_exhausted``).  Afterwards every upload answered 201
is fetched back (``GET /specimens/{id}`` and its fit) to
check nothing was lost.  The CPU seconds of the whole server process tree (workers, fit
workers) over the load phase are divided by the requests answered, and the load average is
recorded before and after.  Prints a table and writes ``tests/bench/results/load.json``
(``load_issue17.json`` for that mix).
"""

from __future__ import annotations

import argparse
import asyncio
import io
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import httpx  # noqa: E402
from _common import free_port, start_serve, table, wait_up, write_json  # noqa: E402

import shapelib  # noqa: E402

HOST = "127.0.0.1"  # loopback only
#: Pause between the search probe's requests (s).
PROBE_INTERVAL_S = 0.05
MIXES = {
    "issue7": (("GET /search", 0.70), ("POST /search", 0.15), ("POST /specimens", 0.15)),
    "issue17": (("GET /search", 0.65), ("POST /specimens", 0.25), ("POST /search", 0.05),
                ("GET /specimens", 0.05)),
}
PSB = REPO.parent / "shared" / "data" / "psb-train.npz"
if not PSB.is_file():
    PSB = Path("/work/shared/data/psb-train.npz")


class Shapes:
    """The files a mix uploads: synthetic clouds (``issue7``) or distinct real scans."""

    def __init__(self, real: bool) -> None:
        self.real = real
        self.psb = np.load(PSB)["points"].astype(np.float64) if real else None
        self.next = 0
        #: Upload bodies encoded before the load phase (:meth:`encode_uploads`).
        self.encoded: dict[int, bytes] = {}

    def encode_uploads(self, first: int) -> None:
        """Encode every real scan an upload may send, before the clock starts: an XYZ
        encode costs ~5 ms of the client's one event loop, during which every response in
        flight waits (and its measured latency grows)."""
        if self.psb is not None:
            self.encoded = {k: xyz(self.psb[k]) for k in range(first, len(self.psb) - 1)}

    def seed(self, i: int) -> bytes:
        return xyz(self.psb[i]) if self.psb is not None else synthetic(10_000 + i, 400)

    def query(self) -> bytes:
        return xyz(self.psb[-1]) if self.psb is not None else synthetic(7, 500)

    def queries(self, varied: bool, seeded: int) -> list[bytes]:
        """Bodies of ``POST /search``, sent in turn: the seeded models (``varied``, real
        scans only, encoded before the clock starts) or the one :meth:`query`."""
        if varied and self.psb is not None:
            return [xyz(self.psb[k]) for k in range(seeded)]
        return [self.query()]

    def exhausted(self, seq: int, first: int) -> bool:
        """True when upload ``seq`` would need a real scan beyond the last distinct one."""
        return self.psb is not None and first + seq >= len(self.psb) - 1

    def upload(self, seq: int, first: int) -> bytes:
        if self.psb is None:
            return synthetic(1_000_000 + seq, 300)
        k = first + seq
        if k >= len(self.psb) - 1:
            raise SystemExit(f"more uploads than real scans ({len(self.psb) - 1 - first})")
        return self.encoded[k] if k in self.encoded else xyz(self.psb[k])


def role_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds (user + system, with reaped children) of ``pid``'s tree by role:
    ``server`` (the serving processes) and ``fit`` (forkservers and the fit workers)."""
    import psutil

    out = {"server": 0.0, "fit": 0.0}
    try:
        procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    except psutil.Error:
        return out
    forkservers = set()
    for p in procs:
        try:
            if "multiprocessing.forkserver" in " ".join(p.cmdline()):
                forkservers.add(p.pid)
        except psutil.Error:
            continue
    for p in procs:
        try:
            t = p.cpu_times()
            fit = p.pid in forkservers or p.ppid() in forkservers
        except psutil.Error:
            continue
        out["fit" if fit else "server"] += t.user + t.system + t.children_user + t.children_system
    return out


def tree_cpu_s(pid: int) -> float:
    """CPU seconds of ``pid`` and every descendant (and of their reaped children)."""
    import psutil

    total = 0.0
    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.Error:
        return float("nan")
    for p in procs:
        try:
            t = p.cpu_times()
        except psutil.Error:
            continue
        total += t.user + t.system + t.children_user + t.children_system
    return total


def xyz(points: np.ndarray) -> bytes:
    buf = io.StringIO()
    np.savetxt(buf, points, fmt="%.7g")
    return buf.getvalue().encode()


def synthetic(seed: int, n: int) -> bytes:
    """A seeded random superquadric cloud as XYZ bytes (distinct per seed)."""
    rng = np.random.default_rng(seed)
    pts = shapelib.generate("superquadric", size=tuple(rng.uniform(0.5, 2.0, 3)),
                            eps=tuple(rng.uniform(0.3, 1.5, 2)), n=n, seed=seed,
                            noise=0.005)
    return xyz(pts)


async def seed_library(base: str, n: int, shapes: Shapes, clients: int = 8) -> list[int]:
    """Upload ``n`` specimens; return their fit ids."""
    fit_ids: list[int] = []
    queue = list(range(n))
    async with httpx.AsyncClient(base_url=base, timeout=120) as c:
        async def worker() -> None:
            while queue:
                i = queue.pop()
                r = await c.post("/specimens", files={"file": (f"seed{i}.xyz",
                                                               shapes.seed(i))},
                                 data={"label": "even" if i % 2 == 0 else "odd"})
                if r.status_code not in (200, 201):
                    raise SystemExit(f"seeding failed: {r.status_code} {r.text[:200]}")
                fit_ids.append(int(r.json()["fit_id"]))
        await asyncio.gather(*(worker() for _ in range(clients)))
    return sorted(fit_ids)


def summarise(route: str, lat: list[float], errors: int, codes: dict[int, int],
              wall: float) -> dict[str, Any]:
    a = np.asarray(lat) * 1e3
    pct = (lambda q: float(np.percentile(a, q))) if a.size else (lambda q: float("nan"))
    return {"route": route, "requests": len(lat) + errors, "ok": len(lat), "errors": errors,
            "rps": (len(lat) + errors) / wall if wall else 0.0,
            "p50_ms": pct(50), "p90_ms": pct(90), "p99_ms": pct(99),
            "max_ms": float(a.max()) if a.size else float("nan"),
            "status_codes": {str(k): v for k, v in sorted(codes.items())}}


async def run_load(base: str, fit_ids: list[int], *, clients: int, seconds: float,
                   max_requests: int, mix: tuple[tuple[str, float], ...], shapes: Shapes,
                   server_pid: int, varied_query: bool = True) -> dict[str, Any]:
    MIX = mix  # noqa: N806
    queries = shapes.queries(varied_query, len(fit_ids))
    query_seq = 0
    first_upload = len(fit_ids)
    shapes.encode_uploads(first_upload)
    lat: dict[str, list[float]] = {r: [] for r, _ in MIX}
    errors: dict[str, int] = {r: 0 for r, _ in MIX}
    codes: dict[str, dict[int, int]] = {r: {} for r, _ in MIX}
    created: list[dict[str, Any]] = []
    routes = [r for r, _ in MIX]
    weights = np.array([w for _, w in MIX])
    issued = 0
    upload_seq = 0
    stop = time.monotonic() + seconds
    exhausted = False  # every distinct real scan uploaded: the load phase ends there
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as c:
        async def one(route: str, rng: np.random.Generator) -> httpx.Response | None:
            nonlocal upload_seq, stop, exhausted, query_seq
            if route == "GET /search":
                return await c.get("/search", params={"fit_id": int(rng.choice(fit_ids)),
                                                      "k": 10})
            if route == "POST /search":
                query_seq += 1
                body = queries[query_seq % len(queries)]
                return await c.post("/search", files={"file": ("q.xyz", body)},
                                    data={"k": "10"})
            if route == "GET /specimens":
                return await c.get("/specimens", params={"limit": 50})
            if shapes.exhausted(upload_seq + 1, first_upload):
                exhausted, stop = True, min(stop, time.monotonic())
                return None
            upload_seq += 1
            seq = upload_seq
            r = await c.post("/specimens",
                             files={"file": (f"load{seq}.xyz", shapes.upload(seq, first_upload))},
                             data={"name": f"load-{seq}", "label": "load"})
            if r.status_code == 201:
                body = r.json()
                created.append({"specimen_id": body["specimen_id"], "fit_id": body["fit_id"],
                                "name": f"load-{seq}"})
            return r

        async def worker(w: int) -> None:
            nonlocal issued
            rng = np.random.default_rng(w)
            while issued < max_requests and time.monotonic() < stop:
                issued += 1
                route = routes[int(rng.choice(len(routes), p=weights))]
                t = time.perf_counter()
                try:
                    r = await one(route, rng)
                    if r is None:  # not issued: no distinct scan left
                        issued -= 1
                        break
                    code = r.status_code
                except httpx.HTTPError:
                    code = -1
                dt = time.perf_counter() - t
                codes[route][code] = codes[route].get(code, 0) + 1
                expected = (201,) if route == "POST /specimens" else (200,)
                if code in expected:
                    lat[route].append(dt)
                else:
                    errors[route] += 1

        load0, cpu0, roles0 = os.getloadavg(), tree_cpu_s(server_pid), role_cpu_s(server_pid)
        t0 = time.perf_counter()
        await asyncio.gather(*(worker(w) for w in range(clients)))
        wall = time.perf_counter() - t0
        cpu1, load1, roles1 = tree_cpu_s(server_pid), os.getloadavg(), role_cpu_s(server_pid)

        # nothing lost: every 201 upload is retrievable, with its name and its fit
        lost: list[dict[str, Any]] = []
        for rec in created:
            s = await c.get(f"/specimens/{rec['specimen_id']}")
            f = await c.get(f"/fits/{rec['fit_id']}")
            if s.status_code != 200 or s.json().get("name") != rec["name"] \
                    or f.status_code != 200:
                lost.append({**rec, "specimen_status": s.status_code,
                             "fit_status": f.status_code})
        listed = 0
        after = None
        while True:
            params: dict[str, Any] = {"limit": 1000, "label": "load"}
            if after is not None:
                params["after"] = after
            page = (await c.get("/specimens", params=params)).json()
            listed += len(page["specimens"])
            after = page["next_after"]
            if after is None:
                break
    rows = [summarise(r, lat[r], errors[r], codes[r], wall) for r in routes]
    total = sum(row["requests"] for row in rows)
    return {"wall_s": wall, "rows": rows, "total_requests": total,
            "server_cpu_s": cpu1 - cpu0,
            "server_cpu_by_role_s": {k: roles1[k] - roles0[k] for k in roles1},
            "server_cpu_ms_per_request": (cpu1 - cpu0) / max(1, total) * 1e3,
            "loadavg_before": load0, "loadavg_after": load1,
            "total_ok": sum(row["ok"] for row in rows),
            "total_errors": sum(row["errors"] for row in rows), "rps": total / wall,
            "uploads_201": len(created), "uploads_listed": listed, "lost": lost,
            "scans_exhausted": exhausted}


def probe_search(base: str, fit_ids: list[int], seconds: float, interval: float,
                 out: Any) -> None:
    """GET /search one request at a time, every ``interval`` s for ``seconds``, from a process
    of its own; puts ``(latencies (s) of the 200s, status codes)`` on the queue ``out``.

    The load's clients share one event loop with 31 others (and with the upload bodies), so
    their latencies include waits on the client's own loop; this probe measures the server.
    """
    rng = np.random.default_rng(1)
    lat: list[float] = []
    codes: dict[int, int] = {}
    stop = time.monotonic() + seconds
    with httpx.Client(base_url=base, timeout=60) as c:
        while time.monotonic() < stop:
            t = time.perf_counter()
            try:
                code = c.get("/search", params={"fit_id": int(rng.choice(fit_ids)),
                                                "k": 10}).status_code
            except httpx.HTTPError:
                code = -1
            if code == 200:
                lat.append(time.perf_counter() - t)
            codes[code] = codes.get(code, 0) + 1
            time.sleep(interval)
    out.put((lat, codes))


DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- load:begin (bench_load.py --mix issue17) -->", "<!-- load:end -->"


def render(payload: dict[str, Any]) -> str:
    """The markdown section of ``results/load_issue17.json`` (issue 17's targets beside)."""
    cfg, m = payload["config"], payload.get("machine", {})
    rows = {r["route"]: r for r in payload["rows"]}
    search, up = rows["GET /search"], rows["POST /specimens"]
    met = {"0 errors": payload["total_errors"] == 0,
           "GET /search p99 <= 50 ms (load clients)": search["p99_ms"] <= 50}
    if "GET /search (probe)" in rows:
        met["GET /search p99 <= 50 ms (probe)"] = rows["GET /search (probe)"]["p99_ms"] <= 50
    met["upload p50 <= 2 s"] = up["p50_ms"] <= 2000
    query = cfg.get("query", "fixed")
    out = [f"`python tests/bench/bench_load.py --mix issue17 --workers {cfg['workers']} "
           f"--seconds {cfg['seconds']:g} --query {query}` ({cfg['clients']} clients, "
           f"{cfg['specimens']} specimens seeded, POST /search "
           + ("sending the seeded scans in turn" if query == "varied"
              else "sending one scan, PSB's costliest fit") + "; "
           f"{m.get('cores', '?')} cores, {m.get('date', '?')}; load "
           f"average {payload['loadavg_before'][0]:.1f} before and "
           f"{payload['loadavg_after'][0]:.1f} after, the server at niceness "
           f"{cfg.get('server_nice', 0)}, its fit workers at +10):", "",
           "| route | requests | errors | p50 ms | p90 ms | p99 ms |",
           "| --- | --- | --- | --- | --- | --- |"]
    for r in payload["rows"]:
        out.append(f"| {r['route']} | {r['requests']} | {r['errors']} | {r['p50_ms']:.0f} | "
                   f"{r['p90_ms']:.0f} | {r['p99_ms']:.0f} |")
    out += ["", f"{payload['uploads_201']} uploads stored, {len(payload['lost'])} lost; the "
            f"server's processes used {payload['server_cpu_s']:.1f} s of CPU "
            f"({payload['server_cpu_ms_per_request']:.0f} ms per request) in "
            f"{payload['wall_s']:.0f} s, i.e. {payload['server_cpu_s'] / payload['wall_s']:.2f} "
            f"of the {m.get('cores', '?')} cores{_per_upload(payload)}.  "
            + ("The load phase ended early: every distinct real scan had been uploaded.  "
               if payload.get("scans_exhausted") else "")
            + f"GET /search (probe) is one request at a time every {PROBE_INTERVAL_S * 1e3:.0f} "
            "ms from a process of its own during the load: the load's clients share one event "
            "loop, so their latencies include waits on it.  Targets: "
            + "; ".join(f"{k} **{'met' if v else 'not met'}**" for k, v in met.items()) + "."]
    return "\n".join(out)


def _per_upload(payload: dict[str, Any]) -> str:
    """``" (per stored upload: ...)"`` from the CPU by role, when the run recorded it."""
    roles, ups = payload.get("server_cpu_by_role_s"), payload.get("uploads_201")
    if not roles or not ups:
        return ""
    return (f" (per stored upload, everything the mix does included: "
            f"{roles['server'] / ups * 1e3:.0f} ms in the serving processes, "
            f"{roles['fit'] / ups * 1e3:.0f} ms in the fit workers)")


def update_doc(payload: dict[str, Any]) -> None:
    """Replace the generated load section of docs/reliability.md."""
    text = DOC.read_text()
    head, sep, rest = text.partition(BEGIN)
    if not sep:
        raise SystemExit(f"{DOC} has no {BEGIN} marker")
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n{render(payload)}\n{END}{tail}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="duration of the load phase")
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--max-requests", type=int, default=200_000,
                    help="stop after this many requests in all")
    ap.add_argument("--specimens", type=int, default=200, help="seeded before the load")
    ap.add_argument("--mix", choices=sorted(MIXES), default="issue7")
    ap.add_argument("--workers", type=int, default=1, help="server processes (serve --workers)")
    ap.add_argument("--query", choices=("varied", "fixed"), default="varied",
                    help="POST /search bodies: the seeded scans in turn, or the last PSB "
                         "model every time (real scans only; see the module docstring)")
    ap.add_argument("--render", action="store_true",
                    help="only rewrite docs/reliability.md from results/load_issue17.json")
    args = ap.parse_args()
    if args.render:
        import json

        update_doc(json.loads((REPO / "tests/bench/results/load_issue17.json").read_text()))
        return
    mix = MIXES[args.mix]
    shapes = Shapes(real=args.mix == "issue17")
    with tempfile.TemporaryDirectory(prefix="bench-load-") as t:
        db_path = Path(t) / "load.db"
        port = free_port()
        base = f"http://{HOST}:{port}"
        proc = start_serve(db_path, port, workers=args.workers)
        try:
            wait_up(base, proc)
            t0 = time.perf_counter()
            fit_ids = asyncio.run(seed_library(base, args.specimens, shapes))
            seed_s = time.perf_counter() - t0
            for _ in range(2 * args.workers):  # every worker's index loaded
                httpx.get(base + "/search", params={"fit_id": fit_ids[0]}, timeout=120)
            ctx = multiprocessing.get_context("spawn")
            q = ctx.Queue()
            probe = ctx.Process(target=probe_search, args=(base, fit_ids, args.seconds,
                                                           PROBE_INTERVAL_S, q))
            probe.start()
            res = asyncio.run(run_load(base, fit_ids, clients=args.clients,
                                       seconds=args.seconds, max_requests=args.max_requests,
                                       mix=mix, shapes=shapes, server_pid=proc.pid,
                                       varied_query=args.query == "varied"))
            plat, pcodes = q.get(timeout=args.seconds + 120)
            probe.join(timeout=30)
            perr = sum(n for code, n in pcodes.items() if code != 200)
            res["rows"].append(summarise("GET /search (probe)", plat, perr, pcodes,
                                         res["wall_s"]))
            res["total_errors"] += perr
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    payload = {"config": {"clients": args.clients, "seconds": args.seconds,
                          "max_requests": args.max_requests, "specimens": args.specimens,
                          "mix": dict(mix), "mix_name": args.mix, "workers": args.workers,
                          "host": HOST, "server_nice": os.nice(0), "query": args.query},
               "seed_s": seed_s, **res}
    cols = ["route", "requests", "ok", "errors", "rps", "p50_ms", "p90_ms", "p99_ms", "max_ms"]
    print(table(res["rows"], cols))
    print(f"\ntotal {res['total_requests']} requests in {res['wall_s']:.1f} s "
          f"({res['rps']:.1f}/s), {res['total_errors']} errors; {res['uploads_201']} uploads "
          f"stored, {res['uploads_listed']} listed, {len(res['lost'])} lost "
          f"(seeding {args.specimens} specimens took {seed_s:.1f} s)")
    if res["scans_exhausted"]:
        print(f"the load phase ended after {res['wall_s']:.1f} s: every distinct real scan "
              "was uploaded")
    print(f"CPU by role: {res['server_cpu_by_role_s']}{_per_upload(res)}")
    print(f"server CPU {res['server_cpu_s']:.1f} s ({res['server_cpu_ms_per_request']:.1f} ms "
          f"per request); load average {res['loadavg_before'][0]:.1f} before, "
          f"{res['loadavg_after'][0]:.1f} after")
    for row in res["rows"]:
        print(f"  {row['route']}: status codes {row['status_codes']}")
    name = "load" if args.mix == "issue7" else "load_issue17"
    fixed = args.mix == "issue17" and args.query == "fixed"
    path = write_json(name + ("_fixed" if fixed else ""), payload)
    print(f"wrote {path.relative_to(REPO)}")
    if args.mix == "issue17" and not fixed:
        import json

        update_doc(json.loads(path.read_text()))
        print(f"updated {DOC.relative_to(REPO)}")
    if res["lost"] or res["uploads_listed"] < res["uploads_201"]:
        raise SystemExit(f"LOST uploads: {res['lost'][:5]}")


if __name__ == "__main__":
    main()
