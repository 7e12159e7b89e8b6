"""Do cheap changes of the fit's search lift the two-halves stability?  (issue 12 item 2)

Run from the repository root (needs ``../shared/data``; the 1,808 gallery fits and 300 fits per
variant and subset, 10-15 minutes of CPU; ``--cache DIR`` shares the gallery fits with
``analyze_stability_metric.py``)::

    python tests/bench/analyze_stability_search.py [--subset 150] [--cache /tmp/dir]

An analysis, not a feature.  ``bench_real.py``'s two-halves protocol (seed 2026): the gallery is
the default fits of both halves of all 904 PSB training models; for each variant of the fit the
halves of a subset of models (the first ``--subset`` models of ``bench_real``'s stratified
order, and the next ``--subset``) are refitted with the variant and replace theirs in the
gallery, and each refitted half's partner is ranked among the 904 other-half vectors on the
default space's coarse level (L2; ties against the pair; top 1 % = rank <= 9, both
directions).  So every variant is scored on the same pairs against the same gallery, and the
two subsets show how much of a difference is sampling noise.  Per variant also: the fraction
of halves that took the robust (EM) path, and among the pairs with both partners in the top
1 % ("good") and the others, the fraction whose two halves took different paths.  The fit's
CPU per half (``time.process_time`` around :func:`shapelib.fit`) is reported next to it; the
machine is shared, so compare variants only within one run.

Variants (``TOL`` fields of :mod:`shapelib.defaults`, or :func:`shapelib.fit` options):

* ``default``;
* ``start_points=320``: the probe ranks starts on twice the points;
* ``escalate_rounds`` keeping 12 then 6 of the wide starts (not 6 then 3);
* ``final_points=800`` / ``1024``: finalists converge and are chosen on more (all) points;
* ``robust=False`` / ``robust=True``: the EM inlier weighting never / always, instead of the
  ``"auto"`` test (more than ``TOL.sparse_fraction`` of a subsample in sparse
  neighbourhoods), which on PSB's clean surface samples sends some halves of a model down the
  robust path and not others;
* ``escalate=True`` (with and without ``robust=False``): the wide-start escalation always,
  instead of only when the fit's residual is far above the measured noise (a test whose
  verdict can also differ between the halves of one model);
* ``tie_z=0`` / ``1``: the lowest EOF wins every choice (or ties only within 1 standard error)
  instead of ties within 3 going to the incumbent or the minimum volume;
* ``choose_criterion=surface``: every 3D choice by the two-sided surface distance
  (:mod:`shapelib.fit_criterion`: data -> model orthogonal distances, model -> data nearest
  points of a fixed octant sample of the model), no tie rule, and an ``"auto"`` robust fit
  facing the unweighted one on the same criterion
  (:func:`shapelib.fit_select.robust_or_plain`); also with ``robust=False``;
* ``choose_criterion=ties``: the EOF's paired test still decides, the distance (instead of
  the incumbent or the minimum volume) settles its ties; also with ``tie_z=10`` (more
  choices left to the distance).

Results of the ``choose_criterion`` variants (``--out stability_choose``, one run, load 4-6
on two cores; two subsets, top-1 %, CPU median per half; ``results/stability_choose.json``):
``default`` 0.640 / 0.727 (32-33 ms); ``surface`` 0.690 / 0.830 (43-51 ms); ``surface,
robust=False`` 0.730 / 0.823 (45-56 ms); ``ties`` 0.710 / 0.763 (47-54 ms); ``ties, tie_z=10``
0.727 / 0.820 (44 ms).  Only the last lifts both subsets by 0.05, but
``analyze_choose_synthetic.py`` (``results/choose_synthetic.json``) finds it at bench_fit's
floors on half views (half-cut 0.8, near-cube 0.9, against 1.0 and 1.0 by default) and every
variant that compares the robust and the unweighted fit triples the CPU of the 20 %-outlier
case (21 -> 73 ms, bench_fit's target 25); ``surface`` loses all three half-view cases
(0.5, 0.6, 0.85: the true model's unseen half hangs in empty space, which the model -> data
side penalises).  A polish in the distance (Marquardt on both sides, ICP-style
correspondences; tried at commit f60c1d8 and removed) gave 0.620 / 0.673 after the
``surface`` choice and 0.653 / 0.703 alone, at ~95 ms per half.  So ``TOL.choose_criterion``
stays ``"eof"``.

Prints a table and writes ``tests/bench/results/<out>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.distance import cdist

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402
from analyze_stability_metric import EVAL_SEED, fit_halves, space_map  # noqa: E402
from bench_real import DATA, load_psb, make_halves, stratified_order  # noqa: E402

import shapelib  # noqa: E402
from shapelib import defaults  # noqa: E402
from shapelib.signature.moments import _surface_raw_3d  # noqa: E402

#: name -> (TOL overrides, fit keyword arguments)
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "default": ({}, {}),
    "start_points=320": ({"start_points": 320}, {}),
    "escalate_rounds (99,10),(12,15),(6,15)": (
        {"escalate_rounds": ((99, 10), (12, 15), (6, 15))}, {}),
    "final_points=800": ({"final_points": 800}, {}),
    "final_points=1024": ({"final_points": 1024}, {}),
    "robust=False": ({}, {"robust": False}),
    "robust=True": ({}, {"robust": True}),
    "escalate=True": ({}, {"escalate": True}),
    "robust=False, escalate=True": ({}, {"robust": False, "escalate": True}),
    "tie_z=0": ({"tie_z": 0.0}, {}),
    "tie_z=1": ({"tie_z": 1.0}, {}),
    "choose_criterion=surface": ({"choose_criterion": "surface"}, {}),
    "choose_criterion=surface, robust=False": ({"choose_criterion": "surface"},
                                               {"robust": False}),
    "choose_criterion=ties": ({"choose_criterion": "ties"}, {}),
    "choose_criterion=ties, tie_z=10": ({"choose_criterion": "ties", "tie_z": 10.0}, {}),
}


def _set_tol(values: dict[str, Any]) -> dict[str, Any]:
    """Set fields of the shared ``TOL`` instance in place (every module holds that object);
    returns the previous values."""
    old = {k: getattr(defaults.TOL, k) for k in values}
    for k, v in values.items():
        object.__setattr__(defaults.TOL, k, v)
    return old


def refit(pts: np.ndarray, idx: np.ndarray, tol: dict[str, Any], kw: dict[str, Any],
          crashes: list[str]) -> tuple[np.ndarray, np.ndarray, list[float], np.ndarray]:
    """Surface invariants (n, 7) of both halves of models ``idx`` fitted with a variant, the
    CPU seconds of each fit and whether each half took the robust (EM) path (n, 2).  A fit
    that raises gets NaN invariants (its pair is lost) and its error appended to ``crashes``."""
    old = _set_tol(tol)
    try:
        a, b, cpu, robust = [], [], [], []
        for i in idx:
            for out, half in zip((a, b), make_halves(pts[i], EVAL_SEED, int(i)), strict=True):
                c0 = time.process_time()
                try:
                    res = shapelib.fit(half, seed=0, **kw)
                except Exception as exc:  # noqa: BLE001 - a crash is a recorded, lost pair
                    cpu.append(time.process_time() - c0)
                    out.append(np.full(7, np.nan))
                    robust.append(False)
                    crashes.append(f"model {int(i)}: {type(exc).__name__}: {exc}")
                    continue
                cpu.append(time.process_time() - c0)
                out.append(_surface_raw_3d(res.params.size, res.params.eps))
                robust.append(bool(res.config["robust"]))
    finally:
        _set_tol(old)
    return np.asarray(a), np.asarray(b), cpu, np.asarray(robust).reshape(-1, 2)


def subset_ranks(ga: np.ndarray, gb: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Ranks (2 n,) of the partners of models ``idx`` in the gallery, both directions."""
    out = []
    for q, g in ((ga, gb), (gb, ga)):
        d = cdist(q[idx], g)
        own = d[np.arange(len(idx)), idx]
        r = (d <= own[:, None]).sum(axis=1)
        r[~np.isfinite(own)] = len(g)  # a crashed half loses its pair
        out.append(r)
    return np.concatenate(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=150, help="models per subset (two subsets)")
    ap.add_argument("--cache", type=Path, default=None, help="gallery fits cache directory")
    ap.add_argument("--variants", default="",
                    help="';'-separated variant names to run (default all; names hold commas)")
    ap.add_argument("--out", default="stability_search")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"analyze_stability_search: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    assert dataclasses.is_dataclass(defaults.TOL)
    pts, labels, _ = load_psb()
    n_all = len(labels)
    gallery = fit_halves(pts, np.arange(n_all), EVAL_SEED, args.cache)
    off, mat = space_map()
    order = stratified_order(labels, EVAL_SEED)
    m = args.subset
    subsets = [np.sort(order[:m]), np.sort(order[m:2 * m])]
    k = max(1, n_all // 100)
    results: dict[str, Any] = {}
    rows = []
    pick = [v.strip() for v in args.variants.split(";") if v.strip()] or list(VARIANTS)
    unknown = set(pick) - set(VARIANTS)
    if unknown:
        ap.error(f"--variants: unknown {sorted(unknown)}")
    for name in pick:
        tol, kw = VARIANTS[name]
        per: list[dict[str, Any]] = []
        for s, idx in enumerate(subsets):
            crashes: list[str] = []
            a, b, cpu, rob = refit(pts, idx, tol, kw, crashes)
            ga, gb = gallery["a"].copy(), gallery["b"].copy()
            ga[idx], gb[idx] = a, b
            rk = subset_ranks((ga - off) @ mat, (gb - off) @ mat, idx)
            good = (rk.reshape(2, -1) <= k).all(axis=0)  # both directions in the top 1 %
            split = rob[:, 0] != rob[:, 1]
            per.append({"subset": s, "n_models": len(idx),
                        "top1pct_fraction": float(np.mean(rk <= k)),
                        "rank1_fraction": float(np.mean(rk == 1)),
                        "cpu_median_ms": 1e3 * float(np.median(cpu)),
                        "cpu_mean_ms": 1e3 * float(np.mean(cpu)),
                        "robust_fraction": float(np.mean(rob)), "crashes": crashes,
                        "paths_differ_good_pairs": float(np.mean(split[good])) if good.any()
                        else None,
                        "paths_differ_other_pairs": float(np.mean(split[~good]))
                        if (~good).any() else None})
            rows.append({"variant": name, "subset": s, **{c: per[-1][c] for c in (
                "top1pct_fraction", "rank1_fraction", "cpu_median_ms", "cpu_mean_ms",
                "robust_fraction", "paths_differ_good_pairs", "paths_differ_other_pairs")}})
            print(rows[-1], file=sys.stderr, flush=True)
        results[name] = per
    report = {"config": {"n_gallery": n_all, "subset": m, "seed": EVAL_SEED, "top1pct_k": k,
                         "space": "combined-3d-v2", "pinned_one_core": pinned,
                         "argv": list(sys.argv[1:] if argv is None else argv)},
              "variants": results, "subsets": [s.tolist() for s in subsets]}
    print(f"\nsearch variants: two subsets of {m} PSB models, partner ranked among all "
          f"{n_all} halves (top 1 % = rank <= {k})\n")
    print(table(rows, ["variant", "subset", "top1pct_fraction", "rank1_fraction",
                       "cpu_median_ms", "cpu_mean_ms", "robust_fraction",
                       "paths_differ_good_pairs", "paths_differ_other_pairs"]))
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
