"""Where does the fit of one half lose its partner's basin?  (issue 12 item 2)

Run from the repository root (needs ``../shared/data``; with ``--cache`` shared with
``analyze_stability_metric.py`` only the missed pairs are refitted, a few minutes of CPU)::

    python tests/bench/analyze_stability_misses.py [--pairs 30] [--cache /tmp/dir]

An analysis, not a feature.  On ``bench_real.py``'s two-halves protocol (seed 2026), take the
first ``--pairs`` models (in file order) whose partner is *not* in the top 1 % in one of the
two directions on the default space's coarse level.  Refit each of their halves with every
candidate of the search recorded: the survivors of each :func:`shapelib.fit_starts.probe` and
the candidates of each :func:`shapelib.fit_select.choose` inside the plain path, and whether
the fit took the robust (EM) path, which calls neither ``choose`` nor the plain stage.  For
each half: the coarse distance of its final fit to the *partner's* final fit, and the smallest
distance of any probe survivor / choose candidate to it, and how the choice that held the
candidate nearest the partner treated it: ``chosen`` (a later stage replaced it), ``lost a
tie`` (its paired z score against the best was within ``TOL.tie_z`` and the incumbent or the
minimum volume won) or ``significantly worse`` on this half's points.  A candidate within the median
within-pair distance of the benchmark (``--near``, 0.49 in the space's units, from
``tests/bench/results/real_stability.json``) means the search reached the partner's basin and
a choice discarded it; none means the search never got there.

Prints a table and writes ``tests/bench/results/<out>.json``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import REPO, pin_one_core, table, write_json  # noqa: E402
from analyze_stability_metric import EVAL_SEED, fit_halves, space_map  # noqa: E402
from bench_real import DATA, load_psb, make_halves, pair_ranks  # noqa: E402

import shapelib  # noqa: E402
from shapelib import fit_lsq  # noqa: E402
from shapelib.defaults import TOL  # noqa: E402
from shapelib.eof import Problem  # noqa: E402
from shapelib.signature.moments import _surface_raw_3d  # noqa: E402

_PROBES: list[list[Any]] = []
_CHOICES: list[list[Any]] = []


def _z_scores(cands: list, x: np.ndarray, eof: str) -> np.ndarray:
    """Each candidate's paired z score against the lowest-EOF one: the statistic that
    :func:`shapelib.fit_select.choose` compares with ``TOL.tie_z`` (0 for the best)."""
    rows = []
    for c in cands:
        pr = Problem(x=x, eof=eof, r0=c.rotation)
        r = pr.residuals(pr.pack(c))
        rows.append(r * r)
    r2 = np.asarray(rows)
    ex = r2 - r2[int(np.argmin(r2.sum(axis=1)))]
    se = ex.std(axis=1) / np.sqrt(r2.shape[1])
    return np.asarray(ex.mean(axis=1) / np.maximum(se, 1e-300))


def _record() -> None:
    """Wrap the fit's ``probe`` and ``choose`` (as :mod:`shapelib.fit_lsq` calls them)."""
    probe, choose = fit_lsq.probe, fit_lsq.choose

    def rec_probe(x: np.ndarray, starts: list, eof: str, **kw: Any) -> Any:
        out = probe(x, starts, eof, **kw)
        _PROBES.append([r[1] for r in out[0]])
        return out

    def rec_choose(cands: list, x: np.ndarray, eof: str, incumbent: int | None = None) -> int:
        won = choose(cands, x, eof, incumbent=incumbent)
        _CHOICES.append({"cands": list(cands), "z": _z_scores(cands, x, eof), "won": won})
        return won

    fit_lsq.probe, fit_lsq.choose = rec_probe, rec_choose  # type: ignore[assignment]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=30)
    ap.add_argument("--near", type=float, default=0.49)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--out", default="stability_misses")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"analyze_stability_misses: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    pts, labels, _ = load_psb()
    gal = fit_halves(pts, np.arange(len(labels)), EVAL_SEED, args.cache)
    off, mat = space_map()
    ca, cb = (gal["a"] - off) @ mat, (gal["b"] - off) @ mat
    k = max(1, len(labels) // 100)
    worst = np.maximum(pair_ranks(ca, cb), pair_ranks(cb, ca))
    missed = np.flatnonzero(worst > k)[: args.pairs]

    def vec(p: Any) -> np.ndarray:
        return (_surface_raw_3d(p.size, p.eps) - off) @ mat

    _record()
    rows: list[dict[str, Any]] = []
    for i in missed:
        halves = make_halves(pts[i], EVAL_SEED, int(i))
        for tag, x, own, other in (("a", halves[0], ca[i], cb[i]), ("b", halves[1], cb[i], ca[i])):
            _PROBES.clear()
            _CHOICES.clear()
            res = shapelib.fit(x, seed=0)
            dp = [float(np.linalg.norm(vec(c) - other)) for pr in _PROBES for c in pr]
            dc = [float(np.linalg.norm(vec(c) - other)) for ch in _CHOICES for c in ch["cands"]]
            # the choice that held the candidate nearest the partner: how it was decided
            fate = None
            if dc:
                best = (np.inf, None, 0)
                for ch in _CHOICES:
                    for j, c in enumerate(ch["cands"]):
                        dj = float(np.linalg.norm(vec(c) - other))
                        if dj < best[0]:
                            best = (dj, ch, j)
                ch, j = best[1], best[2]
                z = float(ch["z"][j])
                fate = ("chosen" if j == ch["won"] else
                        "lost a tie" if z <= TOL.tie_z else "significantly worse")
                fate_z = z
            else:
                fate_z = None
            rows.append({"model": int(i), "half": tag, "robust": bool(res.config["robust"]),
                         "final_to_partner": float(np.linalg.norm(own - other)),
                         "nearest_probe_survivor": min(dp) if dp else None,
                         "nearest_choose_candidate": min(dc) if dc else None,
                         "n_probe_survivors": len(dp), "n_choose_candidates": len(dc),
                         "partner_candidate_fate": fate, "partner_candidate_z": fate_z})
    plain = [r for r in rows if not r["robust"]]
    reached = [r for r in plain if r["nearest_choose_candidate"] is not None
               and r["nearest_choose_candidate"] <= args.near]
    probed = [r for r in rows if r["nearest_probe_survivor"] is not None
              and r["nearest_probe_survivor"] <= args.near]
    summary = {"halves": len(rows), "robust_path": len(rows) - len(plain),
               "plain_path": len(plain),
               "plain_with_partner_basin_among_choose_candidates": len(reached),
               "with_partner_basin_among_probe_survivors": len(probed),
               "fate_of_the_partner_candidate (plain, reached)": {
                   f: sum(r["partner_candidate_fate"] == f for r in reached)
                   for f in ("chosen", "lost a tie", "significantly worse")},
               "near": args.near}
    report = {"config": {"pairs": int(len(missed)), "seed": EVAL_SEED, "top1pct_k": k,
                         "pinned_one_core": pinned,
                         "argv": list(sys.argv[1:] if argv is None else argv)},
              "summary": summary, "halves": rows}
    print(f"\nmissed pairs: {len(missed)} models (rank > {k} in a direction), both halves\n")
    print(table(rows, ["model", "half", "robust", "final_to_partner", "nearest_probe_survivor",
                       "nearest_choose_candidate", "n_probe_survivors",
                       "n_choose_candidates", "partner_candidate_fate", "partner_candidate_z"]))
    print("\n", summary)
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
