"""CPU of :func:`shapelib.descriptors.distance_moments` (every 3D upload's signature pays it),
against the formula it replaced, interleaved in the same minutes.

Run from the repository root::

    OMP_NUM_THREADS=1 python tests/bench/bench_distance_moments.py [--n 40] [--rounds 3]

On ``--n`` Princeton Shape Benchmark training models (2,048 points each, so 2,048 x 512
pairs, ``../shared/data/psb-train.npz``), each round times, one after the other, the old
formula (a normalised distance matrix and ``d**k`` per power: the reference of
``tests/shapelib/test_descriptors_distance.py``, imported from there), the numpy blocks and
the compiled kernels, with CPU time (``time.process_time``) per call, and records the largest
relative difference of each from the old values.  Prints a table (median over the rounds of
the per-call mean) and writes ``results/distance_moments.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(REPO / "tests" / "shapelib"))

from _common import table, write_json  # noqa: E402
from test_descriptors_distance import reference  # noqa: E402

from shapelib import _kernels  # noqa: E402
from shapelib.descriptors import distance_moments  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "psb-train.npz"
if not DATA.is_file():
    DATA = Path("/work/shared/data/psb-train.npz")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40, help="PSB models per round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if not DATA.is_file():
        raise SystemExit(f"needs {DATA} (the shared real data)")
    pts = np.load(DATA)["points"][: args.n].astype(np.float64)
    old = [reference(x) for x in pts]
    variants = {"old formula": lambda x: reference(x)}
    for k in ("numpy", "numba") if _kernels.HAVE_NUMBA else ("numpy",):
        def run(x: np.ndarray, _k: str = k) -> np.ndarray:
            with _kernels.use(_k):
                return distance_moments(x)
        run(pts[0])  # (the compiled kernels loaded)
        variants[f"new, {k}"] = run
    times: dict[str, list[float]] = {v: [] for v in variants}
    diff = dict.fromkeys(variants, 0.0)
    for _ in range(args.rounds):
        for name, fn in variants.items():
            t = time.process_time()
            got = [fn(x) for x in pts]
            times[name].append((time.process_time() - t) / len(pts))
            diff[name] = max(diff[name], max(float(np.max(np.abs(g / o - 1.0)))
                                             for g, o in zip(got, old, strict=True)))
    rows = [{"variant": v, "cpu_ms_per_call": float(np.median(t) * 1e3),
             "max_rel_diff_from_old": diff[v]} for v, t in times.items()]
    print(table(rows, ["variant", "cpu_ms_per_call", "max_rel_diff_from_old"]))
    load = os.getloadavg()
    print(f"\n{args.n} PSB models x {args.rounds} rounds; load average {load[0]:.1f}")
    path = write_json("distance_moments", {"config": vars(args), "loadavg": load,
                                           "rows": rows})
    print(f"wrote {path.relative_to(REPO)}")


if __name__ == "__main__":
    main()
