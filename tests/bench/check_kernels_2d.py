"""Stress check of the 2D orthogonal-distance kernel (not collected by pytest).

Usage::

    python tests/bench/check_kernels_2d.py [--seeds 229] [--first 0] [--p 1 7] [--points 250]

Runs the comparison of ``test_extended_kernel_residuals_and_jacobian_match_numpy`` (2D,
``eof="orthogonal"``, the test's own case generator ``_ext_case``) over every seed in
``[first, first + seeds)`` and every control count in the ``--p`` range (229 seeds x p = 1..7 =
1,603 cases by default), and checks both implementations against a brute-force distance.
Prints one line per mismatching case and a summary; writes
tests/bench/results/check_kernels_2d.json (``--out`` elsewhere).  Self-contained, so that a copy
runs against an older tree too (the counts before a change).

Mismatches counted per point:

kernel/ref  the compiled residual differs from the numpy reference's by more than the test's
            tolerance (``rtol=1e-11, atol=1e-12 max|r_ref|``), or a Jacobian column by more than
            ``1e-9`` of the column's scale;
brute       ``|r|`` (unweighted) of the kernel or the reference differs from the distance to the
            curve found by brute force by more than ``1e-9`` of the largest semi-axis.  Brute
            force: the nearest of 200,000 curve vertices (equally spaced in the polar angle),
            then a bounded scalar minimisation of the distance between its two neighbours.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "shapelib"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS, machine  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from test_kernels import _ext_case  # noqa: E402

import shapelib.contour as contour  # noqa: E402
from shapelib.contour import curve_points  # noqa: E402

#: Vertices of the brute-force curve.
DENSE = 200_000
#: Brute-force tolerance, relative to the largest semi-axis.
BRUTE_TOL = 1e-9


def brute_distance(size: np.ndarray, controls: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distances (N,) from object-frame points ``p`` (N, 2) to the curve, by brute force: the
    nearest of ``DENSE`` vertices, then golden-section search between its neighbours (all
    points at once, to the rounding of the angle)."""
    t = np.linspace(-np.pi, np.pi, DENSE, endpoint=False)
    d, k = cKDTree(curve_points(size, controls, t).s).query(p)
    h = 2.0 * np.pi / DENSE

    def dist(tt: np.ndarray) -> np.ndarray:
        return np.linalg.norm(curve_points(size, controls, tt).s - p, axis=1)

    lo, hi = t[k] - h, t[k] + h
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = dist(x1), dist(x2)
    for _ in range(90):
        left = f1 < f2  # the minimum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + g * (hi - lo))
        x1n = np.where(left, hi - g * (hi - lo), x2)
        x1, x2 = x1n, x2n
        f1, f2 = dist(x1), dist(x2)
    return np.minimum(np.minimum(f1, f2), d)


def check_case(seed: int, p: int, n: int) -> dict:
    """Mismatch counts of one seeded 2D orthogonal case."""
    weighted = (seed + p) % 2 == 1
    prob, theta = _ext_case(seed, 2, "orthogonal", p, weighted, n=n)
    r_ref, j_ref = prob.evaluate_numpy(theta)
    r, j = prob.evaluate(theta)
    tol = 1e-11 * np.abs(r_ref) + 1e-12 * np.abs(r_ref).max()
    bad_r = np.abs(r - r_ref) > tol
    scale = np.maximum(np.abs(j_ref).max(axis=0), 1e-300)
    bad_j = (np.abs(j - j_ref) / scale > 1e-9).any(axis=1)
    sw = prob.sqrt_w if prob.sqrt_w is not None else np.ones(len(r))
    par = prob.unpack(theta)
    pts = (prob.x - par.translation) @ par.rotation
    d = brute_distance(par.size, par.controls, pts)
    btol = BRUTE_TOL * float(np.max(par.size))
    err_k = np.abs(np.abs(r / sw) - d)
    err_ref = np.abs(np.abs(r_ref / sw) - d)
    return {"seed": seed, "p": p, "weighted": weighted,
            "kernel_ref_points": int(np.sum(bad_r | bad_j)),
            "kernel_ref_max": float(np.max(np.abs(r - r_ref) / sw)),
            "jacobian_points": int(np.sum(bad_j)),
            "brute_kernel_points": int(np.sum(err_k > btol)),
            "brute_ref_points": int(np.sum(err_ref > btol)),
            "brute_kernel_max": float(err_k.max()), "brute_ref_max": float(err_ref.max()),
            "bad_points": [int(i) for i in np.flatnonzero(bad_r | bad_j | (err_k > btol)
                                                          | (err_ref > btol))[:10]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=229)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--p", type=int, nargs=2, default=(1, 7), metavar=("LO", "HI"))
    ap.add_argument("--points", type=int, default=250)
    ap.add_argument("--out", default=str(RESULTS / "check_kernels_2d.json"))
    args = ap.parse_args()
    c0 = time.process_time()
    rows = []
    for seed in range(args.first, args.first + args.seeds):
        for p in range(args.p[0], args.p[1] + 1):
            row = check_case(seed, p, args.points)
            rows.append(row)
            if row["kernel_ref_points"] or row["brute_kernel_points"] or row["brute_ref_points"]:
                print(f"seed {seed:5d} p {p}  kernel/ref {row['kernel_ref_points']:3d} "
                      f"(max {row['kernel_ref_max']:.1e})  brute: kernel "
                      f"{row['brute_kernel_points']:3d} (max {row['brute_kernel_max']:.1e}), "
                      f"ref {row['brute_ref_points']:3d} (max {row['brute_ref_max']:.1e})  "
                      f"points {row['bad_points']}", flush=True)
    summary = {
        "cases": len(rows), "points_per_case": args.points,
        "foot_grid": contour.FOOT_GRID, "foot_steps": contour.FOOT_STEPS,
        "foot_tol": getattr(contour, "FOOT_TOL", None),  # absent before the safeguarded search
        "kernel_ref_cases": sum(r["kernel_ref_points"] > 0 for r in rows),
        "kernel_ref_points": sum(r["kernel_ref_points"] for r in rows),
        "kernel_ref_max": max(r["kernel_ref_max"] for r in rows),
        "brute_kernel_cases": sum(r["brute_kernel_points"] > 0 for r in rows),
        "brute_kernel_points": sum(r["brute_kernel_points"] for r in rows),
        "brute_kernel_max": max(r["brute_kernel_max"] for r in rows),
        "brute_ref_cases": sum(r["brute_ref_points"] > 0 for r in rows),
        "brute_ref_points": sum(r["brute_ref_points"] for r in rows),
        "brute_ref_max": max(r["brute_ref_max"] for r in rows),
        "cpu_s": time.process_time() - c0,
    }
    print("\ncases {cases}  kernel/ref mismatches: {kernel_ref_cases} cases, "
          "{kernel_ref_points} points (max {kernel_ref_max:.1e})\n"
          "brute force: kernel {brute_kernel_cases} cases, {brute_kernel_points} points "
          "(max {brute_kernel_max:.1e}); reference {brute_ref_cases} cases, "
          "{brute_ref_points} points (max {brute_ref_max:.1e})".format(**summary))
    Path(args.out).write_text(json.dumps({"machine": machine(), "args": vars(args),
                                          "summary": summary, "cases": rows}, indent=1))


if __name__ == "__main__":
    main()
