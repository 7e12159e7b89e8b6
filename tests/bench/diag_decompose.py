"""Diagnosis of the decomposition's surface distance: which half of it, and how many fits.

Run from the repository root::

    python tests/bench/diag_decompose.py [--n 40] [--options '{"reassign_rounds": 0}'] [--scans]

On ``--n`` evenly spaced PSB train models (the same models as ``bench_decompose.py --n``),
prints per model the parts, CPU time (``time.process_time()``, one pinned core), the two
halves of ``bench_decompose``'s two-sided distance -- cloud-to-model (``d_data``: points the
parts do not reach) and model-to-cloud (``d_model``: part surface hanging off the data),
each over the box diagonal -- their mean (the benchmark's figure) and the number of part
fits; then the medians.  ``--options`` (JSON) are passed to :func:`shapelib.decompose`.
``--scans``: the same for the meshes in ``../shared/data/scans`` (2,048 samples each, as in
``bench_decompose``) instead, with the single plain fit's distance and the result's message.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import pin_one_core, table  # noqa: E402
from bench_decompose import DATA, cloud_normals  # noqa: E402

import shapelib  # noqa: E402
from shapelib.metrics import point_to_surface  # noqa: E402


def halves(model: Any, x: np.ndarray, nrm: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """``(cloud-to-model, model-to-cloud)`` mean distances over the box diagonal, measured
    exactly as ``bench_decompose.two_sided`` (whose value is their mean)."""
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    d1 = point_to_surface(x, model, n_ref=20000, seed=seed)
    s = model.sample_surface(2000, seed=seed + 1)
    _, j = cKDTree(x).query(s)
    d2 = np.abs(np.einsum("ij,ij->i", s - x[j], nrm[j]))
    return float(d1.mean()) / diag, float(d2.mean()) / diag


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40, help="PSB models (evenly spaced)")
    ap.add_argument("--options", default="{}", help="decompose() options, JSON")
    ap.add_argument("--scans", action="store_true", help="the shared scans instead of PSB")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}; nothing to measure")
        return 0
    opts = json.loads(args.options)
    pin_one_core()
    shapelib.warmup()
    if args.scans:
        return scans(opts)
    data = np.load(DATA / "psb-train.npz")
    idx = np.unique(np.linspace(0, len(data["points"]) - 1, args.n).round().astype(int))
    rows = []
    for i in idx:
        x = data["points"][i].astype(float)
        t = time.process_time()
        res = shapelib.decompose(x, **opts)
        cpu = time.process_time() - t
        a, b = halves(res, x, cloud_normals(x))
        rows.append({"index": int(i), "label": str(data["labels"][i]), "n_parts": res.n_parts,
                     "cpu_s": cpu, "d_data": a, "d_model": b, "distance": 0.5 * (a + b),
                     "n_fits": res.metrics["n_fits"]})
    cols = ["index", "label", "n_parts", "cpu_s", "d_data", "d_model", "distance", "n_fits"]
    print(table(rows, cols))
    med = {"options": args.options, **{c: float(np.median([r[c] for r in rows]))
                                       for c in cols[2:]}}
    print(table([med], ["options", *cols[2:]]))
    return 0


def scans(opts: dict[str, Any]) -> int:
    rows = []
    for path in sorted((DATA / "scans").iterdir()):
        x = shapelib.load_points(path, n_samples=2048, seed=0)
        nrm = cloud_normals(x)
        t = time.process_time()
        res = shapelib.decompose(x, **opts)
        cpu = time.process_time() - t
        a, b = halves(res, x, nrm)
        sa, sb = halves(shapelib.fit(x), x, nrm)
        rows.append({"scan": path.name, "n_parts": res.n_parts, "cpu_s": cpu, "d_data": a,
                     "d_model": b, "distance": 0.5 * (a + b), "single": 0.5 * (sa + sb),
                     "n_fits": res.metrics["n_fits"], "message": res.message})
    print(table(rows, ["scan", "n_parts", "cpu_s", "d_data", "d_model", "distance", "single",
                       "n_fits", "message"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
