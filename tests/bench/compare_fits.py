"""Same fits, two checkouts: are they bit for bit the same, and which is faster (an A/B).

Run from the repository root::

    python tests/bench/compare_fits.py --base /tmp/base-main [--n 300] [--halves 50]
                                       [--core 1] [--out compare_fits]

Fits the first ``--n`` PSB training models of bench_real's seeded class-stratified order
(2,048 points as given) and both stability halves (:func:`bench_real.make_halves`) of the
first ``--halves`` of them, default ``shapelib.fit(points)``, once with this checkout and once
with ``--base`` (another checkout or worktree of the repository, e.g. ``main``).  The two run
as concurrent processes pinned to the same core (``--core``), so that they share the same
minutes and the same load: the fair CPU comparison on a shared machine.  Each records, per
fit, the parameters, EOF, nfev and success, a digest of the message, stages and config, and
one of the weights, and ``time.process_time()`` around the fit (after
:func:`shapelib.warmup`).

Reported: how many fits are bit for bit identical (parameters, EOF, nfev), how many have the
same message/stages/config and weights, the quantiles of the largest size/exponent change,
how many moved by more than 1e-3, the CPU medians and the median of the per-fit CPU ratios
(this checkout / base).  Prints a summary and writes ``tests/bench/results/<out>.json``.
Needs ``../shared/data``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def worker(root: str, n: int, halves: int, core: int, out: str) -> None:
    """Fit the clouds with the checkout at ``root`` (first on sys.path) and save ``out``."""
    sys.path.insert(0, root)
    sys.path.insert(0, str(Path(root) / "tests" / "bench"))
    from bench_real import DATA, make_halves, stratified_order

    import shapelib

    if not shapelib.__file__.startswith(root):
        raise SystemExit(f"compare_fits: imported {shapelib.__file__}, not {root}")
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    os.sched_setaffinity(0, {core})
    shapelib.warmup()
    shapelib.fit(shapelib.generate(n=500, seed=0))
    data = np.load(DATA / "psb-train.npz")
    pts, labels = data["points"], data["labels"]
    idx = np.sort(stratified_order(labels, 2026)[:n])
    clouds = [pts[i].astype(float) for i in idx]
    for i in idx[:halves]:
        clouds += list(make_halves(pts[i].astype(float), 2026, int(i)))
    vals, digests, wdig, cpu = [], [], [], []
    for x in clouds:
        c0 = time.process_time()
        res = shapelib.fit(x)
        cpu.append(time.process_time() - c0)
        p = res.params
        vals.append(np.concatenate([p.size, p.eps, p.rotation.ravel(), p.translation,
                                    [res.eof, res.nfev, res.success]]))
        text = res.message + repr(sorted(res.metrics["stages"].items())) + repr(res.config)
        digests.append(hashlib.sha256(text.encode()).hexdigest())
        wdig.append(hashlib.sha256(np.ascontiguousarray(res.weights).tobytes()).hexdigest())
    np.savez(out, v=np.stack(vals), h=np.array(digests), w=np.array(wdig), cpu=np.array(cpu),
             load=np.array(os.getloadavg()))


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray], dim: int = 3
            ) -> dict[str, float]:
    """Figures of this checkout's fits ``b`` against the base's ``a`` (see the module doc)."""
    va, vb = a["v"], b["v"]
    same = np.all((va == vb) | (np.isnan(va) & np.isnan(vb)), axis=1)
    shape = 2 * dim - 1  # sizes and exponents (3D: 3 + 2)
    moved = np.max(np.abs(va[:, :shape] - vb[:, :shape]), axis=1)
    q = np.quantile(moved, [0.5, 0.99, 1.0])
    return {"n_fits": len(va), "bit_identical": int(same.sum()),
            "same_message_stages_config": int(np.sum(a["h"] == b["h"])),
            "same_weights": int(np.sum(a["w"] == b["w"])),
            "shape_change_median": float(q[0]), "shape_change_p99": float(q[1]),
            "shape_change_max": float(q[2]), "moved_over_1e-3": int(np.sum(moved > 1e-3)),
            "success_base": float(va[:, -1].mean()), "success_this": float(vb[:, -1].mean()),
            "cpu_median_ms_base": 1e3 * float(np.median(a["cpu"])),
            "cpu_median_ms_this": 1e3 * float(np.median(b["cpu"])),
            "cpu_ratio_median": float(np.median(b["cpu"] / a["cpu"])),
            "cpu_ratio_total": float(b["cpu"].sum() / a["cpu"].sum())}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the other checkout (e.g. a worktree of main)")
    ap.add_argument("--n", type=int, default=300, help="PSB models (default 300)")
    ap.add_argument("--halves", type=int, default=50, help="models whose halves are added")
    ap.add_argument("--core", type=int, default=1, help="the one core both processes share")
    ap.add_argument("--out", default="compare_fits", help="results JSON name")
    ap.add_argument("--worker", nargs=2, metavar=("ROOT", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker[0], args.n, args.halves, args.core, args.worker[1])
        return 0
    sys.path.insert(0, str(HERE))
    from _common import write_json
    from bench_real import DATA

    if not (DATA / "psb-train.npz").exists():
        print(f"compare_fits: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    base = str(Path(args.base).resolve())
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        procs, outs = [], []
        for root in (base, str(ROOT)):
            out = os.path.join(tmp, f"{len(outs)}.npz")
            outs.append(out)
            procs.append(subprocess.Popen(
                [sys.executable, __file__, "--base", base, "--n", str(args.n), "--halves",
                 str(args.halves), "--core", str(args.core), "--worker", root, out],
                env={**env, "PYTHONPATH": root}))
        if any(p.wait() != 0 for p in procs):
            print("compare_fits: a worker failed", file=sys.stderr)
            return 1
        a, b = (dict(np.load(o)) for o in outs)
    fig = compare(a, b)
    report = {"config": {"base": base, "this": str(ROOT), "n_models": args.n,
                         "halves_of": args.halves, "core": args.core,
                         "argv": list(sys.argv[1:] if argv is None else argv)},
              "load_average": {"base_end": a["load"].tolist(), "this_end": b["load"].tolist()},
              **fig}
    print(json.dumps(fig, indent=1))
    print(f"wrote {write_json(args.out, report)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
