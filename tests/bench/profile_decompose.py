"""Where the decomposition's CPU goes, by stage (issue 13, decomposition speed).

Run from the repository root::

    python tests/bench/profile_decompose.py [--n 20] [--options '{}']

On ``--n`` evenly spaced PSB train models (the models of ``bench_decompose.py --n``), one
pinned core, ``time.process_time()``: wraps the methods of the decomposer so that each part
fit's CPU is charged to the stage that asked for it -- the root fit, candidate splits' fits
(``try_split``), the reassignment between the halves of an accepted split
(``split-reassign``), merges (``merge``), the final reassignment (``final-reassign``) and the
final refits (``final``: the orthogonal finish) -- and the rest (criterion: surface samples,
inside/outside tests, residuals; split candidates) to ``criterion`` and ``splits``.  Prints
the CPU share and fit count of each stage summed over the models, and the median total.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import pin_one_core, table  # noqa: E402
from bench_decompose import DATA  # noqa: E402

import shapelib  # noqa: E402
from shapelib import decomposition as D  # noqa: E402


class Profiler:
    """Charges CPU to the innermost active stage (fits to the stage that asked for them)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)
        self.fits: dict[str, int] = defaultdict(int)
        self.stack: list[str] = []
        self.mark = time.process_time()

    def _switch(self) -> None:
        now = time.process_time()
        self.cpu[self.stack[-1] if self.stack else "other"] += now - self.mark
        self.mark = now

    def enter(self, name: str) -> None:
        self._switch()
        self.stack.append(name)

    def leave(self) -> None:
        self._switch()
        self.stack.pop()


def instrument(prof: Profiler) -> None:
    cls = D._Decomposer

    def wrap(meth: str, name: Any) -> None:
        orig = getattr(cls, meth)

        def inner(self: Any, *a: Any, **k: Any) -> Any:
            label = name(self, a, k) if callable(name) else name
            prof.enter(label)
            try:
                return orig(self, *a, **k)
            finally:
                prof.leave()
        setattr(cls, meth, inner)

    def fit_label(self: Any, a: Any, k: Any) -> str:
        outer = [s for s in prof.stack if not s.startswith("fit:")]
        stage = outer[-1] if outer else "root"
        if k.get("final"):
            stage = "final"
        label = f"fit:{stage}"
        prof.fits[label] += 1
        return label

    def reassign_label(self: Any, a: Any, k: Any) -> str:
        among = k.get("among", a[2] if len(a) > 2 else None)
        return "split-reassign" if among is not None else "final-reassign"

    wrap("fit", fit_label)
    wrap("reassign", reassign_label)
    wrap("try_split", "try_split")
    wrap("merge", "merge")
    wrap("splits", "splits")
    for m in ("bic", "score", "residuals", "stray2"):
        wrap(m, "criterion")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="PSB models (evenly spaced)")
    ap.add_argument("--options", default="{}", help="decompose() options, JSON")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}; nothing to measure")
        return 0
    opts = json.loads(args.options)
    pin_one_core()
    shapelib.warmup()
    prof = Profiler()
    instrument(prof)
    data = np.load(DATA / "psb-train.npz")
    idx = np.unique(np.linspace(0, len(data["points"]) - 1, args.n).round().astype(int))
    totals = []
    for i in idx:
        x = data["points"][i].astype(float)
        t = time.process_time()
        prof.stack = ["run"]
        prof.mark = t
        shapelib.decompose(x, **opts)
        prof._switch()
        totals.append(time.process_time() - t)
    tot = sum(prof.cpu.values())
    rows = [{"stage": s, "cpu_s": c, "share": c / tot, "fits": prof.fits.get(s, "")}
            for s, c in sorted(prof.cpu.items(), key=lambda kv: -kv[1])]
    print(table(rows, ["stage", "cpu_s", "share", "fits"]))
    print(f"models {len(idx)}; CPU per model median {np.median(totals):.3f} s, "
          f"mean {np.mean(totals):.3f} s; total {tot:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
