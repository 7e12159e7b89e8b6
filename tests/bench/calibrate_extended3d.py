"""Derive the constants of the ``extended-3d-v2`` surface level (no labels are used).

Run from the repository root (needs ``../shared/data/psb-train.npz``; about 10 minutes of
one core, ``--cache DIR`` keeps the fits)::

    python tests/bench/calibrate_extended3d.py [--cache /tmp/fits] [--split-check] [--raw F]

It writes ``shapelib/_signature_extended3d.py``; the result is deterministic (fixed seeds).

What it computes
----------------
The calibration models are the PSB training models *outside* the 244-model subset that
``bench_signature`` scores (``_quick_subset``), every third one in index order (220
models), so the benchmark's PSB and two-halves figures are out of sample.  Each model is
fitted with ``shapelib.fit(points, model="extended", seed=0)``, and so is each of its two
disjoint halves (``bench_real.make_halves`` with seed 777; the stability benchmark uses seed
2026), each randomly rotated, rescaled and given 1 % noise.  The raw vector of each fit is
:func:`shapelib.signature.surface.surface_raw` (58 entries: descriptors of the fitted
surface and the exponent-function samples); it is standardised by its mean and standard
deviation over the models and projected on the ``N_COMPONENTS`` leading generalised
eigenvectors of ``S_total v = lambda S_within v``:

* ``S_total``: covariance of the standardised raw vectors of the models.
* ``S_within``: covariance of ``(A_i - B_i) / sqrt(2)``, ``A_i`` and ``B_i`` the raw vectors
  of the fits of model ``i``'s halves, with ``SHRINK`` shrinkage towards its diagonal (220
  pairs for 58 entries).  Fitting the halves puts the fit's own instability (where the
  exponent functions wander for the same shape) into ``S_within``, so a direction counts only
  as far as it is reproducible.

Each eigenvector has unit within-shape variance, its sign fixed (largest entry positive), and
weight ``(lambda_k / lambda_1) ** WEIGHT_POWER`` (as ``combined-3d-v1``).  The class labels
are never read here; ``N_COMPONENTS`` (16) and ``SHRINK`` (0.3) were chosen among 8-40
components and shrinkage 0, 0.1, 0.3 by ``--split-check`` (which reads the labels of the
calibration models only: it calibrates on the even-indexed calibration models and scores the
odd ones, and back).  The variance ratios fall to about 1 by the 20th component: beyond
that, the fitted surfaces of two halves of one model differ as much as two models do.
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

from shapelib.signature.surface import surface_raw  # noqa: E402

OUT = REPO / "shapelib" / "_signature_extended3d.py"
N_COMPONENTS = 16
WEIGHT_POWER = -0.125
SHRINK = 0.3
HALVES_SEED = 777


def calibration_models(labels: np.ndarray) -> np.ndarray:
    """Every third PSB model outside the benchmark's 244-model subset (index order)."""
    held = set(bs._quick_subset(labels).tolist())
    return np.array([i for i in range(len(labels)) if i not in held])[::3]


def raw_vectors(clouds: list[np.ndarray], jobs: int) -> np.ndarray:
    results = bs.fit_all(clouds, jobs, model="extended")
    bad = bs._crashes(results)
    if bad:
        raise SystemExit(f"{len(bad)} calibration fits raised: {bad[0]}")
    return np.array([surface_raw(r.params) for r in results])


def calibrate(x: np.ndarray, a: np.ndarray, b: np.ndarray, n_components: int = N_COMPONENTS,
              shrink: float = SHRINK) -> dict[str, np.ndarray]:
    """Constants from the models' raw vectors ``x`` (n, 58) and their halves ``a``, ``b``."""
    mean, spread = x.mean(axis=0), x.std(axis=0)
    z = (x - mean) / spread
    d = ((a - b) / spread) / np.sqrt(2.0)
    sw = d.T @ d / len(d)
    sw = (1.0 - shrink) * sw + shrink * np.diag(np.diag(sw))
    st = np.cov(z.T)
    lam, vec = sla.eigh(st, sw)  # vec.T @ sw @ vec = I: unit within-shape variance
    order = np.argsort(lam)[::-1][:n_components]
    proj = vec[:, order]
    sign = np.sign(proj[np.argmax(np.abs(proj), axis=0), np.arange(proj.shape[1])])
    ratio = lam[order]
    return {"mean": mean, "spread": spread, "projection": proj * sign, "ratio": ratio,
            "weight": (ratio / ratio[0]) ** WEIGHT_POWER}


def vectors(c: dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """The projected surface levels of raw vectors ``x`` under constants ``c``."""
    return ((x - c["mean"]) / c["spread"]) @ c["projection"] * c["weight"]


def split_check(x: np.ndarray, a: np.ndarray, b: np.ndarray, labels: np.ndarray,
                n_components: int = N_COMPONENTS, shrink: float = SHRINK) -> dict[str, Any]:
    """Calibrate on the even-indexed calibration models, score the odd ones, and back."""
    out: dict[str, Any] = {}
    halves = {"even": np.arange(0, len(x), 2), "odd": np.arange(1, len(x), 2)}
    for cal, test in (("even", "odd"), ("odd", "even")):
        h, t = halves[cal], halves[test]
        c = calibrate(x[h], a[h], b[h], n_components, shrink)
        out[f"calibrated on {cal}, scored on {test}"] = bs.retrieval_scores(
            bs.pairwise(vectors(c, x[t])), labels[t])
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="", help="directory for pickled fits (reused)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--split-check", action="store_true",
                    help="also calibrate on half the calibration models, score the other half")
    ap.add_argument("--raw", default="", help="an .npz of the raw vectors: read when it exists "
                    "(written by an earlier run with the same code), else written")
    args = ap.parse_args(argv)
    bs.CACHE = Path(args.cache) if args.cache else None
    data = np.load(bs.DATA / "psb-train.npz")
    idx = calibration_models(data["labels"])
    pts = data["points"][idx].astype(float)
    raw = Path(args.raw) if args.raw else None
    if raw is not None and raw.exists():
        saved = np.load(raw)
        if not np.array_equal(saved["models"], idx):
            raise SystemExit(f"{raw} holds other calibration models")
        x, a, b = saved["x"], saved["a"], saved["b"]
    else:
        x = raw_vectors(list(pts), args.jobs)
        halves: list[np.ndarray] = []
        for i, p in zip(idx, pts, strict=True):
            halves.extend(make_halves(p, HALVES_SEED, int(i)))
        h = raw_vectors(halves, args.jobs)
        a, b = h[0::2], h[1::2]
        if raw is not None:
            np.savez(raw, x=x, a=a, b=b, models=idx)
    c = calibrate(x, a, b)
    n_raw = x.shape[1]
    text = (
        '"""Constants of the ``extended-3d-v2`` surface level (generated, do not edit).\n\n'
        "Written by ``tests/bench/calibrate_extended3d.py`` (see its docstring); entry order\n"
        "as :func:`shapelib.signature.surface.surface_raw`.\n"
        '"""\n\nimport numpy as np\n\n'
        f"#: Mean and standard deviation of each of the {n_raw} raw entries over the {len(idx)} "
        "calibration\n#: models (PSB train outside the benchmark's 244-model subset).\n"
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
        for k, v in split_check(x, a, b, data["labels"][idx]).items():
            print(f"  {k:36s} NN {v['nn']:.3f} FT {v['ft']:.3f} ST {v['st']:.3f}")


if __name__ == "__main__":
    main()
