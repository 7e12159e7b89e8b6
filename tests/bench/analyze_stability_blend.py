"""Would a soft choice among the fit's finalists stabilise the coarse level?  (issue 12 item 2)

Run from the repository root::

    python tests/bench/analyze_stability_blend.py [--n N] [--seed 2026] [--out NAME]

An analysis, not a feature: on ``bench_real.py``'s two-halves protocol (see
``analyze_stability_ceiling.py``) every call of :func:`shapelib.fit_select.choose` inside the
default fit is recorded (its candidates and each one's paired z score against the best: the
mean per-point excess of squared EOF residuals over its standard error, the statistic the
tie rule compares with ``TOL.tie_z``).  The coarse invariants are then recomputed as a
weighted mean over the candidates, weights ``exp(-z / T)`` (T in units of the standard error),
composed along the fit's decision tree (the first choice among the primary start and the
finalists; the escalation's choice among the wide starts' finalists; the final choice between
the two), and scored like ``bench_real``'s coarse level.  ``T = 0`` reproduces the hard choice
of the current code (up to the final polish of the winner, which the recorded candidates do
not include).

Prints a table and writes ``tests/bench/results/<out>.json``.  Needs ``../shared/data``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402
from analyze_stability_ceiling import data_invariants  # noqa: E402
from bench_real import DATA, SPACE_3D, load_psb, make_halves, rank_figures, stratified_order  # noqa: E402,E501

import shapelib  # noqa: E402
from shapelib import fit_lsq  # noqa: E402
from shapelib.eof import Problem  # noqa: E402
from shapelib.signature import get_space  # noqa: E402
from shapelib.signature.moments import _coarse_raw_3d  # noqa: E402

_CALLS: list[dict[str, Any]] = []
_ORIG_CHOOSE = fit_lsq.choose


def _recording_choose(cands: list, x: np.ndarray, eof: str, incumbent: int | None = None) -> int:
    out = _ORIG_CHOOSE(cands, x, eof, incumbent=incumbent)
    rows = []
    for c in cands:
        pr = Problem(x=x, eof=eof, r0=c.rotation)
        r = pr.residuals(pr.pack(c))
        rows.append(r * r)
    r2 = np.asarray(rows)
    best = int(np.argmin(r2.sum(axis=1)))
    ex = r2 - r2[best]
    se = ex.std(axis=1) / np.sqrt(r2.shape[1])
    z = np.where(se > 0, ex.mean(axis=1) / np.where(se > 0, se, 1.0), 0.0)
    _CALLS.append({"inv": [_coarse_raw_3d(c.size, c.eps) for c in cands],
                   "z": np.maximum(z, 0.0), "chosen": out, "cands": list(cands)})
    return out


_FULL: list[np.ndarray] = []
_ORIG_LSQ = fit_lsq.fit_superquadric_lsq


def _recording_lsq(x: np.ndarray, **kw: Any) -> Any:
    _FULL.clear()
    _FULL.append(x)
    return _ORIG_LSQ(x, **kw)


def polished_flat(calls: list[dict[str, Any]], final: Any, eof: str, temps: list[float]
                  ) -> list[np.ndarray]:
    """Every recorded candidate polished on all points, deduplicated, blended flat.

    Weights ``exp(-z / T)`` with ``z`` the paired z score on all points against the best.
    """
    x = _FULL[0]
    cands = [final] + [c for call in calls for c in call["cands"]]
    done, r2s = [], []
    for c in cands:
        p, _, _, _ = fit_lsq.polish_all(x, c, eof, None, 400)
        inv = _coarse_raw_3d(p.size, p.eps)
        if any(np.max(np.abs(inv - d)) < 1e-3 for d in done):
            continue
        pr = Problem(x=x, eof=eof, r0=p.rotation)
        r = pr.residuals(pr.pack(p))
        done.append(inv)
        r2s.append(r * r)
    r2 = np.asarray(r2s)
    best = int(np.argmin(r2.sum(axis=1)))
    ex = r2 - r2[best]
    se = ex.std(axis=1) / np.sqrt(r2.shape[1])
    z = np.maximum(np.where(se > 0, ex.mean(axis=1) / np.where(se > 0, se, 1.0), 0.0), 0.0)
    inv = np.asarray(done)
    out = []
    for t in temps:
        w = (z == 0).astype(float) if t <= 0 else np.exp(-z / t)
        out.append((w[:, None] * inv).sum(axis=0) / w.sum())
    return out


def blended(calls: list[dict[str, Any]], final_inv: np.ndarray, t: float) -> np.ndarray:
    """Coarse raw invariants blended along the recorded decision tree at temperature ``t``."""
    def one(call: dict[str, Any]) -> np.ndarray:
        if t <= 0:
            return call["inv"][call["chosen"]]
        w = np.exp(-call["z"] / t)
        return (w[:, None] * np.asarray(call["inv"])).sum(axis=0) / w.sum()

    if not calls:
        return final_inv
    if len(calls) == 1:
        return one(calls[0])
    if len(calls) == 3:  # first settle, escalation settle, cur vs new
        b = np.array([one(calls[0]), one(calls[1])])
        c3 = calls[2]
        if t <= 0:
            return b[c3["chosen"]]
        w = np.exp(-c3["z"] / t)
        return (w[:, None] * b).sum(axis=0) / w.sum()
    return final_inv  # an unusual path (recorded, reported as such)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default="stability_blend")
    ap.add_argument("--save", default=None,
                    help="also write every half's raw vectors to this .npz (outside the repo)")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"analyze_stability_blend: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    fit_lsq.choose = _recording_choose
    shapelib.fit_lsq.fit_superquadric_lsq = _recording_lsq
    import shapelib.fit as fit_mod
    fit_mod.fit_superquadric_lsq = _recording_lsq
    pts, labels, _ = load_psb()
    order = stratified_order(labels, args.seed)
    n = len(labels) if args.n is None else max(2, min(args.n, len(labels)))
    idx = np.sort(order[:n])
    spec = get_space(SPACE_3D)
    k = int(spec.levels["coarse"])
    off, spr, wt = spec.offset[:k], spec.spread[:k], spec.weight[:k]
    temps = [0.0, 0.5, 1.0, 2.0, 4.0, 1e9]
    recs: dict[str, list] = {"a": [], "b": []}
    data_inv: dict[str, list] = {"a": [], "b": []}
    n_calls: list[int] = []
    c0 = time.process_time()
    for i in idx:
        for tag, half in zip("ab", make_halves(pts[i], args.seed, int(i)), strict=True):
            _CALLS.clear()
            res = shapelib.fit(half, seed=0)
            final = _coarse_raw_3d(res.params.size, res.params.eps)
            n_calls.append(len(_CALLS))
            # the final fit in the normalised frame: its invariants are frame free, and the
            # polish only needs a start, so its pose is recomputed from the recorded one
            fin_n = _CALLS[-1]["cands"][_CALLS[-1]["chosen"]] if _CALLS else None
            flat = (polished_flat(_CALLS, fin_n, res.eof_name, temps) if _CALLS
                    else [final] * len(temps))
            recs[tag].append([blended(_CALLS, final, t) for t in temps] + [final] + flat)
            data_inv[tag].append(data_invariants(half))
    cpu = time.process_time() - c0
    a, b = np.array(recs["a"]), np.array(recs["b"])  # (n, 2 len(temps) + 1, 7)
    if args.save:
        np.savez(args.save, a=a, b=b, data_a=np.array(data_inv["a"]),
                 data_b=np.array(data_inv["b"]), idx=idx, labels=labels[idx])
    names = [f"T={t:g}" if t < 1e8 else "T=inf (plain mean)" for t in temps] + ["final fit"]
    names += [f"polished flat T={t:g}" for t in temps]
    figs = {}
    for j, name in enumerate(names):
        figs[name] = rank_figures(wt * (a[:, j] - off) / spr, wt * (b[:, j] - off) / spr)
        sd = np.concatenate([a[:, j], b[:, j]]).std(axis=0)  # pooled z-score (unsupervised)
        figs[name + ", pooled"] = rank_figures(a[:, j] / sd, b[:, j] / sd)
    report = {"config": {"n_models": int(n), "seed": args.seed, "space": SPACE_3D,
                         "pinned_one_core": pinned, "temperatures_in_se": temps},
              "fit_cpu_s": cpu, "variants": figs,
              "choose_calls_per_fit": {str(c): int(np.sum(np.array(n_calls) == c))
                                       for c in sorted(set(n_calls))}}
    print(f"\nsoft choice: {n} PSB models, seed {args.seed}; choose calls per fit "
          f"{report['choose_calls_per_fit']}\n")
    print(table([{"coarse from": nm, "top-1% fraction": f["top1pct_fraction"],
                  "median rank": f["median_rank"], "worst rank": f["worst_rank"],
                  "within/between": f["ratio"]} for nm, f in figs.items()],
                ["coarse from", "top-1% fraction", "median rank", "worst rank",
                 "within/between"]))
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
