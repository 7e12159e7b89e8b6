"""Benchmark of the fit on real shapes (issue 12): convergence, speed, stability, squares.

Run from the repository root::

    python tests/bench/bench_real.py [--n N] [--jobs 1] [--seed 2026] [--out real]
                                     [--skip-scans] [--skip-squares] [--only stability,...]

One core (the process pins itself when ``--jobs 1``); CPU time is ``time.process_time()``
around each :func:`shapelib.fit` call, after :func:`shapelib.warmup` (no numba compile timed).
Prints a markdown table and writes ``tests/bench/results/<out>.json`` with every figure, the
targets and a met flag each.  Needs ``../shared/data`` (skips with a message when absent).

Sections
--------
psb
    Convergence and speed on the Princeton Shape Benchmark training split: every model's 2,048
    points as given, default ``shapelib.fit(points)``.  Fraction with ``res.success``
    (target >= 0.97), fraction with an exponent within 1e-3 of ``TOL.eps_min`` /
    ``TOL.eps_max`` (report only), CPU ms per fit (median <= 30, p99 <= 150), nfev median and
    p99, and a tally of ``res.message`` (its first 60 characters, and each ``;`` clause with
    digits masked).
scans
    The meshes in ``../shared/data/scans``, loaded as ``shapelib ingest`` loads them
    (``load_points_info(path, n_samples=4096, seed=0)``, the CLI's ``--samples`` / ``--seed``
    defaults) and fitted with ``seed=0``: success, message, CPU ms and exponents on a bound per
    scan.  Target: every scan converged.
molars
    The 59 labelled primate molars' shipped points (``specimens/primate-molars/points.npz``,
    4,000 each), default fit: success, exponents on a bound, CPU ms (report only).
stability ("two halves")
    Each PSB model's 2,048 points are split by a seeded permutation into two disjoint halves
    of 1,024.  Each half gets its own uniform random rotation (``Rotation.random``), a scale
    log-uniform in [0.1, 10], a translation of N(0, 10) times its scaled RMS radius per axis,
    and Gaussian noise of sigma = 1 % of the half's RMS radius about its centroid (per
    coordinate, added before the pose so that it is 1 % of the shape whatever the scale: the
    noise level of the synthetic benchmarks, a little above the sampling jitter of a 1,024-point
    half).  All randomness of model ``i`` comes from ``default_rng([seed, i])`` with ``i`` the
    model's index in the file, so a ``--n`` run sees exactly the halves of the full run.  Both
    halves are fitted with the default fit.  On the coarse (parameter-only) level of the
    default 3D signature space, and, for information, on the full default signature: for each
    model the rank of ``B_i`` among all half-B vectors when querying with ``A_i`` (L2), and of
    ``A_i`` among the half-A vectors querying with ``B_i``.  Ranks are 1-based and ties count
    against the pair.  Reported: the fraction of (model, direction) with rank <= k, the top
    1 % (k = max(1, N // 100): 9 of 904; target >= 0.95), median and worst rank, and the ratio
    of the median within-pair distance to the median distance between different models'
    halves (``A_i`` vs ``B_j``, i != j; target <= 0.1).
squares
    A 2D square outline (superellipse, sizes 1 and 1, exponent 0.1, 200-500 points, 1 % noise)
    in 20 random poses (rotation, scale log-uniform in [0.1, 10], translation) x 5 fit seeds.
    "Square" = fitted exponent < 1 and the two sizes within 5 % (not the pi/4-turned diamond).
    The angle of ``res.canonical()`` minus the known pose angle, modulo 90 degrees, should be
    the same for every fit: target all square and the angles within 1 degree of each other
    (circular range modulo 90 degrees).

The machine is shared: CPU time is the figure to read; the load average is recorded.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402

import shapelib  # noqa: E402
from shapelib.defaults import TOL  # noqa: E402
from shapelib.rotation import angle2d, rot2d  # noqa: E402
from shapelib.signature import DEFAULT_SPACES, coarse, get_space, signature  # noqa: E402

DATA = REPO.parent / "shared" / "data"
SPACE_3D = DEFAULT_SPACES[3]
BOUND_TOL = 1e-3  # an exponent this close to TOL.eps_min / eps_max sits on the bound
INGEST_SAMPLES, INGEST_SEED = 4096, 0  # ``shapelib ingest`` defaults (--samples, --seed)

#: (section, figure) -> (comparison, target).
TARGETS: dict[tuple[str, str], tuple[str, float]] = {
    ("psb", "success_fraction"): (">=", 0.97),
    ("psb", "cpu_median_ms"): ("<=", 30.0),
    ("psb", "cpu_p99_ms"): ("<=", 150.0),
    ("scans", "success_fraction"): (">=", 1.0),
    ("stability", "coarse_top1pct_fraction"): (">=", 0.95),
    ("stability", "coarse_distance_ratio"): ("<=", 0.1),
    ("squares", "square_fraction"): (">=", 1.0),
    ("squares", "angle_spread_deg"): ("<=", 1.0),
}


# ---------------------------------------------------------------------------- helpers
def stratified_order(labels: Sequence[Any], seed: int) -> np.ndarray:
    """A seeded order of all items that interleaves the classes.

    Each class's members are shuffled, the classes are put in a shuffled order, and the order
    takes one member of every class that still has one, round after round.  The first N items
    are therefore a class-balanced subset (class counts differ by at most one, until the small
    classes run out).
    """
    lab = np.asarray(labels)
    rng = np.random.default_rng(seed)
    classes = sorted(set(lab.tolist()))
    members = [list(rng.permutation(np.flatnonzero(lab == c))) for c in classes]
    members = [members[k] for k in rng.permutation(len(classes))]
    out: list[int] = []
    depth = 0
    while len(out) < len(lab):
        out.extend(int(m[depth]) for m in members if depth < len(m))
        depth += 1
    return np.asarray(out, dtype=int)


def pair_ranks(query: np.ndarray, gallery: np.ndarray) -> np.ndarray:
    """1-based rank of ``gallery[i]`` among all gallery rows for ``query[i]`` (L2).

    Rank 1 means the partner is the nearest.  Rows that are not finite (a fit that raised)
    are infinitely far, and ties count against the partner: ``rank = #{j : d_ij <= d_ii}``.
    """
    q = np.asarray(query, float)
    g = np.asarray(gallery, float)
    d = cdist(q, g)
    d[~np.isfinite(d)] = np.inf
    own = np.diag(d).copy()
    ranks = (d <= own[:, None]).sum(axis=1)
    ranks[~np.isfinite(own)] = len(g)  # a lost pair is last
    return ranks.astype(int)


def distance_ratio(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Median ``|A_i - B_i|``, median ``|A_i - B_j|`` (i != j) and their ratio (finite rows)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    a, b = a[ok], b[ok]
    d = cdist(a, b)
    within = float(np.median(np.diag(d)))
    between = float(np.median(d[~np.eye(len(a), dtype=bool)]))
    return {"within_median": within, "between_median": between,
            "ratio": within / between if between > 0 else float("inf")}


def circular_spread(angles: Sequence[float], period: float = 90.0) -> float:
    """Range of ``angles`` on a circle of circumference ``period`` (same units).

    The smallest arc that holds every angle: ``period`` minus the largest gap between
    neighbours once the angles are reduced modulo ``period`` and sorted.
    """
    a = np.sort(np.mod(np.asarray(angles, float), period))
    if a.size < 2:
        return 0.0
    gaps = np.diff(np.concatenate([a, [a[0] + period]]))
    return float(period - gaps.max())


def circular_offset(angle: float, period: float = 90.0) -> float:
    """``angle`` reduced modulo ``period`` into ``[-period/2, period/2)``."""
    return float(np.mod(angle + period / 2, period) - period / 2)


def on_bound(eps: Sequence[float], tol: float = BOUND_TOL) -> bool:
    """True when an exponent lies within ``tol`` of ``TOL.eps_min`` or ``TOL.eps_max``."""
    e = np.asarray(eps, float)
    return bool(np.any((e - TOL.eps_min <= tol) | (TOL.eps_max - e <= tol)))


def message_clauses(message: str) -> list[str]:
    """The ``;``-separated clauses of a fit message, digits masked (``kept only #%``)."""
    return [re.sub(r"\d+(\.\d+)?", "#", c.strip()) for c in message.split(";") if c.strip()]


def _pct(x: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(x, float), q)) if len(x) else float("nan")


# ---------------------------------------------------------------------------- fitting
def _init_worker() -> None:
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    shapelib.warmup()


def fit_record(task: tuple[np.ndarray, int, str]) -> dict[str, Any]:
    """Fit one cloud with the default fit; the figures every section needs, as plain data.

    ``want`` is "" (convergence only), "sig" (also the default 3D signature) or "canon"
    (also the canonical 2D parameters).
    """
    points, seed, want = task
    c0 = time.process_time()
    try:
        res = shapelib.fit(points, seed=seed)
    except Exception as exc:  # noqa: BLE001 - a crashing fit is a recorded failure
        return {"error": f"{type(exc).__name__}: {exc}", "success": False,
                "message": f"raised {type(exc).__name__}",
                "cpu_ms": 1e3 * (time.process_time() - c0)}
    cpu = time.process_time() - c0
    eps = [float(e) for e in res.params.eps]
    rec: dict[str, Any] = {"success": bool(res.success), "message": str(res.message),
                           "cpu_ms": 1e3 * cpu, "nfev": int(res.nfev), "eps": eps,
                           "size": [float(s) for s in res.params.size], "on_bound": on_bound(eps)}
    if want == "sig":
        full = signature(res, space=SPACE_3D)
        rec["sig"] = full.astype(float).tolist()
        rec["coarse"] = coarse(full, SPACE_3D).astype(float).tolist()
    elif want == "canon":
        c = res.canonical()
        rec["canon_size"] = [float(s) for s in c.size]
        rec["canon_eps"] = [float(e) for e in c.eps]
        rec["canon_angle_deg"] = float(np.degrees(angle2d(c.rotation)))
    return rec


def fit_many(tasks: list[tuple[np.ndarray, int, str]], jobs: int) -> list[dict[str, Any]]:
    if jobs <= 1:
        return [fit_record(t) for t in tasks]
    with ProcessPoolExecutor(jobs, initializer=_init_worker) as ex:
        return list(ex.map(fit_record, tasks, chunksize=4))


def convergence_summary(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success fraction, bound fraction, CPU and nfev percentiles, message tallies."""
    cpu = [r["cpu_ms"] for r in recs]
    nfev = [r["nfev"] for r in recs if "nfev" in r]
    kinds = Counter(r["message"][:60] for r in recs)
    clauses = Counter(c for r in recs for c in message_clauses(r["message"]))
    return {"n": len(recs), "success_fraction": float(np.mean([r["success"] for r in recs])),
            "on_bound_fraction": float(np.mean([r.get("on_bound", False) for r in recs])),
            "cpu_median_ms": _pct(cpu, 50), "cpu_p99_ms": _pct(cpu, 99),
            "cpu_max_ms": float(np.max(cpu)), "cpu_total_s": float(np.sum(cpu)) / 1e3,
            "nfev_median": _pct(nfev, 50), "nfev_p99": _pct(nfev, 99),
            "crashes": [r["error"] for r in recs if "error" in r],
            "message_kinds": dict(kinds.most_common()),
            "message_clauses": dict(clauses.most_common())}


# ---------------------------------------------------------------------------- sections
def load_psb() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = np.load(DATA / "psb-train.npz")
    return data["points"], data["labels"], data["ids"]


def bench_psb(pts: np.ndarray, idx: np.ndarray, jobs: int) -> dict[str, Any]:
    recs = fit_many([(pts[i].astype(float), 0, "") for i in idx], jobs)
    out = convergence_summary(recs)
    out["per_model"] = [{"index": int(i), **{k: r.get(k) for k in
                                             ("success", "cpu_ms", "nfev", "eps", "on_bound")}}
                        for i, r in zip(idx, recs, strict=True)]
    return out


def bench_scans(jobs: int) -> dict[str, Any]:
    folder = DATA / "scans"
    files = sorted(p for p in folder.iterdir() if p.is_file())
    tasks, names, load_ms = [], [], []
    for f in files:
        c0 = time.process_time()
        pts, _ = shapelib.load_points_info(f, n_samples=INGEST_SAMPLES, seed=INGEST_SEED)
        load_ms.append(1e3 * (time.process_time() - c0))
        tasks.append((pts, INGEST_SEED, ""))
        names.append(f.name)
    recs = fit_many(tasks, jobs)
    per_scan = [{"scan": n, "load_cpu_ms": lm, **{k: r.get(k) for k in
                ("success", "message", "cpu_ms", "nfev", "eps", "on_bound", "error")}}
                for n, lm, r in zip(names, load_ms, recs, strict=True)]
    summary = convergence_summary(recs)
    return {"n": len(recs), "success_fraction": summary["success_fraction"],
            "on_bound_fraction": summary["on_bound_fraction"],
            "cpu_median_ms": summary["cpu_median_ms"], "cpu_max_ms": summary["cpu_max_ms"],
            "sampling": {"n_samples": INGEST_SAMPLES, "seed": INGEST_SEED},
            "per_scan": per_scan}


def bench_molars(jobs: int) -> dict[str, Any]:
    """The 59 labelled primate molars' shipped points (4,000 each), default fit, seed 0."""
    path = DATA / "specimens" / "primate-molars" / "points.npz"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    pts = np.load(path)["points"].astype(float)
    recs = fit_many([(x, 0, "") for x in pts], jobs)
    summary = convergence_summary(recs)
    return {"n": len(recs), **{k: summary[k] for k in
                               ("success_fraction", "on_bound_fraction", "cpu_median_ms",
                                "cpu_max_ms")}}


def make_halves(points: np.ndarray, seed: int, index: int) -> tuple[np.ndarray, np.ndarray]:
    """The two posed, noisy, disjoint halves of one model (see the module docstring)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([seed, index])
    x = np.asarray(points, float)
    perm = rng.permutation(len(x))
    halves = []
    for part in (perm[: len(x) // 2], perm[len(x) // 2:]):
        h = x[part]
        c = h.mean(axis=0)
        rms = float(np.sqrt(np.mean(np.sum((h - c) ** 2, axis=1))))
        h = h + rng.normal(0.0, 0.01 * rms, h.shape)
        rot = Rotation.random(rng=rng).as_matrix()
        scale = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
        shift = rng.normal(0.0, 10.0 * scale * rms, 3)
        halves.append(scale * (h - c) @ rot.T + shift)
    return halves[0], halves[1]


def rank_figures(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Two-halves retrieval figures of half-A vectors ``a`` and half-B vectors ``b`` (n, k)."""
    n = len(a)
    k = max(1, n // 100)
    ranks = np.concatenate([pair_ranks(a, b), pair_ranks(b, a)])
    return {"n_models": n, "top1pct_k": k, "top1pct_fraction": float(np.mean(ranks <= k)),
            "rank1_fraction": float(np.mean(ranks == 1)),
            "rank_le_9_fraction": float(np.mean(ranks <= 9)),
            "median_rank": float(np.median(ranks)), "worst_rank": int(ranks.max()),
            "p90_rank": _pct(ranks, 90), **distance_ratio(a, b)}


def bench_stability(pts: np.ndarray, idx: np.ndarray, seed: int, jobs: int) -> dict[str, Any]:
    tasks = []
    for i in idx:
        ha, hb = make_halves(pts[i], seed, int(i))
        tasks += [(ha, 0, "sig"), (hb, 0, "sig")]
    recs = fit_many(tasks, jobs)
    ra, rb = recs[0::2], recs[1::2]
    nan_c = [float("nan")] * int(get_space(SPACE_3D).levels["coarse"])
    nan_f = [float("nan")] * int(get_space(SPACE_3D).dim)
    ca = np.array([r.get("coarse", nan_c) for r in ra])
    cb = np.array([r.get("coarse", nan_c) for r in rb])
    fa = np.array([r.get("sig", nan_f) for r in ra])
    fb = np.array([r.get("sig", nan_f) for r in rb])
    coarse_fig = rank_figures(ca, cb)
    full_fig = rank_figures(fa, fb)
    ranks_c = np.stack([pair_ranks(ca, cb), pair_ranks(cb, ca)], axis=1)
    worst = np.argsort(-ranks_c.max(axis=1), kind="stable")[:10]
    conv = convergence_summary(recs)
    return {"space": SPACE_3D, "coarse_dim": int(ca.shape[1]), "full_dim": int(fa.shape[1]),
            "coarse": coarse_fig, "full": full_fig,
            "halves_success_fraction": conv["success_fraction"],
            "halves_on_bound_fraction": conv["on_bound_fraction"],
            "halves_cpu_median_ms": conv["cpu_median_ms"], "halves_crashes": conv["crashes"],
            "worst_models": [{"index": int(idx[w]), "rank_a_to_b": int(ranks_c[w, 0]),
                              "rank_b_to_a": int(ranks_c[w, 1]), "eps_a": ra[w].get("eps"),
                              "eps_b": rb[w].get("eps")} for w in worst]}


def bench_squares(seed: int, jobs: int, n_poses: int = 20, n_seeds: int = 5) -> dict[str, Any]:
    rng = np.random.default_rng([seed, 90])
    tasks, poses = [], []
    for p in range(n_poses):
        n = int(rng.integers(200, 501))
        pts, _ = shapelib.generate_with_truth("superellipse", size=(1.0, 1.0), eps=(0.1,),
                                              n=n, noise=0.01, pose="identity",
                                              seed=int(rng.integers(2**31)))
        theta = float(rng.uniform(-180.0, 180.0))
        scale = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
        shift = rng.normal(0.0, 10.0 * scale, 2)
        posed = scale * pts @ rot2d(np.radians(theta)).T + shift
        for s in range(n_seeds):
            tasks.append((posed, s, "canon"))
            poses.append({"pose": p, "seed": s, "n_points": n, "theta_deg": theta,
                          "scale": scale})
    recs = fit_many(tasks, jobs)
    rows, angles, square = [], [], []
    for pose, r in zip(poses, recs, strict=True):
        if "error" in r:
            rows.append({**pose, "error": r["error"]})
            square.append(False)
            continue
        a = r["canon_size"]
        sq = r["canon_eps"][0] < 1.0 and abs(a[0] - a[1]) <= 0.05 * max(a)
        ang = circular_offset(r["canon_angle_deg"] - pose["theta_deg"])
        square.append(sq)
        angles.append(ang)
        rows.append({**pose, "square": sq, "eps": r["canon_eps"][0], "size": a,
                     "angle_own_frame_deg": ang, "success": r["success"]})
    sq_angles = [r["angle_own_frame_deg"] for r in rows if r.get("square")]
    conv = convergence_summary(recs)
    return {"n_fits": len(recs), "square_fraction": float(np.mean(square)),
            "angle_spread_deg": circular_spread(angles) if angles else float("nan"),
            "angle_spread_square_fits_deg": circular_spread(sq_angles) if sq_angles else None,
            "angle_max_abs_deg": float(np.max(np.abs(angles))) if angles else float("nan"),
            "success_fraction": conv["success_fraction"],
            "cpu_median_ms": conv["cpu_median_ms"], "fits": rows}


# ---------------------------------------------------------------------------- report
def _check(op: str, value: float, target: float) -> bool:
    if value is None or not np.isfinite(value):
        return False
    return bool(value >= target) if op == ">=" else bool(value <= target)


def targets_table(report: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per target of the sections that ran: value, target and met."""
    rows = []
    for (section, fig), (op, tgt) in TARGETS.items():
        sec = report.get(section)
        if not isinstance(sec, dict) or "skipped" in sec:
            continue
        value = _figure(sec, fig)
        rows.append({"section": section, "figure": fig, "value": value,
                     "target": f"{op} {tgt:g}", "met": _check(op, value, tgt)})
    return rows


def _figure(sec: dict[str, Any], fig: str) -> float:
    if fig.startswith("coarse_"):
        key = fig[len("coarse_"):]
        return float(sec["coarse"]["ratio" if key == "distance_ratio" else key])
    return float(sec[fig])


def report_rows(rep: dict[str, Any]) -> list[dict[str, Any]]:
    """Every headline figure as (section, figure, value, target, met) rows."""
    met = {(r["section"], r["figure"]): r for r in rep["targets"]}

    def row(section: str, fig: str, value: Any, tkey: str | None = None) -> dict[str, Any]:
        t = met.get((section, tkey or fig))
        return {"section": section, "figure": fig, "value": value,
                "target": t["target"] if t else "", "met": ("yes" if t["met"] else "NO") if t
                else ""}

    out = []
    if "psb" in rep:
        p = rep["psb"]
        out += [row("psb", "success_fraction", p["success_fraction"]),
                row("psb", "on_bound_fraction", p["on_bound_fraction"]),
                row("psb", "cpu_median_ms", p["cpu_median_ms"]),
                row("psb", "cpu_p99_ms", p["cpu_p99_ms"]),
                row("psb", "nfev_median", p["nfev_median"]),
                row("psb", "nfev_p99", p["nfev_p99"]),
                row("psb", "crashes", len(p["crashes"]))]
    if "scans" in rep and "skipped" not in rep["scans"]:
        s = rep["scans"]
        out += [row("scans", "success_fraction", s["success_fraction"]),
                row("scans", "on_bound_fraction", s["on_bound_fraction"]),
                row("scans", "cpu_median_ms", s["cpu_median_ms"])]
    if "molars" in rep and "skipped" not in rep["molars"]:
        m = rep["molars"]
        out += [row("molars", "success_fraction", m["success_fraction"]),
                row("molars", "on_bound_fraction", m["on_bound_fraction"]),
                row("molars", "cpu_median_ms", m["cpu_median_ms"])]
    if "stability" in rep:
        st = rep["stability"]
        for lvl in ("coarse", "full"):
            f = st[lvl]
            tk = {"top1pct_fraction": "coarse_top1pct_fraction",
                  "ratio": "coarse_distance_ratio"} if lvl == "coarse" else {}
            out += [row("stability", f"{lvl} top-1% (rank <= {f['top1pct_k']}) fraction",
                        f["top1pct_fraction"], tk.get("top1pct_fraction", "-")),
                    row("stability", f"{lvl} rank-1 fraction", f["rank1_fraction"]),
                    row("stability", f"{lvl} median rank", f["median_rank"]),
                    row("stability", f"{lvl} worst rank", f["worst_rank"]),
                    row("stability", f"{lvl} within/between median distance", f["ratio"],
                        tk.get("ratio", "-"))]
        out += [row("stability", "halves success_fraction", st["halves_success_fraction"]),
                row("stability", "halves on_bound_fraction", st["halves_on_bound_fraction"])]
    if "squares" in rep and "skipped" not in rep["squares"]:
        q = rep["squares"]
        out += [row("squares", "square_fraction", q["square_fraction"]),
                row("squares", "angle_spread_deg", q["angle_spread_deg"]),
                row("squares", "angle_spread_deg (square fits only)",
                    q["angle_spread_square_fits_deg"]),
                row("squares", "angle_max_abs_deg (to truth)", q["angle_max_abs_deg"]),
                row("squares", "success_fraction", q["success_fraction"])]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None,
                    help="first N PSB models of a seeded class-stratified order (default all)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--seed", type=int, default=2026, help="seed of selection and halves")
    ap.add_argument("--out", default="real", help="results JSON name (default real)")
    ap.add_argument("--skip-scans", action="store_true")
    ap.add_argument("--skip-squares", action="store_true")
    ap.add_argument("--only", default="",
                    help="comma list of sections to run (psb, scans, molars, stability, squares)")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"bench_real: skipped, the real data is absent ({DATA / 'psb-train.npz'} not "
              "found; it lives in ../shared/data next to the repository)")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core() if args.jobs <= 1 else False
    load_before = os.getloadavg()
    shapelib.warmup()  # numba compile / cache load, never timed
    shapelib.fit(shapelib.generate(n=500, seed=0))
    shapelib.fit(shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.5,), n=200, seed=0))
    pts, labels, _ids = load_psb()
    order = stratified_order(labels, args.seed)
    n = len(labels) if args.n is None else max(2, min(args.n, len(labels)))
    idx = np.sort(order[:n])
    report: dict[str, Any] = {
        "config": {"n_models": int(n), "n_classes": len(set(labels[idx].tolist())),
                   "seed": args.seed, "jobs": args.jobs, "pinned_one_core": pinned,
                   "space": SPACE_3D, "eps_bounds": [TOL.eps_min, TOL.eps_max],
                   "bound_tol": BOUND_TOL, "shapelib": shapelib.__version__,
                   "argv": list(sys.argv[1:] if argv is None else argv)},
        "psb_indices": idx.tolist(), "runtime_s": {}}
    sections: dict[str, Callable[[], dict[str, Any]]] = {
        "psb": lambda: bench_psb(pts, idx, args.jobs),
        "scans": lambda: ({"skipped": "--skip-scans"} if args.skip_scans else
                          bench_scans(args.jobs)),
        "molars": lambda: bench_molars(args.jobs),
        "stability": lambda: bench_stability(pts, idx, args.seed, args.jobs),
        "squares": lambda: ({"skipped": "--skip-squares"} if args.skip_squares else
                            bench_squares(args.seed, args.jobs)),
    }
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    unknown = only - set(sections)
    if unknown:
        ap.error(f"--only: unknown section(s) {', '.join(sorted(unknown))}")
    if only:
        sections = {k: v for k, v in sections.items() if k in only}
    t_all = time.perf_counter()
    for name, fn in sections.items():
        t0, c0 = time.perf_counter(), time.process_time()
        report[name] = fn()
        report["runtime_s"][name] = {"wall": time.perf_counter() - t0,
                                     "cpu_main_process": time.process_time() - c0}
        print(f"[{name}: {report['runtime_s'][name]['wall']:.0f} s]", file=sys.stderr,
              flush=True)
    report["runtime_s"]["total_wall"] = time.perf_counter() - t_all
    report["load_average"] = {"before": load_before, "after": os.getloadavg()}
    report["targets"] = targets_table(report)
    report["all_met"] = all(r["met"] for r in report["targets"])
    print(f"\nbench_real: {n} PSB models ({report['config']['n_classes']} classes), seed "
          f"{args.seed}, jobs {args.jobs}, pinned {pinned}; "
          f"{report['runtime_s']['total_wall']:.0f} s\n")
    print(table(report_rows(report), ["section", "figure", "value", "target", "met"]))
    if "scans" in report and "skipped" not in report["scans"]:
        print()
        print(table(report["scans"]["per_scan"],
                    ["scan", "success", "cpu_ms", "nfev", "on_bound", "eps", "message"]))
    if "psb" in report:
        print("\nPSB message clauses:", report["psb"]["message_clauses"])
    print(f"load average (1, 5, 15 min) before {load_before}, after "
          f"{report['load_average']['after']}; the machine is shared, read CPU times")
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
