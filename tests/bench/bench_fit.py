"""Benchmark of the core fit (issue #2 targets).

    python tests/bench/bench_fit.py [--quick] [--shapes 20]

3D superellipsoids, 2,000 surface points, random shapes (sizes 0.3-1.0, exponents 0.2-1.8) in
random poses, one core.  "Recovered" = mean surface-to-surface distance to the true model
within 1% of the largest semi-axis.  Times are wall clock (``median_ms``, ``p99_ms``) and the
fitting thread's CPU time (``cpu_median_ms``: what the fit costs when it has the core to itself,
the figure to read when other jobs share the machine; the load average is recorded).  Every
case is also run with a straight single-start LM on EOF3 (no multi-start, no robust stage)
for comparison.  Prints a markdown table and writes
tests/bench/results/fit.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import pin_one_core, table, write_json  # noqa: E402

import shapelib  # noqa: E402
from shapelib.metrics import surface_distance  # noqa: E402

CASES = {
    "clean": {},
    "1% noise": {"noise": 0.01},
    "1% noise + 20% outliers": {"noise": 0.01, "outliers": 0.2},
    "half-cut partial view + 1% noise": {"noise": 0.01, "partial": True},
    "half view, cylinder (e 0.2, 1) + 1% noise": {"noise": 0.01, "partial": True,
                                                  "eps": (0.2, 1.0)},
    "half view, near-cube (e 0.1, 0.1) + 1% noise": {"noise": 0.01, "partial": True,
                                                     "eps": (0.1, 0.1)},
}
TARGETS = {  # recovered fraction, median ms, p99 ms
    "clean": (1.0, 10, 40),
    "1% noise": (1.0, 10, 40),
    "1% noise + 20% outliers": (1.0, 25, 80),
    "half-cut partial view + 1% noise": (0.8, 25, None),
    "half view, cylinder (e 0.2, 1) + 1% noise": (0.9, None, None),
    "half view, near-cube (e 0.1, 0.1) + 1% noise": (0.9, None, None),
}


def shapes(n: int, seed: int = 2026) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(0.3, 1.0, 3), rng.uniform(0.2, 1.8, 2)) for _ in range(n)]


def run_case(name: str, kw: dict, n_shapes: int, fit_kw: dict) -> dict:
    times, cpu, errs = [], [], []
    kw = dict(kw)
    fixed = kw.pop("eps", None)  # the case's own exponents (random sizes and poses still)
    for i, (size, eps) in enumerate(shapes(n_shapes)):
        eps = eps if fixed is None else np.asarray(fixed)
        pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, seed=1000 + i, **kw)
        t, c = time.perf_counter(), time.thread_time()
        res = shapelib.fit(pts, seed=0, **fit_kw)
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
        errs.append(surface_distance(res.params, truth, n=3000) / float(size.max()))
    t_ms = 1e3 * np.asarray(times)
    e = np.asarray(errs)
    return {"case": name, "recovered": float(np.mean(e < 0.01)),
            "median_ms": float(np.median(t_ms)), "cpu_median_ms": 1e3 * float(np.median(cpu)),
            "p99_ms": float(np.percentile(t_ms, 99)), "median_err_pct": float(100 * np.median(e)),
            "max_err_pct": float(100 * e.max()), "n": n_shapes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 shapes per case")
    ap.add_argument("--shapes", type=int, default=20)
    args = ap.parse_args()
    n = 5 if args.quick else args.shapes
    pinned = pin_one_core()
    load_before = os.getloadavg()
    from shapelib._kernels import warmup

    warmup()  # compile (or load) the numba kernels before anything is timed
    shapelib.fit(shapelib.generate(n=500, seed=0))  # warm up imports and caches
    rows = []
    for name, kw in CASES.items():
        r = run_case(name, kw, n, {})
        tgt = TARGETS[name]
        r.update({"method": "shapelib (multi-start LM + EM)", "target_recovered": tgt[0],
                  "target_median_ms": tgt[1], "target_p99_ms": tgt[2]})
        rows.append(r)
        base = run_case(name, kw, n, {"multistart": False, "robust": False, "eof": "eof3"})
        base["method"] = "single-start LM on EOF3"
        rows.append(base)
        print(f"  {name}: {r['recovered']:.0%} / {r['median_ms']:.1f} ms "
              f"(single-start {base['recovered']:.0%})", file=sys.stderr)
    # 2D superellipse, 500 points
    rng = np.random.default_rng(7)
    t2, c2, e2 = [], [], []
    for i in range(n):
        size, eps = rng.uniform(0.3, 1.0, 2), rng.uniform(0.2, 1.8, 1)
        pts, truth = shapelib.generate_with_truth("superellipse", size=size, eps=eps, n=500,
                                                  noise=0.01, seed=i)
        t, c = time.perf_counter(), time.thread_time()
        res = shapelib.fit(pts, model="superellipse")
        t2.append(time.perf_counter() - t)
        c2.append(time.thread_time() - c)
        e2.append(surface_distance(res.params, truth, n=2000) / float(size.max()))
    rows.append({"case": "2D superellipse, 500 pts, 1% noise", "method": "shapelib",
                 "recovered": float(np.mean(np.asarray(e2) < 0.01)),
                 "median_ms": 1e3 * float(np.median(t2)),
                 "cpu_median_ms": 1e3 * float(np.median(c2)),
                 "p99_ms": 1e3 * float(np.percentile(t2, 99)),
                 "target_median_ms": 3, "n": n})
    # GA, 2,000 points
    tg, cg, eg = [], [], []
    for i, (size, eps) in enumerate(shapes(min(n, 5), seed=99)):
        pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=0.01, seed=i)
        t, c = time.perf_counter(), time.thread_time()
        res = shapelib.fit(pts, optimizer="ga")
        tg.append(time.perf_counter() - t)
        cg.append(time.thread_time() - c)
        eg.append(surface_distance(res.params, truth, n=2000) / float(size.max()))
    rows.append({"case": "GA, 2,000 pts, 1% noise",
                 "method": "GA alone (pop 96, 150 gen, no polish)",
                 "recovered": float(np.mean(np.asarray(eg) < 0.01)),
                 "median_ms": 1e3 * float(np.median(tg)), "p99_ms": 1e3 * float(np.max(tg)),
                 "cpu_median_ms": 1e3 * float(np.median(cg)),
                 "target_median_ms": 2000, "n": len(tg)})
    cols = ["case", "method", "recovered", "median_ms", "cpu_median_ms", "p99_ms",
            "median_err_pct",
            "target_recovered", "target_median_ms", "target_p99_ms"]
    print(table(rows, cols))
    load = {"before": load_before, "after": os.getloadavg()}
    print(f"load average (1, 5, 15 min) before {load_before}, after {load['after']}")
    path = write_json("fit", {"pinned_one_core": pinned, "load_average": load, "rows": rows})
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
