"""Benchmark of the multi-part decomposition (issue 13 item 1): surface distance and speed.

Run from the repository root::

    python tests/bench/bench_decompose.py [--n N] [--seed 2026] [--out decompose]
                                          [--skip-scans] [--skip-extended]

One core (the process pins itself); CPU time is ``time.process_time()`` around each
:func:`shapelib.decompose` call after :func:`shapelib.warmup`.  Prints a markdown table and
writes ``tests/bench/results/<out>.json`` with every figure, the targets and a met flag each.
Needs ``../shared/data`` (exits with a message when absent).

Distance
--------
The mean two-sided surface distance between a model and a cloud, as a fraction of the cloud's
bounding-box diagonal: ``0.5 * (mean_p d(p, model) + mean_s d(s, cloud))`` with ``p`` the
cloud's points, ``d(p, model)`` the distance to the tangent plane at the nearest of 20,000
model-surface samples (:func:`shapelib.metrics.point_to_surface`), and ``s`` 2,000 samples of
the model's surface (for a decomposition, of the union's boundary: part surface inside another
part is not surface), ``d(s, cloud)`` the distance to the tangent plane of the nearest cloud
point (normal from the PCA of its 12 nearest neighbours): second-order accurate, so it does not
floor at the cloud's point spacing as a nearest-point distance would.

Sections
--------
psb
    Every (or ``--n`` evenly spaced) model of the PSB training split (2,048 points as given):
    default ``shapelib.decompose(points)`` and the default single plain ``shapelib.fit``.
    Targets: median distance <= 0.02; median CPU per model <= 1 s.
multipart
    The multi-part classes, by a fixed rule: the 10 classes (with at least 2 models in the run)
    whose median single-plain-fit distance is largest.  On their models the single extended
    fit (``shapelib.fit(points, model="extended")``) is run too.  Target: the decomposition's
    median distance over these models at least 2x lower than the extended fit's.
scans
    The meshes in ``../shared/data/scans``, 2,048 surface samples each
    (``load_points(path, n_samples=2048, seed=0)``).  Target: distance <= 0.02 on each.

The machine is shared: CPU time is the figure to read.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402

import shapelib  # noqa: E402
from shapelib.metrics import point_to_surface  # noqa: E402

DATA = REPO.parent / "shared" / "data"
TARGETS = {"median_distance": 0.02, "median_cpu_s": 1.0, "multipart_ratio": 2.0,
           "scan_distance": 0.02}
N_CLASSES = 10


def cloud_normals(x: np.ndarray, k: int = 12) -> np.ndarray:
    """PCA normals (N, d) of a cloud from each point's ``k`` nearest neighbours."""
    _, nb = cKDTree(x).query(x, k=k)
    q = x[nb] - x[nb].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    return vec[:, :, 0]


def two_sided(model: Any, x: np.ndarray, nrm: np.ndarray, seed: int = 0) -> float:
    """Mean two-sided surface distance of ``model`` and cloud ``x``, over the box diagonal."""
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    d1 = point_to_surface(x, model, n_ref=20000, seed=seed)
    s = model.sample_surface(2000, seed=seed + 1)
    _, j = cKDTree(x).query(s)
    d2 = np.abs(np.einsum("ij,ij->i", s - x[j], nrm[j]))
    return 0.5 * float(d1.mean() + d2.mean()) / diag


def _timed(f, *a, **k) -> tuple[Any, float]:
    t = time.process_time()
    out = f(*a, **k)
    return out, time.process_time() - t


def run_psb(n: int | None) -> list[dict[str, Any]]:
    data = np.load(DATA / "psb-train.npz")
    pts, labels = data["points"], data["labels"]
    idx = np.arange(len(pts)) if n is None else np.unique(
        np.linspace(0, len(pts) - 1, n).round().astype(int))
    rows = []
    for i in idx:
        x = pts[i].astype(float)
        nrm = cloud_normals(x)
        res, cpu = _timed(shapelib.decompose, x)
        single = shapelib.fit(x)
        rows.append({"index": int(i), "label": str(labels[i]), "n_parts": res.n_parts,
                     "cpu_s": cpu, "success": res.success,
                     "distance": two_sided(res, x, nrm), "single": two_sided(single, x, nrm)})
        if len(rows) % 50 == 0:
            print(f"  {len(rows)}/{len(idx)}", flush=True)
    return rows


def multipart_classes(rows: list[dict[str, Any]]) -> list[str]:
    by: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        by[r["label"]].append(r["single"])
    med = {c: float(np.median(v)) for c, v in by.items() if len(v) >= 2}
    return sorted(med, key=lambda c: (-med[c], c))[:N_CLASSES]


def run_extended(rows: list[dict[str, Any]], classes: list[str]) -> None:
    data = np.load(DATA / "psb-train.npz")
    for r in rows:
        if r["label"] in classes:
            x = data["points"][r["index"]].astype(float)
            ext, cpu = _timed(shapelib.fit, x, model="extended")
            r["extended"] = two_sided(ext, x, cloud_normals(x))
            r["extended_cpu_s"] = cpu


def run_scans() -> list[dict[str, Any]]:
    rows = []
    for path in sorted((DATA / "scans").iterdir()):
        x = shapelib.load_points(path, n_samples=2048, seed=0)
        nrm = cloud_normals(x)
        res, cpu = _timed(shapelib.decompose, x)
        single = shapelib.fit(x)
        rows.append({"scan": path.name, "n_parts": res.n_parts, "cpu_s": cpu,
                     "success": res.success, "distance": two_sided(res, x, nrm),
                     "single": two_sided(single, x, nrm)})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None, help="PSB models (evenly spaced; all)")
    ap.add_argument("--out", default="decompose", help="results JSON name")
    ap.add_argument("--skip-scans", action="store_true")
    ap.add_argument("--skip-extended", action="store_true")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}; nothing to measure")
        return 0
    pinned = pin_one_core()
    shapelib.warmup()
    t0 = time.time()
    psb = run_psb(args.n)
    classes = multipart_classes(psb)
    if not args.skip_extended:
        run_extended(psb, classes)
    scans = [] if args.skip_scans else run_scans()
    dist = np.array([r["distance"] for r in psb])
    cpu = np.array([r["cpu_s"] for r in psb])
    mp = [r for r in psb if r["label"] in classes]
    summary: dict[str, Any] = {
        "n_models": len(psb),
        "median_distance": float(np.median(dist)),
        "p90_distance": float(np.quantile(dist, 0.9)),
        "median_single_distance": float(np.median([r["single"] for r in psb])),
        "median_cpu_s": float(np.median(cpu)), "p90_cpu_s": float(np.quantile(cpu, 0.9)),
        "median_parts": float(np.median([r["n_parts"] for r in psb])),
        "success_fraction": float(np.mean([r["success"] for r in psb])),
        "multipart_classes": classes, "multipart_models": len(mp),
        "multipart_median_distance": float(np.median([r["distance"] for r in mp])),
    }
    met = {"median_distance": summary["median_distance"] <= TARGETS["median_distance"],
           "median_cpu_s": summary["median_cpu_s"] <= TARGETS["median_cpu_s"]}
    if mp and not args.skip_extended:
        summary["multipart_median_extended"] = float(np.median([r["extended"] for r in mp]))
        summary["multipart_ratio"] = (summary["multipart_median_extended"]
                                      / summary["multipart_median_distance"])
        met["multipart_ratio"] = summary["multipart_ratio"] >= TARGETS["multipart_ratio"]
    if scans:
        met["scan_distance"] = all(r["distance"] <= TARGETS["scan_distance"] for r in scans)
    cols = ["n_models", "median_distance", "p90_distance", "median_single_distance",
            "median_cpu_s", "p90_cpu_s", "median_parts", "success_fraction",
            "multipart_median_distance", "multipart_median_extended", "multipart_ratio"]
    print(table([summary], cols))
    if scans:
        print(table(scans, ["scan", "n_parts", "distance", "single", "cpu_s", "success"]))
    print("targets met:", met)
    report = {"command": "python tests/bench/bench_decompose.py"
              + ("" if args.n is None else f" --n {args.n}"),
              "pinned_one_core": pinned, "wall_s": time.time() - t0, "targets": TARGETS,
              "met": met, "summary": summary, "scans": scans, "psb": psb}
    path = write_json(args.out, report)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
