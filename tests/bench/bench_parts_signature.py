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

from _common import machine, table, write_json  # noqa: E402
from bench_signature import _quick_subset, d2_descriptor, pairwise, retrieval_scores  # noqa: E402

import shapelib  # noqa: E402
from shapelib.descriptors import cloud_descriptors  # noqa: E402
from shapelib.parts import PartsResult  # noqa: E402
from shapelib.signature import _data_level, signature  # noqa: E402

DATA = REPO.parent / "shared" / "data"
SPACE = "superquadric-parts-3d-v1"


def decomposition(points: np.ndarray, index: int, cache: Path | None) -> PartsResult:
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
    write_json("parts_signature", {"machine": machine(), "n": int(len(idx)),
                                   "all": bool(args.all), "median_parts": float(np.median(parts)),
                                   "cpu_s": cpu, "scores": scores})


if __name__ == "__main__":
    main()
