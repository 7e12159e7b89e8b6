"""Benchmark of extended superquadrics (issue 3).  Not collected by pytest.

Usage::

    python tests/bench/bench_extended.py [--quick] [--sections 3d 2d snowman foot] [--shapes N]

Prints a table per section and writes tests/bench/results/extended.json (extended_quick.json
with --quick; a subset of sections adds their names), with the machine and its load average.

Sections
--------
3d      Asymmetric shapes (random spline exponents over latitude and longitude), 4,000 points,
        0.5% noise, random poses: mean surface distance to the truth of the best plain fit and
        of the progressive extended fit (relative to the largest semi-axis); wall and CPU time
        of the extended fit (one BLAS thread; CPU time is the one-core cost on a shared box).
2d      Momocs outlines: mean RMS contour error (relative to the outline's RMS radius) against
        control points, against elliptic Fourier descriptors (pyefd) at equal parameter counts;
        two plain baselines (the default plain fit, and the best plain superellipse found by
        refining every EOF's fit and random restarts in the orthogonal distance), the extended
        fit in eof2 for comparison, and the curve-to-outline distance (the other direction).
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


def _back_rms(xy: np.ndarray, model) -> float:
    """RMS distance the other way: from a dense sampling of the model curve to the outline
    (the closed polyline through the points).  The contour error alone does not see a curve
    that runs off where no point is nearest to it."""
    from scipy.spatial import cKDTree

    closed = np.vstack([xy, xy[:1]])
    k = 20
    dense = np.vstack([closed[:-1] + (closed[1:] - closed[:-1]) * (i / k) for i in range(k)])
    d, _ = cKDTree(dense).query(model.mesh(1000))
    return float(np.sqrt(np.mean(d**2)))


def _best_plain(xy: np.ndarray, level1: ExtendedParams, seed: int, restarts: int = 12
                ) -> ExtendedParams:
    """The best plain superellipse we can find for the contour error: level 1 of the extended
    fit (the default plain fit refined in the orthogonal distance), the plain fits of every
    other EOF and ``restarts`` random poses, each refined by LM in the orthogonal distance.
    A plain model with constant exponent (p = 1) in the same bounds as the plain fitter."""
    from scipy.spatial import cKDTree

    from shapelib.eof import EOF_NAMES
    from shapelib.fit_extended import ExtendedProblem, polish_ext
    from shapelib.rotation import rot2d

    centre = xy.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((xy - centre) ** 2, axis=1))))
    xn = (xy - centre) / scale
    prob = ExtendedProblem(x=xn, eof="orthogonal", counts=(1,))
    starts = [level1.replace(size=level1.size / scale,
                             translation=(level1.translation - centre) / scale)]
    for eof in EOF_NAMES:
        q = shapelib.fit(xn, eof=eof, robust=False, seed=seed).params
        starts.append(ExtendedParams.from_plain(q))
    rng = np.random.default_rng(seed)
    for _ in range(restarts):
        rot, tr = rot2d(float(rng.uniform(0, np.pi))), rng.normal(0, 0.15, 2)
        size = np.percentile(np.abs((xn - tr) @ rot), 90, axis=0)
        starts.append(ExtendedParams(size=np.maximum(size, 0.05),
                                     controls=[float(rng.uniform(0.3, 1.7))], rotation=rot,
                                     translation=tr))
    best, best_e = starts[0], np.inf
    for st in starts:
        th, _, _, _ = polish_ext(prob, prob.pack(st), 200)
        m = prob.unpack(th)
        d, _ = cKDTree(m.polyline(4000)).query(xn)
        e = float(np.sqrt(np.mean(d**2)))
        if e < best_e:
            best, best_e = m, e
    return best.replace(size=best.size * scale, translation=best.translation * scale + centre)


def bench_2d(per_file: int, levels: tuple[int, ...]) -> dict:
    files = sorted((DATA / "outlines").glob("*.jsonl"))
    if not files:
        return {"skipped": f"no outlines under {DATA / 'outlines'}"}
    errs: dict[int, list[float]] = {p: [] for p in levels}
    efd: dict[int, list[float]] = {p: [] for p in levels}
    rows: list[dict] = []
    pmax = max(levels)
    for f in files:
        lines = f.read_text().splitlines()[:per_file]
        for i, line in enumerate(lines):
            xy = np.asarray(json.loads(line)["points"], float)
            rms_r = float(np.sqrt(np.mean(np.sum((xy - xy.mean(0)) ** 2, axis=1))))
            plain = shapelib.fit(xy)
            row = {"file": f.stem, "index": i, "plain_rel": _contour_rms(xy, plain) / rms_r,
                   "plain_back_rel": _back_rms(xy, plain) / rms_r}
            fits = {}
            for p in levels:
                t = time.process_time()
                res = shapelib.fit(xy, model="extended", control_points=(1, p), patience=p,
                                   rel_tol=0.0)
                fits[p] = res
                row[f"cpu_s_{p}"] = time.process_time() - t
                errs[p].append(_contour_rms(xy, res.params) / rms_r)
                row[f"ext_rel_{p}"] = errs[p][-1]
                # equal parameter count: 5 + p extended vs 4 * order + 2 (EFD + centre)
                order = max(1, round((5 + p - 2) / 4))
                efd[p].append(_efd_rms(xy, order) / rms_r)
            top = fits[pmax]
            row["ext_back_rel"] = _back_rms(xy, top.params) / rms_r
            ray = shapelib.fit(xy, model="extended", eof="eof2", control_points=(1, pmax),
                               patience=pmax, rel_tol=0.0)
            row["ext_eof2_rel"] = _contour_rms(xy, ray.params) / rms_r
            one = fits[1] if 1 in fits else shapelib.fit(xy, model="extended",
                                                          control_points=(1, 1))
            bp = _best_plain(xy, one.params, seed=i)
            row["best_plain_rel"] = _contour_rms(xy, bp) / rms_r
            row["best_plain_back_rel"] = _back_rms(xy, bp) / rms_r
            rows.append(row)
    table = {p: {"n_params": 5 + p, "ext_rel": float(np.mean(errs[p])),
                 "efd_order": max(1, round((5 + p - 2) / 4)),
                 "efd_params": 4 * max(1, round((5 + p - 2) / 4)) + 2,
                 "efd_rel": float(np.mean(efd[p])),
                 "median_cpu_s": float(np.median([r[f"cpu_s_{p}"] for r in rows]))}
             for p in levels}
    for p in levels:
        t = table[p]
        print(f"  p={p:2d} ({t['n_params']:2d} params): extended {t['ext_rel']:.4f}   EFD "
              f"order {t['efd_order']} ({t['efd_params']} params) {t['efd_rel']:.4f}   "
              f"median {t['median_cpu_s']:.2f}s cpu")

    def mean(k: str) -> float:
        return float(np.mean([r[k] for r in rows]))

    out = {"plain_rel": mean("plain_rel"), "best_plain_rel": mean("best_plain_rel"),
           "ext_eof2_rel": mean("ext_eof2_rel"), "levels": table, "n_outlines": len(rows),
           "back": {"plain": mean("plain_back_rel"), "best_plain": mean("best_plain_back_rel"),
                    "extended": mean("ext_back_rel")},
           "files": [f.name for f in files], "rows": rows}
    best = min(table[p]["ext_rel"] for p in levels)
    out["ratio_vs_plain"] = best / out["plain_rel"]
    out["ratio_vs_best_plain"] = best / out["best_plain_rel"]
    per_file = {}
    for f in files:
        rs = [r for r in rows if r["file"] == f.stem]
        per_file[f.stem] = {"plain": float(np.mean([r["plain_rel"] for r in rs])),
                            "best_plain": float(np.mean([r["best_plain_rel"] for r in rs])),
                            "extended": float(np.mean([r[f"ext_rel_{pmax}"] for r in rs]))}
        v = per_file[f.stem]
        print(f"  {f.stem:9s} plain {v['plain']:.4f}  best plain {v['best_plain']:.4f}  "
              f"extended p={pmax} {v['extended']:.4f}")
    out["per_file"] = per_file
    print(f"  plain superellipse (shapelib.fit) {out['plain_rel']:.4f}; best plain found "
          f"{out['best_plain_rel']:.4f}; extended p={pmax} fitted in eof2 "
          f"{out['ext_eof2_rel']:.4f}")
    print(f"  best extended / plain = {out['ratio_vs_plain']:.3f}; / best plain = "
          f"{out['ratio_vs_best_plain']:.3f}")
    print(f"  curve-to-outline RMS: plain {out['back']['plain']:.4f}, best plain "
          f"{out['back']['best_plain']:.4f}, extended {out['back']['extended']:.4f}")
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


SECTIONS = ("3d", "2d", "snowman", "foot")


def main() -> None:
    import os
    import platform

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer shapes and outlines")
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                    help="run only these sections (the JSON name then says which)")
    ap.add_argument("--shapes", type=int, default=None,
                    help="number of 3D shapes (default 4 quick, 20 full)")
    args = ap.parse_args()
    q = args.quick
    results: dict = {"quick": q, "sections": args.sections, "machine": {
        "platform": platform.platform(), "processor": platform.processor(),
        "cpus": os.cpu_count(), "affinity": sorted(os.sched_getaffinity(0)),
        "load_before": os.getloadavg()}}
    if "3d" in args.sections:
        print("3D asymmetric shapes (surface distance / largest semi-axis)")
        results["3d"] = bench_3d(args.shapes or (4 if q else 20))
        s = results["3d"]["summary"]
        print(f"  mean plain {s['mean_plain_rel']:.4f}  mean extended {s['mean_ext_rel']:.4f} "
              f"(ratio {s['ratio_ext_over_plain']:.3f}, max {s['max_ext_rel']:.4f})  median "
              f"time {s['median_wall_s']:.2f}s wall / {s['median_cpu_s']:.2f}s cpu; full to "
              f"p=10 {s['median_full_wall_s']:.2f}s wall / {s['median_full_cpu_s']:.2f}s cpu")
    if "2d" in args.sections:
        print("2D Momocs outlines (RMS contour error / RMS radius)")
        results["2d"] = bench_2d(3 if q else 10, (1, 2, 6, 10) if q else (1, 2, 4, 6, 10))
    if "snowman" in args.sections:
        print("Snowman (mean surface distance to the truth)")
        results["snowman"] = bench_snowman()
    if "foot" in args.sections:
        print("Footbones scan")
        results["foot"] = bench_foot(1500 if q else 4000)
    results["machine"]["load_after"] = os.getloadavg()
    print(f"load average before {results['machine']['load_before']}, after "
          f"{results['machine']['load_after']}")
    name = "extended_quick" if q else "extended"
    if set(args.sections) != set(SECTIONS):
        name += "_" + "_".join(args.sections)
    out = ROOT / "tests" / "bench" / "results" / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
