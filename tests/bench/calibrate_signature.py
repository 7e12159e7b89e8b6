"""Derive the constants of the ``superquadric-3d-v2`` data level (no labels are used).

Run from the repository root (needs ``../shared/data/psb-train.npz``; about a minute)::

    python tests/bench/calibrate_signature.py

It writes ``shapelib/_signature_v2.py``; the result is deterministic (fixed seeds).

What it computes
----------------
The data level of ``superquadric-3d-v2`` is a linear map of the 41 pose-invariant cloud
descriptors of :mod:`shapelib.descriptors`: each descriptor is standardised by its mean and
standard deviation over the 904 PSB training models, and the standardised vector is projected
on the 25 directions that best separate *different shapes* from *the same shape resampled*:
the leading generalised eigenvectors of ``S_total v = lambda S_within v``.

* ``S_total``: covariance of the standardised descriptors over the 904 PSB models.
* ``S_within``: covariance of the difference between two copies of one shape, divided by 2,
  summed over two sources of copies: (a) every third PSB model, split into two disjoint random
  halves of 1,024 points; (b) 80 random superquadrics (the benchmark's generator, seed 99,
  not the benchmark's shapes), each sampled twice with 500-1,000 points, 1 % noise and a
  random pose.  Source (b) keeps the directions that are noisy on small, clean clouds (the
  invariance benchmark's regime) out of the leading ones.  10 % shrinkage towards the diagonal.

The class labels of PSB are never read: "same shape" means the same model, resampled.  Each
eigenvector is scaled to unit within-shape variance and its sign fixed (largest entry
positive).  The choice of descriptor blocks, of source (b) and of the weight of the data level
against the coarse level (``DATA_WEIGHT`` in :mod:`shapelib.signature`) were made by looking at
PSB retrieval, the invariance benchmark and the real scans, i.e. in sample (see the README).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.linalg as sla

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_signature import random_shapes  # noqa: E402

from shapelib.descriptors import cloud_descriptors, descriptor_names  # noqa: E402
from shapelib.generate import generate_with_truth  # noqa: E402

DATA = REPO.parent / "shared" / "data"
OUT = REPO / "shapelib" / "_signature_v2.py"
N_COMPONENTS = 25
SHRINK = 0.1


def psb_points() -> np.ndarray:
    return np.load(DATA / "psb-train.npz")["points"].astype(float)


def psb_halves(points: np.ndarray, seed: int = 777) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors of two disjoint random halves of every third PSB model."""
    rng = np.random.default_rng(seed)
    a, b = [], []
    for i in range(0, len(points), 3):
        perm = rng.permutation(points.shape[1])
        half = points.shape[1] // 2
        a.append(cloud_descriptors(points[i][perm[:half]]))
        b.append(cloud_descriptors(points[i][perm[half:]]))
    return np.array(a), np.array(b)


def synthetic_pairs(seed: int = 99, n_shapes: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors of two fresh samplings of each of ``n_shapes`` random superquadrics."""
    rng = np.random.default_rng(seed)
    out: list[list[np.ndarray]] = [[], []]
    for a, e, _ in random_shapes(3, n_shapes, rng):
        for k in range(2):
            scale = 10.0 ** rng.uniform(-1.0, 1.0)
            n = int(rng.integers(500, 1001))
            pts, _ = generate_with_truth("superquadric", size=a * scale, eps=e, n=n,
                                         noise=0.01, pose="random",
                                         seed=int(rng.integers(2**31)))
            out[k].append(cloud_descriptors(pts))
    return np.array(out[0]), np.array(out[1])


def calibrate() -> dict[str, np.ndarray]:
    pts = psb_points()
    x = np.array([cloud_descriptors(p) for p in pts])
    mean, spread = x.mean(axis=0), x.std(axis=0)
    z = (x - mean) / spread
    sw = np.zeros((z.shape[1], z.shape[1]))
    for a, b in (psb_halves(pts), synthetic_pairs()):
        d = ((a - mean) / spread - (b - mean) / spread) / np.sqrt(2.0)
        sw += d.T @ d / len(d)
    sw = (1.0 - SHRINK) * sw + SHRINK * np.diag(np.diag(sw))
    st = np.cov(z.T)
    lam, vec = sla.eigh(st, sw)  # vec.T @ sw @ vec = I: unit within-shape variance
    order = np.argsort(lam)[::-1][:N_COMPONENTS]
    proj = vec[:, order]
    sign = np.sign(proj[np.argmax(np.abs(proj), axis=0), np.arange(proj.shape[1])])
    proj = proj * sign
    return {"mean": mean, "spread": spread, "projection": proj, "ratio": lam[order]}


def _fmt(a: np.ndarray) -> str:
    """Source text of an array, lines within 100 characters."""
    import textwrap

    rows = a if a.ndim == 2 else a[None, :]
    body = "\n".join(textwrap.fill(", ".join(f"{v:.10g}" for v in r), 90,
                                   initial_indent="    [", subsequent_indent="     ") + "],"
                     for r in rows)
    return f"np.array([\n{body}\n])" + ("" if a.ndim == 2 else "[0]")


def _names(names: list[str]) -> str:
    import textwrap

    return "[\n" + textwrap.fill(", ".join(repr(n) for n in names), 95, initial_indent="    ",
                                 subsequent_indent="    ") + ",\n]"


def main() -> None:
    c = calibrate()
    text = (
        '"""Constants of the ``superquadric-3d-v2`` data level (generated, do not edit).\n\n'
        "Written by ``tests/bench/calibrate_signature.py`` (see its docstring); descriptor\n"
        "order as :func:`shapelib.descriptors.descriptor_names`.\n"
        '"""\n\nimport numpy as np\n\n'
        f"#: Descriptor names, in order ({len(descriptor_names())}).\n"
        f"NAMES = {_names(descriptor_names())}\n"
        "#: Mean and standard deviation of each descriptor over the 904 PSB training models.\n"
        f"MEAN = {_fmt(c['mean'])}\n"
        f"SPREAD = {_fmt(c['spread'])}\n"
        f"#: ({len(descriptor_names())}, {N_COMPONENTS}) projection of the standardised "
        "descriptors; column k is\n#: the k-th generalised eigenvector (total vs within-shape "
        "covariance), unit\n#: within-shape variance.\n"
        f"PROJECTION = {_fmt(c['projection'])}\n"
        "#: Between/within variance ratio of each component.\n"
        f"RATIO = {_fmt(c['ratio'])}\n"
    )
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(REPO)}; variance ratios "
          f"{np.array2string(c['ratio'], precision=1, max_line_width=200)}")


if __name__ == "__main__":
    main()
