"""Benchmark of the store (issue 5): ingest rate, query latency, retrieval quality.

Run from the repository root::

    python tests/bench/bench_index.py [--quick]

Prints a table and writes ``tests/bench/results/index.json``.  Targets: ingest >= 20 scans/s
on 2 cores (4,000-point meshes, plain superquadric); query p50 <= 2 ms in process at 100,000
stored fits; precision@5 >= 0.9 on the synthetic 6-class library; every real scan in
``../shared/data/scans`` finds itself first from a rotated, resampled copy.

Index at scale (issue 7)::

    python tests/bench/bench_index.py --scale [--sizes 10000 100000 1000000]

builds the index the store's ``auto`` rule picks for each size from seeded synthetic
signatures of the default space (``index.scale``; the same as ``shapelib bench-index``), plus
the other types at the largest size for comparison, and writes
``tests/bench/results/index_scale.json``.  Target at 10^6: p50 <= 1 ms at recall@10 >= 0.95.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from sqlalchemy import insert  # noqa: E402

import shapelib  # noqa: E402
from index import ShapeDB  # noqa: E402
from index.codec import signature_bytes  # noqa: E402
from index.db import write_session  # noqa: E402
from index.demo import build_library  # noqa: E402
from index.models import Experiment, Scan, Specimen, utcnow  # noqa: E402
from index.sync import bump_state  # noqa: E402
from index.vectors import auto_index_type  # noqa: E402
from shapelib.fit import versions as fit_versions  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "index.json"
DATA = REPO.parent / "shared" / "data"


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


#: Ingest benchmark input (issue 5: "4,000-point meshes, plain superquadric"): closed
#: superquadric meshes of 3,962 vertices (latitude resolution 45), stored as binary PLY, each
#: sampled at 4,000 surface points by the loader.
MESH_RESOLUTION = 45
INGEST_SAMPLES = 4000


def write_meshes(d: Path, n_scans: int, seed: int = 0) -> dict[str, Any]:
    """``n_scans`` random superquadric meshes (sizes 0.5-2, exponents 0.3-1.5, random pose)."""
    from shapelib.superquadric import mesh

    rng = np.random.default_rng(seed)
    d.mkdir(parents=True)
    m = None
    for i in range(n_scans):
        _, truth = shapelib.generate_with_truth(
            model="superquadric", size=tuple(rng.uniform(0.5, 2, 3)),
            eps=tuple(rng.uniform(0.3, 1.5, 2)), n=1, pose="random", seed=seed + i)
        m = mesh(truth, MESH_RESOLUTION)
        m.export(d / f"scan{i:04d}.ply")
    assert m is not None
    return {"format": "ply (binary)", "vertices": len(m.vertices), "faces": len(m.faces),
            "n_samples": INGEST_SAMPLES, "seed": seed}


def _forkservers() -> list[int]:
    """Pids of this process's children that run the multiprocessing forkserver (/proc)."""
    me = os.getpid()
    try:
        kids = Path(f"/proc/{me}/task/{me}/children").read_text().split()
    except OSError:
        return []
    out = []
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes()
        except OSError:
            continue
        if b"forkserver" in cmd:
            out.append(int(k))
    return out


def _cpu_seconds() -> float:
    """CPU time of this process, its reaped children, and the multiprocessing forkserver
    with the pool workers it reaped (Linux ``/proc``; the workers are its children)."""
    t = os.times()
    total = t.user + t.system + t.children_user + t.children_system
    for pid in _forkservers():
        for _ in range(50):  # until the forkserver has reaped the pool's workers
            try:
                kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
            except OSError:
                break
            if not kids:
                break
            time.sleep(0.05)
        try:
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += sum(int(x) for x in f[11:15]) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            pass
    return total


def bench_ingest(tmp: Path, n_scans: int, jobs: int) -> dict[str, Any]:
    """Wall time of ``db.ingest`` of a directory of meshes into an existing empty database,
    from opening it to closing it (every specimen committed, the FAISS index synced and
    written), then the same again (every scan already stored)."""
    d = tmp / "ingest"
    inputs = write_meshes(d, n_scans)
    path = tmp / "ingest.db"
    ShapeDB(path).close()  # schema created beforehand: not part of the batch
    load_before = os.getloadavg()
    done: list[float] = []
    c0 = _cpu_seconds()
    t0 = time.perf_counter()
    with ShapeDB(path) as db:
        rep = db.ingest([d], jobs=jobs, n_samples=INGEST_SAMPLES,
                        progress=lambda _done, _total, _item: done.append(time.perf_counter() - t0))
    wall = time.perf_counter() - t0
    cpu = _cpu_seconds() - c0
    t1 = time.perf_counter()
    with ShapeDB(path) as db:
        again = db.ingest([d], jobs=jobs, n_samples=INGEST_SAMPLES)
    wall_again = time.perf_counter() - t1
    load_after = os.getloadavg()
    assert rep["stored"] == n_scans, rep["items"][:3]
    assert again["exists"] == n_scans, again["items"][:3]
    with ShapeDB(path) as db:  # the index file written at close holds every fit
        assert db.index.files is not None
        on_disk = {sp: db.index.files.read_sidecar(sp) for sp in db.index.files.spaces_on_disk()}
    n_indexed = sum(int(sc["count"]) for sc in on_disk.values() if sc)
    assert n_indexed == n_scans, on_disk
    return {"scans": n_scans, "jobs": jobs, "inputs": inputs, "seconds": wall,
            "scans_per_s": n_scans / wall, "first_stored_s": done[0],
            "steady_scans_per_s": (len(done) - 1) / (done[-1] - done[0]),
            # CPU of every process of the batch (this one, forkserver, workers): what a quiet
            # machine would have to supply; under load it is inflated too (shared caches)
            "cpu_s": cpu, "cpu_ms_per_scan": 1e3 * cpu / n_scans,
            "cpu_share_of_2_cores": cpu / (2 * wall),
            "reingest_exists": again["exists"],
            "reingest_seconds": wall_again, "loadavg_before": load_before,
            "loadavg_after": load_after}


def bench_query(tmp: Path, n_fits: int, n_queries: int) -> dict[str, Any]:
    try:
        spaces = shapelib.signature_spaces()
        space = next(s for s in spaces if s.startswith("superquadric"))
    except (AttributeError, ImportError, StopIteration):  # core without signatures yet
        spaces, space = {"bench-v1": {"dim": 32, "version": 1}}, "bench-v1"
    dim = int(spaces[space]["dim"])
    version = int(spaces[space].get("version", 1))
    rng = np.random.default_rng(1)
    vecs = rng.standard_normal((n_fits, dim)).astype(np.float32)
    db = ShapeDB(tmp / "query.db")
    t0 = time.perf_counter()
    now = utcnow()
    with write_session(db.engine) as s:
        spec = Specimen(name="synthetic", label=None, meta={})
        s.add(spec)
        s.flush()
        scan = Scan(specimen_id=spec.id, sha256="0" * 64, n_points=1, dim=3, source_name=None,
                    source_format=None, sampling={}, info={}, points_codec="zlib-f8le",
                    points=b"")
        s.add(scan)
        s.flush()
        rows = [{"uid": uuid.uuid4().hex, "scan_id": scan.id, "model": "superquadric",
                 "dedup_key": f"k{i}", "fit_kwargs": {}, "config": {}, "seed": 0,
                 "versions": {}, "host": "bench", "started_at": now, "finished_at": now,
                 "runtime_s": 0.0, "nfev": 0, "status": "ok", "success": True, "message": "",
                 "params": {}, "eof": 0.0, "metrics": {}, "signature": signature_bytes(v),
                 "signature_space": space, "signature_version": version,
                 "signature_dim": dim, "created_at": now} for i, v in enumerate(vecs)]
        for i in range(0, n_fits, 10_000):
            s.execute(insert(Experiment), rows[i:i + 10_000])
        bump_state(s, space=space, dim=dim, version=version, count=n_fits)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    # exact search first (the auto rule would build HNSW at this size; measured next)
    db.reindex(space=space, index_type="flat")
    build_s = time.perf_counter() - t0
    out: dict[str, Any] = {"fits": n_fits, "dim": dim, "space": space,
                           "auto_index_type": auto_index_type(n_fits),
                           "sql_load_s": load_s, "flat_build_s": build_s}
    queries = vecs[rng.choice(n_fits, n_queries, replace=False)] + 0.01
    for kind in ("flat", "hnsw"):
        if kind != "flat":
            rep = db.reindex(space=space, index_type=kind)[0]
            out[f"{kind}_recall_at_10"] = rep["recall_at_10"]
            out[f"{kind}_build_s"] = rep["build_s"]
        assert db.index.get(space).index_type == kind
        for q in queries[:20]:  # warm up
            db.query_vector(q, space=space, k=5)
        ts = []
        for q in queries:
            t = time.perf_counter()
            db.query_vector(q, space=space, k=5)
            ts.append(time.perf_counter() - t)
        out[f"{kind}_p50_ms"] = float(np.median(ts) * 1e3)
        out[f"{kind}_p95_ms"] = float(np.percentile(ts, 95) * 1e3)
    t0 = time.perf_counter()
    db.close()
    out["close_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ShapeDB(tmp / "query.db") as db2:
        db2.index.get(space)
    out["reopen_s"] = time.perf_counter() - t0
    return out


def bench_library(tmp: Path, n_per_class: int) -> dict[str, Any]:
    with ShapeDB(tmp / "lib.db") as db:
        t0 = time.perf_counter()
        s = build_library(db, n_per_class=n_per_class, seed=0)
        wall = time.perf_counter() - t0
    return {"specimens": s["specimens"], "precision_at_5": s["precision_at_k"],
            "per_class": s["per_class"], "rerun_match": s["rerun"]["match"], "seconds": wall}


def bench_real_scans(tmp: Path) -> dict[str, Any]:
    scans = sorted((DATA / "scans").glob("*")) if (DATA / "scans").is_dir() else []
    if not scans:
        return {"skipped": f"{DATA / 'scans'} absent"}
    rng = np.random.default_rng(7)
    with ShapeDB(tmp / "real.db") as db:
        rep = db.ingest(scans, jobs=2, label="real")
        ranks = {}
        for p in scans:
            pts, _ = shapelib.load_points_info(str(p), n_samples=4096, seed=99)  # resampled
            moved = pts @ random_rotation(rng).T + rng.uniform(-5, 5, 3)
            res = db.query(points=moved, k=len(scans))["results"]
            names = [r["name"] for r in res]
            ranks[p.stem] = names.index(p.stem) + 1 if p.stem in names else None
    return {"scans": len(scans), "stored": rep["stored"], "failed": rep["failed"],
            "ranks": ranks, "all_first": all(r == 1 for r in ranks.values())}


def bench_scale(sizes: list[int], compare: bool) -> None:
    """Auto index per size (plus flat/hnsw/ivf at the largest); writes index_scale.json."""
    from _common import machine, table, write_json

    from index.scale import bench_index, default_dim

    runs: list[tuple[int, str]] = [(n, "auto") for n in sizes]
    if compare:
        big = max(sizes)
        runs += [(big, t) for t in ("flat", "hnsw", "ivf")]
    rows = []
    for n, kind in runs:
        t0 = time.perf_counter()
        r = bench_index(n, index_type=kind, n_queries=1000, seed=0)
        r["configured"] = kind
        r["wall_s"] = time.perf_counter() - t0
        rows.append(r)
        print(json.dumps(r), flush=True)
        if kind != "auto" and r["index_type"] == next(x["index_type"] for x in rows
                                                      if x["n"] == n and x["configured"]
                                                      == "auto"):
            r["duplicate_of_auto"] = True
    rows = [r for r in rows if not r.get("duplicate_of_auto")]
    target = [r for r in rows if r["n"] >= 1_000_000 and r["configured"] == "auto"]
    ok = bool(target) and all(r["query_p50_ms"] <= 1.0 and r["recall_at_10"] >= 0.95
                              for r in target)
    cols = ["n", "configured", "index_type", "build_s", "memory_mb", "query_p50_ms",
            "query_p99_ms", "recall_at_10"]
    print(table(rows, cols))
    print(f"target at 10^6 (auto): p50 <= 1 ms and recall@10 >= 0.95: "
          f"{'yes' if ok else 'NO' if target else 'not run'}")
    path = write_json("index_scale", {
        "dim": default_dim(), "rule": "auto: flat < 20,000 <= hnsw < 2,000,000 <= ivf",
        "target_1e6": {"query_p50_ms_max": 1.0, "recall_at_10_min": 0.95,
                       "met": ok if target else None},
        "command": "python tests/bench/bench_index.py --scale --sizes "
                   + " ".join(map(str, sizes)),
        "runs": rows, "host": machine()})
    print(f"wrote {path}")


def _only_query() -> None:  # python tests/bench/bench_index.py --only-query
    with tempfile.TemporaryDirectory(prefix="bench-index-") as t:
        print(json.dumps(bench_query(Path(t), 100_000, 1000), indent=1))


def _only_ingest(n_scans: int) -> None:  # python tests/bench/bench_index.py --only-ingest
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import write_json

    with tempfile.TemporaryDirectory(prefix="bench-index-") as t:
        r = bench_ingest(Path(t), n_scans, jobs=2)
    r["versions"] = fit_versions()
    print(json.dumps(r, indent=1))
    print(f"ingest (2 jobs, 4,000-pt meshes): {r['scans_per_s']:.1f} scans/s (target >= 20: "
          f"{'met' if r['scans_per_s'] >= 20 else 'NOT met'}); load "
          f"{r['loadavg_before'][0]:.2f} before, {r['loadavg_after'][0]:.2f} after")
    path = write_json("index_ingest", {
        "command": "python tests/bench/bench_index.py --only-ingest", "ingest": r})
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke run)")
    ap.add_argument("--only-query", action="store_true", help="only the 100k query benchmark")
    ap.add_argument("--only-ingest", action="store_true",
                    help="only the ingest benchmark (uses both cores; results/index_ingest.json)")
    ap.add_argument("--scale", action="store_true",
                    help="index at scale: auto index per size -> results/index_scale.json")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--no-compare", action="store_true",
                    help="with --scale: skip the other index types at the largest size")
    args = ap.parse_args()
    if args.scale:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        bench_scale(sorted(args.sizes), compare=not args.no_compare)
        return
    if args.only_query:
        _only_query()
        return
    if args.only_ingest:
        _only_ingest(40 if args.quick else 120)
        return
    n_fits = 10_000 if args.quick else 100_000
    with tempfile.TemporaryDirectory(prefix="bench-index-") as t:
        tmp = Path(t)
        res: dict[str, Any] = {
            "host": platform.node(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "shapelib": shapelib.__version__, "versions": fit_versions(),
        }
        res["ingest"] = bench_ingest(tmp, 40 if args.quick else 120, jobs=2)
        res["query"] = bench_query(tmp, n_fits, 200 if args.quick else 1000)
        res["library"] = bench_library(tmp, 4 if args.quick else 10)
        res["real_scans"] = bench_real_scans(tmp)
    q, ing, lib, real = res["query"], res["ingest"], res["library"], res["real_scans"]
    rows = [
        ("ingest (2 jobs, 4,000-pt meshes)", f"{ing['scans_per_s']:.1f} scans/s", ">= 20",
         ing["scans_per_s"] >= 20),
        (f"query p50 flat (exact) @ {q['fits']:,} fits", f"{q['flat_p50_ms']:.3f} ms",
         "<= 2 ms", q["flat_p50_ms"] <= 2),
        (f"query p50 hnsw (auto's choice) @ {q['fits']:,} fits", f"{q['hnsw_p50_ms']:.3f} ms "
         f"(recall@10 {q['hnsw_recall_at_10']:.3f})", "<= 2 ms", q["hnsw_p50_ms"] <= 2),
        (f"precision@5, 6-class library ({lib['specimens']})", f"{lib['precision_at_5']:.3f}",
         ">= 0.9", lib["precision_at_5"] >= 0.9),
        ("real scans find themselves first",
         "skipped" if "skipped" in real else f"{sum(r == 1 for r in real['ranks'].values())}"
         f"/{real['scans']}", "all", real.get("all_first", True)),
    ]
    res["table"] = [{"metric": a, "value": b, "target": c, "ok": bool(d)} for a, b, c, d in rows]
    w = max(len(r[0]) for r in rows)
    print(f"{'metric':{w}}  {'value':32}  {'target':8}  ok")
    for a, b, c, d in rows:
        print(f"{a:{w}}  {b:32}  {c:8}  {'yes' if d else 'NO'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2, default=float))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
