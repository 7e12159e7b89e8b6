"""Can a calibrated metric of the coarse level meet the two-halves stability floor?  (issue 12)

Run from the repository root (needs ``../shared/data``; about 2 x 1,808 default fits, 5-6
minutes of CPU; ``--cache DIR`` keeps the fitted parameters outside the repository)::

    python tests/bench/analyze_stability_metric.py [--n N] [--cache /tmp/dir] [--out NAME]

An analysis, not a feature.  The coarse level of the default space ``combined-3d-v2`` is the 7
rotation invariants of the fitted superquadric's surface moments
(:func:`shapelib.signature.moments._surface_raw_3d`), each standardised by its spread over
*random superquadrics*.  ``analyze_stability_ceiling.py`` found that the data's own invariants
reach 0.741 top-1 % under that scaling but 0.975 when z-scored, so this asks whether a metric
calibrated on PSB halves would lift the *fitted* invariants.  Candidate metrics, each a fixed
map calibrated on one set of fits and scored on another:

``v2``
    The space as it is (no calibration).
``psb_z``
    Each invariant z-scored over the calibration halves.
``lda`` / ``lda_plain`` / ``lda_unweighted``
    A variance-stabilising transform (:func:`stabilise`: logs of the positive ratios, a square
    root of the non-negative quadratic form, a cube root of the signed one; ``lda_plain``: the
    raw invariants), then the generalised eigenvectors of ``S_total v = lambda S_within v``
    (``S_within``: covariance of ``(A_i - B_i) / sqrt 2`` over the calibration models' halves,
    ``S_total``: covariance of all their halves), so the within-pair scatter is isotropic; each
    direction weighted ``sqrt(1 - 1 / lambda)`` -- the Gaussian likelihood-ratio metric
    ``d^T (S_within^-1 - S_total^-1) d`` (``lda_unweighted``: weight 1, plain Mahalanobis).

Protocols (``bench_real.make_halves``; the stability benchmark's seed is 2026):

``split``
    Calibrate on the seed-777 halves of one half of the models (every second model of
    ``bench_real``'s stratified order), score on the seed-2026 halves of the *other* models
    (gallery of those models only: top 1 % = rank <= max(1, n // 100)); and the reverse; the
    two figures are averaged.  The issue's calibrate-on-one-half / measure-on-the-other.
``all``
    Calibrate on every model's seed-777 halves, score on every model's seed-2026 halves (the
    benchmark's figure; the models are in sample, the halves are not).
``in_sample``
    Calibrate and score on the seed-2026 halves themselves: an optimistic bound of what any
    such linear map can do for these fits.

Also per invariant: the median and the 90th percentile of ``|A_i - B_i|`` over the median
between-model difference, which tells apart a noisy invariant from basin jumps (a 90th
percentile near 1 means one pair in ten differs as much as two different models).

Prints a table and writes ``tests/bench/results/<out>.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402
from bench_real import DATA, SPACE_3D, load_psb, make_halves, rank_figures, stratified_order  # noqa: E402,E501

import shapelib  # noqa: E402
from shapelib.signature import get_space  # noqa: E402
from shapelib.signature.moments import _surface_raw_3d  # noqa: E402

CAL_SEED, EVAL_SEED = 777, 2026

Map = tuple[np.ndarray, np.ndarray]  # (offset (7,), matrix (7, k))


def stabilise(r: np.ndarray) -> np.ndarray:
    """Variance-stabilised invariants (n, 7) of raw surface invariants ``r`` (n, 7).

    The two log elongations stay; the kurtosis ``tr N`` (> 0) and the eigenvalue ratios of
    ``N`` (in (0, 1)) are ratios of moments and go to logs; ``W : D : D`` (>= 0, quadratic in
    the elongation) to its square root; ``N : D`` (signed, linear-times-quadratic) to its cube
    root.
    """
    return np.column_stack([r[:, 0], r[:, 1], np.log(r[:, 2]), np.log(r[:, 3]),
                            np.log(r[:, 4]), np.sqrt(np.clip(r[:, 5], 0.0, None)),
                            np.cbrt(r[:, 6])])


def fit_halves(pts: np.ndarray, idx: np.ndarray, seed: int, cache: Path | None
               ) -> dict[str, np.ndarray]:
    """Surface invariants (n, 7) of the default fits of both halves of the models ``idx``."""
    path = None if cache is None else cache / f"metric_halves_{seed}_{len(idx)}.npz"
    if path is not None and path.exists():
        d = np.load(path)
        if np.array_equal(d["idx"], idx):
            return {k: d[k] for k in ("a", "b", "cpu")}
    out: dict[str, list[Any]] = {"a": [], "b": [], "cpu": []}
    for i in idx:
        for tag, half in zip("ab", make_halves(pts[i], seed, int(i)), strict=True):
            c0 = time.process_time()
            res = shapelib.fit(half, seed=0)
            out["cpu"].append(time.process_time() - c0)
            out[tag].append(_surface_raw_3d(res.params.size, res.params.eps))
    arr = {k: np.asarray(v, float) for k, v in out.items()}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, idx=idx, **arr)
    return arr


def space_map() -> Map:
    """``combined-3d-v2``'s own standardisation of the invariants, as (offset, matrix)."""
    spec = get_space(SPACE_3D)
    k = int(spec.levels["coarse"])
    return spec.offset[:k], np.diag(spec.weight[:k] / spec.spread[:k])


def zscore_map(a: np.ndarray, b: np.ndarray) -> Map:
    x = np.concatenate([a, b])
    return x.mean(axis=0), np.diag(1.0 / x.std(axis=0))


def lda_map(a: np.ndarray, b: np.ndarray, weighted: bool = True) -> tuple[Map, np.ndarray]:
    """Whitening of the within-pair scatter, directions by ``lambda`` (see the docstring)."""
    x = np.concatenate([a, b])
    d = (a - b) / np.sqrt(2.0)
    sw = d.T @ d / len(d)
    st = np.cov(x.T)
    lam, vec = sla.eigh(st, sw)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    w = np.sqrt(np.clip(1.0 - 1.0 / lam, 0.0, None)) if weighted else np.ones_like(lam)
    return (x.mean(axis=0), vec * w), lam


def metrics(cal_a: np.ndarray, cal_b: np.ndarray) -> dict[str, tuple[Any, Map]]:
    """Every candidate: (transform, map calibrated on the calibration halves)."""
    ident = lambda r: r  # noqa: E731
    out: dict[str, tuple[Any, Map]] = {"v2": (ident, space_map()),
                                       "psb_z": (ident, zscore_map(cal_a, cal_b))}
    sa, sb = stabilise(cal_a), stabilise(cal_b)
    out["lda"] = (stabilise, lda_map(sa, sb)[0])
    out["lda_plain"] = (ident, lda_map(cal_a, cal_b)[0])
    out["lda_unweighted"] = (stabilise, lda_map(sa, sb, weighted=False)[0])
    return out


def score(tf: Any, m: Map, a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    off, mat = m
    return rank_figures((tf(a) - off) @ mat, (tf(b) - off) @ mat)


def per_component(a: np.ndarray, b: np.ndarray) -> list[dict[str, float]]:
    rows = []
    off = ~np.eye(len(a), dtype=bool)
    for j in range(a.shape[1]):
        between = float(np.median(np.abs(a[:, None, j] - b[None, :, j])[off]))
        w = np.abs(a[:, j] - b[:, j])
        rows.append({"median_within_over_between": float(np.median(w)) / between,
                     "p90_within_over_between": float(np.percentile(w, 90)) / between})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None, help="first N models of bench_real's order")
    ap.add_argument("--cache", type=Path, default=None, help="keep the fits' invariants here")
    ap.add_argument("--out", default="stability_metric")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"analyze_stability_metric: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    pts, labels, _ = load_psb()
    order = stratified_order(labels, EVAL_SEED)
    n = len(labels) if args.n is None else max(4, min(args.n, len(labels)))
    idx = np.sort(order[:n])
    cal = fit_halves(pts, idx, CAL_SEED, args.cache)
    ev = fit_halves(pts, idx, EVAL_SEED, args.cache)
    pos = {int(i): k for k, i in enumerate(idx)}
    sel = [np.array(sorted(pos[int(i)] for i in order[:n][s::2])) for s in (0, 1)]
    figs: dict[str, dict[str, Any]] = {}
    lam = lda_map(stabilise(cal["a"]), stabilise(cal["b"]))[1]
    for proto in ("split", "all", "in_sample"):
        runs: list[tuple[np.ndarray, np.ndarray]] = (
            [(sel[0], sel[1]), (sel[1], sel[0])] if proto == "split"
            else [(np.arange(n), np.arange(n))])
        for name in ("v2", "psb_z", "lda", "lda_plain", "lda_unweighted"):
            got = []
            for c, e in runs:
                src = ev if proto == "in_sample" else cal
                tf, m = metrics(src["a"][c], src["b"][c])[name]
                got.append(score(tf, m, ev["a"][e], ev["b"][e]))
            figs[f"{proto}/{name}"] = {
                "top1pct_fraction": float(np.mean([g["top1pct_fraction"] for g in got])),
                "rank1_fraction": float(np.mean([g["rank1_fraction"] for g in got])),
                "ratio": float(np.mean([g["ratio"] for g in got])),
                "top1pct_k": [g["top1pct_k"] for g in got],
                "n_models": [g["n_models"] for g in got]}
    comp = per_component(ev["a"], ev["b"])
    names = list(get_space(SPACE_3D).components[: ev["a"].shape[1]])
    report = {"config": {"n_models": int(n), "calibration_seed": CAL_SEED,
                         "evaluation_seed": EVAL_SEED, "space": SPACE_3D,
                         "pinned_one_core": pinned,
                         "argv": list(sys.argv[1:] if argv is None else argv)},
              "fit_cpu_median_ms": 1e3 * float(np.median(np.concatenate([cal["cpu"],
                                                                         ev["cpu"]]))),
              "variants": figs, "lda_lambda_all_models": lam.tolist(),
              "per_component": dict(zip(names, comp, strict=True))}
    rows = [{"protocol/metric": k, "top-1% fraction": v["top1pct_fraction"],
             "rank-1 fraction": v["rank1_fraction"], "within/between": v["ratio"]}
            for k, v in figs.items()]
    print(f"\ncoarse-level metrics: {n} PSB models, calibration halves seed {CAL_SEED}, "
          f"evaluation halves seed {EVAL_SEED}\n")
    print(table(rows, ["protocol/metric", "top-1% fraction", "rank-1 fraction",
                       "within/between"]))
    print("\nLDA total/within eigenvalues (stabilised, all models):", np.round(lam, 2))
    print(table([{"invariant": nm, **c} for nm, c in zip(names, comp, strict=True)],
                ["invariant", "median_within_over_between", "p90_within_over_between"]))
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
