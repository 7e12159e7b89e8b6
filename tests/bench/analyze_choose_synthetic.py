"""Do the surface-distance choices keep bench_fit's synthetic recoveries?  (issue 12 item 2)

Run from the repository root (a minute or two of CPU)::

    python tests/bench/analyze_choose_synthetic.py [--shapes 20] [--out choose_synthetic]

An analysis, not a feature: the companion of ``analyze_stability_search.py``'s
``choose_criterion`` variants.  Each 3D case of ``bench_fit.py`` (its shapes, seeds, 2,000
points, recovered = mean surface distance to the truth within 1 % of the largest semi-axis,
:func:`bench_fit.run_case`) is fitted with the default ``TOL.choose_criterion="eof"`` and
with each variant, in one process, one after the other per case (so the CPU figures share the
same minutes).  A variant that would become the default must keep every ``bench_fit`` target
(``bench_fit.TARGETS``).

Prints a table and writes ``tests/bench/results/<out>.json``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402
from analyze_stability_search import _set_tol  # noqa: E402
from bench_fit import CASES, TARGETS, run_case  # noqa: E402

import shapelib  # noqa: E402

#: name -> TOL overrides
VARIANTS: dict[str, dict[str, Any]] = {
    "default (eof)": {},
    "choose_criterion=surface": {"choose_criterion": "surface"},
    "choose_criterion=ties": {"choose_criterion": "ties"},
    "choose_criterion=ties, tie_z=10": {"choose_criterion": "ties", "tie_z": 10.0},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=int, default=20)
    ap.add_argument("--out", default="choose_synthetic")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    shapelib.fit(shapelib.generate(n=500, seed=0))
    rows = []
    for case, kw in CASES.items():
        for name, tol in VARIANTS.items():
            old = _set_tol(tol)
            try:
                r = run_case(case, kw, args.shapes, {})
            finally:
                _set_tol(old)
            r.update({"variant": name, "target_recovered": TARGETS[case][0],
                      "met": r["recovered"] >= TARGETS[case][0]})
            rows.append(r)
            print(f"  {case} / {name}: {r['recovered']:.0%}", file=sys.stderr, flush=True)
    cols = ["case", "variant", "recovered", "target_recovered", "met", "cpu_median_ms",
            "median_err_pct", "max_err_pct"]
    print(table(rows, cols))
    path = write_json(args.out, {"config": {"shapes": args.shapes, "pinned_one_core": pinned,
                                            "argv": list(sys.argv[1:] if argv is None
                                                         else argv)},
                                 "rows": rows})
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
