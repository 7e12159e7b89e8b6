"""Benchmark of extended superquadrics (issue 3).  Not collected by pytest.

Usage::

    python tests/bench/bench_extended.py [--quick]

Prints a table per section and writes tests/bench/results/extended.json.

Sections
--------
3d      Asymmetric shapes (random spline exponents over latitude and longitude), 4,000 points,
        0.5% noise, random poses: mean surface distance to the truth of the best plain fit and
        of the progressive extended fit (relative to the largest semi-axis); wall and CPU time
        of the extended fit (one BLAS thread; CPU time is the one-core cost on a shared box).
2d      Momocs outlines: mean RMS contour error (relative to the outline's RMS radius) against
        control points, against elliptic Fourier descriptors (pyefd) at equal parameter counts.
snowman Two stacked spheres: single extended fit against segment_fit.
foot    footbones.ply: single extended fit against segment_fit (RMS radial error).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

import shapelib  # noqa: E402
from shapelib.extended import ExtendedParams, generate_extended  # noqa: E402
from shapelib.metrics import surface_distance  # noqa: E402


def bench_3d(n_shapes: int) -> dict:
    rng = np.random.default_rng(2024)
    rows = []
    for s in range(n_shapes):
        size = rng.uniform(0.5, 1.0, 3)
        ce = rng.uniform(0.4, 1.6, rng.integers(3, 5))
        co = rng.uniform(0.4, 1.6, rng.integers(3, 6))
        pts, truth = generate_extended(size=size, controls_eta=ce, controls_omega=co, n=4000,
                                       noise=0.005, pose="random", seed=s)
        plain = shapelib.fit(pts)
        t, c = time.perf_counter(), time.process_time()
        ext = shapelib.fit(pts, model="extended", control_points=(1, 10))
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        full = shapelib.fit(pts, model="extended", control_points=(1, 10), patience=10,
                            rel_tol=0.0)
        wall_f, cpu_f = time.perf_counter() - t, time.process_time() - c
        amax = float(size.max())
        rows.append({
            "shape": s, "plain_rel": surface_distance(plain.params, truth) / amax,
            "ext_rel": surface_distance(ext.params, truth) / amax,
            "full_rel": surface_distance(full.params, truth) / amax,
            "p": ext.metrics["control_points"], "levels": len(ext.history),
            "wall_s": wall, "cpu_s": cpu, "full_wall_s": wall_f, "full_cpu_s": cpu_f,
            "full_levels": len(full.history),
        })
        r = rows[-1]
        print(f"  shape {s:2d}: plain {r['plain_rel']:.4f}  ext {r['ext_rel']:.4f} "
              f"(p={r['p']}, {r['wall_s']:.2f}s wall, {r['cpu_s']:.2f}s cpu)  full-to-10 "
              f"{r['full_rel']:.4f} ({r['full_cpu_s']:.2f}s cpu)", flush=True)
    keys = ("plain_rel", "ext_rel", "full_rel", "wall_s", "cpu_s", "full_wall_s", "full_cpu_s")
    summary = {f"mean_{k}": float(np.mean([r[k] for r in rows])) for k in keys[:3]}
    summary.update({f"median_{k}": float(np.median([r[k] for r in rows])) for k in keys})
    summary["max_ext_rel"] = float(max(r["ext_rel"] for r in rows))
    summary["ratio_ext_over_plain"] = summary["mean_ext_rel"] / summary["mean_plain_rel"]
    return {"rows": rows, "summary": summary}


def _contour_rms(xy: np.ndarray, model) -> float:
    """RMS nearest distance from the outline points to a dense polyline of the model (the
    same measure as for EFD)."""
    from scipy.spatial import cKDTree

    line = model.mesh(1000) if hasattr(model, "mesh") else model.polyline(4000)
    d, _ = cKDTree(line).query(xy)
    return float(np.sqrt(np.mean(d**2)))


def _efd_rms(xy: np.ndarray, order: int) -> float:
    import pyefd
    from scipy.spatial import cKDTree

    closed = np.vstack([xy, xy[:1]])
    coeffs = pyefd.elliptic_fourier_descriptors(closed, order=order, normalize=False)
    a0, c0 = pyefd.calculate_dc_coefficients(closed)
    rec = pyefd.reconstruct_contour(coeffs, locus=(a0, c0), num_points=2000)
    d, _ = cKDTree(rec).query(xy)
    return float(np.sqrt(np.mean(d**2)))


def bench_2d(per_file: int, levels: tuple[int, ...]) -> dict:
    files = sorted((DATA / "outlines").glob("*.jsonl"))
    if not files:
        return {"skipped": f"no outlines under {DATA / 'outlines'}"}
    errs: dict[int, list[float]] = {p: [] for p in levels}
    efd: dict[int, list[float]] = {p: [] for p in levels}
    plain_e: list[float] = []
    for f in files:
        lines = f.read_text().splitlines()[:per_file]
        for line in lines:
            xy = np.asarray(json.loads(line)["points"], float)
            rms_r = float(np.sqrt(np.mean(np.sum((xy - xy.mean(0)) ** 2, axis=1))))
            plain_e.append(_contour_rms(xy, shapelib.fit(xy)) / rms_r)
            for p in levels:
                res = shapelib.fit(xy, model="extended", control_points=(1, p), patience=p,
                                   rel_tol=0.0)
                errs[p].append(_contour_rms(xy, res.params) / rms_r)
                # equal parameter count: 5 + p extended vs 4 * order + 2 (EFD + centre)
                order = max(1, round((5 + p - 2) / 4))
                efd[p].append(_efd_rms(xy, order) / rms_r)
    table = {p: {"n_params": 5 + p, "ext_rel": float(np.mean(errs[p])),
                 "efd_order": max(1, round((5 + p - 2) / 4)),
                 "efd_params": 4 * max(1, round((5 + p - 2) / 4)) + 2,
                 "efd_rel": float(np.mean(efd[p]))} for p in levels}
    for p in levels:
        t = table[p]
        print(f"  p={p:2d} ({t['n_params']:2d} params): extended {t['ext_rel']:.4f}   EFD "
              f"order {t['efd_order']} ({t['efd_params']} params) {t['efd_rel']:.4f}")
    out = {"plain_rel": float(np.mean(plain_e)), "levels": table,
           "n_outlines": len(plain_e), "files": [f.name for f in files]}
    best = min(table[p]["ext_rel"] for p in levels)
    print(f"  plain superellipse {out['plain_rel']:.4f}; best extended / plain = "
          f"{best / out['plain_rel']:.3f}")
    return out


def bench_snowman() -> dict:
    from shapelib.segment import UnionSurface, segment_fit

    def sphere(r, c):
        return ExtendedParams(size=[r, r, r], controls_eta=[1.0], controls_omega=[1.0],
                              translation=c)

    truth = UnionSurface([sphere(1.0, [0, 0, 0]), sphere(0.7, [0, 0, 1.5])])
    pts = truth.sample_surface(3000, seed=1) + np.random.default_rng(0).normal(0, 0.005,
                                                                            (3000, 3))
    t = time.perf_counter()
    seg = segment_fit(pts)
    out = {"single_rel": surface_distance(seg.root.fit, truth), "parts": len(seg.parts),
           "seg_rel": surface_distance(seg, truth), "time_s": time.perf_counter() - t}
    out["ratio"] = out["seg_rel"] / out["single_rel"]
    print(f"  single extended {out['single_rel']:.5f}  segmented ({out['parts']} parts) "
          f"{out['seg_rel']:.5f}  ratio {out['ratio']:.3f}  ({out['time_s']:.1f}s)")
    return out


def bench_foot(n: int) -> dict:
    from shapelib.segment import segment_fit

    path = DATA / "scans" / "footbones.ply"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    pts = shapelib.load_points(path, n_samples=n, seed=0)
    t = time.perf_counter()
    seg = segment_fit(pts, max_depth=4, min_gain=0.1)
    out = {"single_rms": seg.single_rms_radial, "seg_rms": seg.rms_radial,
           "parts": len(seg.parts), "n_params": seg.n_params, "time_s": time.perf_counter() - t}
    print(f"  single rms radial {out['single_rms']:.4f}  segmented ({out['parts']} parts, "
          f"{out['n_params']} params) {out['seg_rms']:.4f}  ({out['time_s']:.1f}s)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer shapes and outlines")
    args = ap.parse_args()
    q = args.quick
    results: dict = {"quick": q}
    print("3D asymmetric shapes (surface distance / largest semi-axis)")
    results["3d"] = bench_3d(4 if q else 20)
    s = results["3d"]["summary"]
    print(f"  mean plain {s['mean_plain_rel']:.4f}  mean extended {s['mean_ext_rel']:.4f} "
          f"(ratio {s['ratio_ext_over_plain']:.3f}, max {s['max_ext_rel']:.4f})  median "
          f"time {s['median_wall_s']:.2f}s wall / {s['median_cpu_s']:.2f}s cpu; full to p=10 "
          f"{s['median_full_cpu_s']:.2f}s cpu")
    print("2D Momocs outlines (RMS contour error / RMS radius)")
    results["2d"] = bench_2d(3 if q else 10, (1, 2, 4, 6, 10) if not q else (2, 6))
    print("Snowman (mean surface distance to the truth)")
    results["snowman"] = bench_snowman()
    print("Footbones scan")
    results["foot"] = bench_foot(1500 if q else 4000)
    out = ROOT / "tests" / "bench" / "results" / "extended.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
