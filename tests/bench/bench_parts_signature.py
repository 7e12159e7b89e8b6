"""Retrieval by multi-part fits: ``superquadric-parts-3d-v1`` against D2 on PSB train.

Run from the repository root::

    python tests/bench/bench_parts_signature.py [--all] [--cache DIR]

Each model of the PSB training split (``../shared/data/psb-train.npz``; by default the fixed,
balanced subset of ``bench_signature --quick``: the first 4 models of each class with >= 6)
is decomposed with :func:`shapelib.decompose` (defaults, seed 0), and scored by leave-one-out
nearest neighbour, first and second tier with Euclidean distance in the parts space, next to
the D2 shape distribution of the same points (L1) and the ``superquadric-3d-v2`` data level
(the point-cloud descriptors alone), computed in the same run.  ``--cache`` keeps each
decomposition's ``to_dict()`` so that a rerun only scores.  Writes
``tests/bench/results/parts_signature.json``.

``--halves N`` adds the two-halves stability check of ``bench_real.py`` on the first ``N``
models of the set: each model's points split into two disjoint, independently posed,
rescaled, 1 %-noise halves (``bench_real.make_halves``, seed 2024), each decomposed; reported
are the fraction of (model, direction) whose other half ranks within the top 1 % of the
``N`` other halves (at least rank 1), the rank-1 fraction and the ratio of the median
within-pair distance to the median distance between different models' halves, on the parts
signature and, for comparison, on D2 of the same halves.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import table, write_json  # noqa: E402
from bench_real import make_halves, rank_figures  # noqa: E402
from bench_signature import _quick_subset, d2_descriptor, pairwise, retrieval_scores  # noqa: E402

import shapelib  # noqa: E402
from shapelib.descriptors import cloud_descriptors  # noqa: E402
from shapelib.parts import PartsResult  # noqa: E402
from shapelib.signature import _data_level, signature  # noqa: E402

DATA = REPO.parent / "shared" / "data"
SPACE = "superquadric-parts-3d-v1"
RESULT = REPO / "tests" / "bench" / "results" / "parts_signature.json"


def decomposition(points: np.ndarray, index: int | str, cache: Path | None) -> PartsResult:
    f = None if cache is None else cache / f"{index}.json"
    if f is not None and f.exists():
        return PartsResult.from_dict(json.loads(f.read_text()))
    res = shapelib.decompose(points, seed=0)
    if f is not None:
        f.write_text(json.dumps(res.to_dict()))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="all 904 models (default: 244)")
    ap.add_argument("--cache", type=Path, default=None, help="folder for decompositions")
    ap.add_argument("--halves", type=int, default=0,
                    help="two-halves stability on the first N models (0: off)")
    ap.add_argument("--no-retrieval", action="store_true",
                    help="only the --halves section (keeps the last run's retrieval scores)")
    args = ap.parse_args()
    path = DATA / "psb-train.npz"
    if not path.exists():
        print(f"skipped: {path} not found")
        return
    data = np.load(path)
    pts, labels = data["points"], data["labels"]
    idx = np.arange(len(labels)) if args.all else _quick_subset(labels)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    out = json.loads(RESULT.read_text()) if args.no_retrieval and RESULT.exists() else {}
    if not args.no_retrieval:
        out = retrieval(pts, labels, idx, args)
    if args.halves:
        out["halves"] = halves(pts, idx[: args.halves], args.cache)
    write_json("parts_signature", out)


def retrieval(pts: np.ndarray, labels: np.ndarray, idx: np.ndarray,
              args: argparse.Namespace) -> dict:
    """Leave-one-out scores of the parts space, D2 and the v2 data level on ``idx``."""
    t0 = time.process_time()
    sigs, d2, v2, parts = [], [], [], []
    for i in idx:
        x = pts[i].astype(float)
        res = decomposition(x, int(i), args.cache)
        sigs.append(signature(res, space=SPACE))
        parts.append(res.n_parts)
        d2.append(d2_descriptor(x, seed=0))
        v2.append(_data_level(cloud_descriptors(x)))
    cpu = time.process_time() - t0
    lab = labels[idx]
    scores = {SPACE: retrieval_scores(pairwise(np.stack(sigs)), lab),
              "D2 (64 bins, L1)": retrieval_scores(pairwise(np.stack(d2), "l1"), lab),
              "v2 data level (points only)": retrieval_scores(pairwise(np.stack(v2)), lab)}
    rows = [{"descriptor": k, **{m: round(v[m], 3) for m in ("nn", "ft", "st")}}
            for k, v in scores.items()]
    print(table(rows, ["descriptor", "nn", "ft", "st"]))
    print(f"{len(idx)} models, median {np.median(parts):.0f} parts, {cpu:.0f} s CPU")
    return {"n": int(len(idx)), "all": bool(args.all), "median_parts": float(np.median(parts)),
            "cpu_s": cpu, "scores": scores}


def halves(pts: np.ndarray, idx: np.ndarray, cache: Path | None) -> dict:
    """Two-halves stability of the parts signature (and of D2) on the models ``idx``."""
    t0 = time.process_time()
    sa, sb, da, db, n_parts = [], [], [], [], []
    for i in idx:
        ha, hb = make_halves(pts[i].astype(float), 2024, int(i))
        for h, key, sig, d2 in ((ha, "a", sa, da), (hb, "b", sb, db)):
            res = decomposition(h, f"half{key}-{int(i)}", cache)
            sig.append(signature(res, space=SPACE))
            d2.append(d2_descriptor(h, seed=0))
            n_parts.append(res.n_parts)
    cpu = time.process_time() - t0
    figs = {SPACE: rank_figures(np.stack(sa), np.stack(sb)),
            "D2 (64 bins, L2)": rank_figures(np.stack(da), np.stack(db))}
    rows = [{"descriptor": k, "top1pct": round(f["top1pct_fraction"], 3),
             "rank1": round(f["rank1_fraction"], 3), "median rank": f["median_rank"],
             "within/between": round(f["ratio"], 3)} for k, f in figs.items()]
    print(f"\ntwo halves, {len(idx)} models ({cpu:.0f} s CPU; {np.mean(n_parts):.1f} parts "
          "on average)")
    print(table(rows, ["descriptor", "top1pct", "rank1", "median rank", "within/between"]))
    return {"n": int(len(idx)), "cpu_s": cpu, "mean_parts": float(np.mean(n_parts)),
            "figures": figs}


if __name__ == "__main__":
    main()
