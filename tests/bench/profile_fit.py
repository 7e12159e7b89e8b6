"""Where the default plain fit spends its CPU on real shapes: a stage breakdown.

Run from the repository root::

    python tests/bench/profile_fit.py [--n 50] [--seed 2026] [--out profile_fit]

Fits the first ``--n`` PSB training models of bench_real's seeded class-stratified order
(their 2,048 points as given, default ``shapelib.fit(points)``), pinned to one core, BLAS
threads 1, after :func:`shapelib.warmup`.  Every stage function of the pipeline is wrapped
by a timer of ``time.process_time()``; a stage's *self* time excludes the wrapped stages
it calls, so the self times add up to the fits' CPU (the rest of :func:`shapelib.fit` is
``fit (rest)``).  The compiled Marquardt loops are counted apart (``kernel: lm`` single
start, ``kernel: lm_many`` batched starts), with their calls and evaluations (one
evaluation = residuals and normal equations of every point of the call).  Prints a
markdown table and writes ``tests/bench/results/<out>.json``.  Needs ``../shared/data``.  It
measures the checkout it lives in (it puts its own repository first on ``sys.path``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
import warnings
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import pin_one_core, table, write_json  # noqa: E402
from bench_real import DATA, stratified_order  # noqa: E402

import shapelib  # noqa: E402
from shapelib import _kernels, fit_em, fit_lsq, fit_select, fit_starts  # noqa: E402

marquardt = importlib.import_module("shapelib._kernels.marquardt")  # the module, not the
# function of the same name that shapelib._kernels exports

#: (module, attribute, label) of every wrapped stage; a module that imported the function
#: by name is patched too (see :func:`install`).
STAGES = [
    (fit_lsq, "detect_strays", "strays (k-NN density)"),
    (fit_lsq, "moment_starts", "moment starts"),
    (fit_starts, "probe", "probe (batched starts)"),
    (fit_lsq, "converge_subsampled", "converge on subsamples"),
    (fit_lsq, "polish_all", "polish on all points"),
    (fit_lsq, "local_noise", "local noise"),
    (fit_lsq, "wide_starts", "wide starts (escalation)"),
    (fit_select, "choose", "choose"),
    (fit_lsq, "robust_stage", "robust stage (EM)"),
    (fit_lsq, "_orthogonal_polish", "orthogonal finish"),
    (fit_lsq, "partial_view", "partial-view test"),
    (fit_lsq, "adequate", "adequacy test"),
    (fit_lsq, "_rms", "rms radial"),
    (fit_em, "em", "em"),
]


class Timers:
    """Inclusive and self CPU time per label, with a call stack to subtract children."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.own: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.nfev: dict[str, int] = defaultdict(int)
        self.stack: list[list[float]] = []

    def wrap(self, label: str, fn: Callable[..., Any], nfev_at: int | None = None
             ) -> Callable[..., Any]:
        def timed(*a: Any, **k: Any) -> Any:
            self.stack.append([0.0])
            c0 = time.process_time()
            try:
                out = fn(*a, **k)
            finally:
                dt = time.process_time() - c0
                child = self.stack.pop()[0]
                if self.stack:
                    self.stack[-1][0] += dt
                self.total[label] += dt
                self.own[label] += dt - child
                self.calls[label] += 1
            if nfev_at is not None:
                self.nfev[label] += int(out[nfev_at])
            return out
        return timed


def install(t: Timers) -> None:
    """Wrap every stage (and the compiled loops) in ``t``'s timers."""
    for mod, name, label in STAGES:
        orig = getattr(mod, name)
        w = t.wrap(label, orig)
        for m in (fit_lsq, fit_starts, fit_select, fit_em):
            if getattr(m, name, None) is orig:
                setattr(m, name, w)
    # the compiled loops: lm_many calls lm once per start, so time the jitted loop itself
    # and attribute it by the caller (batched when lm_many is on the stack)
    orig_lm_many = marquardt.lm_many
    orig_loop = marquardt.marquardt
    in_many = [False]

    def loop(*a: Any) -> Any:
        label = (f"kernel: lm_many ({a[1].shape[1]} points)" if in_many[0]
                 else f"kernel: lm ({a[1].shape[1]} points)")
        return t.wrap(label, orig_loop, nfev_at=2)(*a)

    def lm_many(*a: Any) -> Any:
        in_many[0] = True
        try:
            return orig_lm_many(*a)
        finally:
            in_many[0] = False

    marquardt.marquardt = loop
    marquardt.lm_many = lm_many
    _kernels.lm_many = lm_many


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="PSB models (default 50)")
    ap.add_argument("--seed", type=int, default=2026, help="seed of the model selection")
    ap.add_argument("--out", default="profile_fit", help="results JSON name")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"profile_fit: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    shapelib.fit(shapelib.generate(n=500, seed=0))
    data = np.load(DATA / "psb-train.npz")
    pts, labels = data["points"], data["labels"]
    idx = np.sort(stratified_order(labels, args.seed)[:args.n])
    t = Timers()
    install(t)
    cpu, nfev, escalated, robust = [], [], [], []
    for i in idx:
        x = pts[i].astype(float)
        c0 = time.process_time()
        res = t.wrap("fit (rest)", shapelib.fit)(x)
        cpu.append(time.process_time() - c0)
        nfev.append(res.nfev)
        escalated.append(bool(res.metrics["stages"]["escalated"]))
        robust.append(bool(res.metrics["stages"]["robust"]))
    n = len(idx)
    total = float(np.sum(cpu))
    rows = [{"stage": k, "self_ms_per_fit": 1e3 * t.own[k] / n,
             "incl_ms_per_fit": 1e3 * t.total[k] / n, "share": t.own[k] / total,
             "calls_per_fit": t.calls[k] / n,
             "evals_per_fit": t.nfev[k] / n if k in t.nfev else ""}
            for k in sorted(t.own, key=lambda k: -t.own[k])]
    report = {"config": {"n_models": n, "seed": args.seed, "pinned_one_core": pinned,
                         "shapelib": shapelib.__version__,
                         "argv": list(sys.argv[1:] if argv is None else argv)},
              "cpu_median_ms": 1e3 * float(np.median(cpu)),
              "cpu_mean_ms": 1e3 * total / n, "nfev_median": float(np.median(nfev)),
              "escalated_fraction": float(np.mean(escalated)),
              "robust_fraction": float(np.mean(robust)), "stages": rows,
              "load_average": os.getloadavg()}
    print(f"profile_fit: {n} PSB models, CPU median {report['cpu_median_ms']:.1f} ms, mean "
          f"{report['cpu_mean_ms']:.1f} ms (timers included), nfev median "
          f"{report['nfev_median']:.0f}, escalated {report['escalated_fraction']:.2f}, robust "
          f"{report['robust_fraction']:.2f}\n")
    print(table(rows, ["stage", "self_ms_per_fit", "incl_ms_per_fit", "share",
                       "calls_per_fit", "evals_per_fit"]))
    path = write_json(args.out, report)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
