"""Derive the constants of the ``combined-3d-v1`` signature space (no labels are used).

Run from the repository root (needs ``../shared/data/psb-train.npz``; a few minutes on one
core, ``--cache DIR`` keeps the fits)::

    python tests/bench/calibrate_combined.py [--cache /tmp/fits] [--split-check]

It writes ``shapelib/_signature_combined.py``; the result is deterministic (fixed seeds).

What it computes
----------------
The raw vector of a fit (:func:`shapelib.signature.combined_raw`, 78 entries: the 7 coarse
invariants of the fitted superquadric, its residual profile (25 entries: the corner
region's point fraction, 1 minus the others, left out), the 41 cloud
descriptors and the 5 distance moments of the points) is standardised by its mean and
standard deviation over the 904 PSB training models (default fit, seed 0) and projected on
the ``N_COMPONENTS`` leading generalised eigenvectors of ``S_total v = lambda S_within v``:

* ``S_total``: covariance of the standardised vectors over the 904 models.
* ``S_within``: covariance of ``(A_i - B_i) / sqrt(2)`` over the 904 models, ``A_i`` and
  ``B_i`` the fits of two disjoint halves of model ``i``, each randomly rotated, rescaled and
  given 1 % noise (``bench_real.make_halves`` with seed 777; the stability benchmark uses
  seed 2026).  Fitting the halves puts the fit's own instability (its basin moving with the
  pose and the sampling) into ``S_within``, so components of the fitted parameters count
  only as far as they are reproducible.  No shrinkage.

Each eigenvector has unit within-shape variance (``V^T S_within V = I``), its sign fixed
(largest entry positive), and is weighted ``(lambda_k / lambda_1) ** WEIGHT_POWER``: a
slight up-weighting of the less stable components, which are those that separate similar
shapes.  The class labels of PSB are never read here; ``N_COMPONENTS``, ``WEIGHT_POWER``
and the distance moments were chosen by looking at PSB retrieval (in sample), so
``--split-check`` also calibrates on one half of the models and scores the other half.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_signature as bs  # noqa: E402
from bench_real import make_halves  # noqa: E402
from calibrate_signature import _fmt  # noqa: E402

from shapelib.signature import combined_raw  # noqa: E402

OUT = REPO / "shapelib" / "_signature_combined.py"
N_COMPONENTS = 50
WEIGHT_POWER = -0.125
HALVES_SEED = 777


def raw_vectors(clouds: list[np.ndarray], jobs: int) -> np.ndarray:
    results = bs.fit_all(clouds, jobs)
    bad = bs._crashes(results)
    if bad:
        raise SystemExit(f"{len(bad)} calibration fits raised: {bad[0]}")
    return np.array([combined_raw(r) for r in results])


def calibrate(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """Constants from the models' raw vectors ``x`` (n, 78) and their halves ``a``, ``b``."""
    mean, spread = x.mean(axis=0), x.std(axis=0)
    z = (x - mean) / spread
    d = ((a - b) / spread) / np.sqrt(2.0)
    sw = d.T @ d / len(d)
    st = np.cov(z.T)
    lam, vec = sla.eigh(st, sw)  # vec.T @ sw @ vec = I: unit within-shape variance
    order = np.argsort(lam)[::-1][:N_COMPONENTS]
    proj = vec[:, order]
    sign = np.sign(proj[np.argmax(np.abs(proj), axis=0), np.arange(proj.shape[1])])
    ratio = lam[order]
    return {"mean": mean, "spread": spread, "projection": proj * sign, "ratio": ratio,
            "weight": (ratio / ratio[0]) ** WEIGHT_POWER}


def _vectors(c: dict[str, np.ndarray], x: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """The space's vectors from raw vectors (as :mod:`shapelib.signature` builds them)."""
    return np.concatenate([coarse, ((x - c["mean"]) / c["spread"]) @ c["projection"]
                           * c["weight"]], axis=1)


def split_check(x: np.ndarray, a: np.ndarray, b: np.ndarray, coarse: np.ndarray,
                labels: np.ndarray) -> dict[str, Any]:
    """Calibrate on the even-indexed models and score the odd ones, and the reverse."""
    out: dict[str, Any] = {}
    halves = {"even": np.arange(0, len(x), 2), "odd": np.arange(1, len(x), 2)}
    full = calibrate(x, a, b)
    for cal, test in (("even", "odd"), ("odd", "even")):
        c = calibrate(x[halves[cal]], a[halves[cal]], b[halves[cal]])
        t = halves[test]
        out[f"calibrated on {cal}, scored on {test}"] = bs.retrieval_scores(
            bs.pairwise(_vectors(c, x[t], coarse[t])), labels[t])
        out[f"calibrated on all, scored on {test}"] = bs.retrieval_scores(
            bs.pairwise(_vectors(full, x[t], coarse[t])), labels[t])
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="", help="directory for pickled fits (reused)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--split-check", action="store_true",
                    help="also calibrate on half the models and score the other half")
    args = ap.parse_args(argv)
    bs.CACHE = Path(args.cache) if args.cache else None
    data = np.load(bs.DATA / "psb-train.npz")
    pts = data["points"].astype(float)
    x = raw_vectors(list(pts), args.jobs)
    halves: list[np.ndarray] = []
    for i in range(len(pts)):
        halves.extend(make_halves(pts[i], HALVES_SEED, i))
    h = raw_vectors(halves, args.jobs)
    a, b = h[0::2], h[1::2]
    c = calibrate(x, a, b)
    n_raw = x.shape[1]
    text = (
        '"""Constants of the ``combined-3d-v1`` combined level (generated, do not edit).\n\n'
        "Written by ``tests/bench/calibrate_combined.py`` (see its docstring); entry order\n"
        "as :func:`shapelib.signature.combined_raw`.\n"
        '"""\n\nimport numpy as np\n\n'
        f"#: Mean and standard deviation of each of the {n_raw} raw entries over the 904 PSB "
        "training models.\n"
        f"MEAN = {_fmt(c['mean'])}\n"
        f"SPREAD = {_fmt(c['spread'])}\n"
        f"#: ({n_raw}, {N_COMPONENTS}) projection of the standardised raw vector; column k is "
        "the k-th\n#: generalised eigenvector (total vs within-shape covariance), unit "
        "within-shape variance.\n"
        f"PROJECTION = {_fmt(c['projection'])}\n"
        f"#: Weight of each component: (ratio / ratio[0]) ** {WEIGHT_POWER}.\n"
        f"WEIGHT = {_fmt(c['weight'])}\n"
        "#: Between/within variance ratio of each component.\n"
        f"RATIO = {_fmt(c['ratio'])}\n"
    )
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(REPO)}; variance ratios "
          f"{np.array2string(c['ratio'], precision=1, max_line_width=200)}")
    if args.split_check:
        from shapelib.signature import signature

        res = bs.fit_all(list(pts), args.jobs)
        coarse = np.stack([signature(r, space="superquadric-3d-v1")[:7] for r in res])
        for k, v in split_check(x, a, b, coarse, data["labels"]).items():
            print(f"  {k:36s} NN {v['nn']:.3f} FT {v['ft']:.3f} ST {v['st']:.3f}")


if __name__ == "__main__":
    main()
