"""Ceiling of the two-halves stability of the coarse level (issue 12 item 2): fit or descriptor?

Run from the repository root::

    python tests/bench/analyze_stability_ceiling.py [--n N] [--seed 2026] [--out NAME]

The protocol of ``bench_real.py``'s ``stability`` section (its :func:`make_halves`: two
disjoint 1,024-point halves of each PSB training model, each rotated, rescaled log-uniformly in
[0.1, 10], shifted and with 1 % noise; model ``i``'s randomness from ``default_rng([seed, i])``,
so a ``--n`` run sees exactly the halves of the full run), scored with its
:func:`rank_figures` (top 1 % = rank <= max(1, N // 100), ties against the pair; within-pair /
between-model median distance ratio) on three 7-component vectors per half:

``fit_coarse``
    The coarse level of the default 3D space (``coarse(signature(fit(half)))``): rotation
    invariants of the fitted superquadric's closed-form solid moments, orders 2 and 4.
``data_space``
    The *same seven invariants* computed from the half's points instead of the fitted solid
    (:func:`data_invariants`), standardised with the space's own coarse offsets, spreads and
    weights (so the distances are on the scale of ``fit_coarse``).
``data_pooled`` / ``fit_pooled``
    The data's and the fit's invariants each z-scored by their standard deviation over all
    halves of the run (unsupervised; removes the space's weighting, which was calibrated on
    random superquadrics, not on surface samples).

If the data's own invariants do not reach the target (>= 0.95 of pairs in the top 1 %, ratio
<= 0.1), no model fitted to the halves can be expected to through these invariants: the
descriptor (orders 2 and 4 of the moments) bounds it, not the fit.

One process (pinned to one core), BLAS threads limited by the fit itself; prints a table and
writes ``tests/bench/results/<out>.json``.  Needs ``../shared/data`` (skips otherwise).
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
from bench_real import (  # noqa: E402
    DATA,
    SPACE_3D,
    load_psb,
    make_halves,
    rank_figures,
    stratified_order,
)

import shapelib  # noqa: E402
from shapelib.params import SuperquadricParams  # noqa: E402
from shapelib.signature import coarse, get_space, signature  # noqa: E402
from shapelib.superquadric import sample_surface  # noqa: E402


def data_invariants(points: np.ndarray) -> np.ndarray:
    """The coarse level's seven rotation invariants of a point cloud's own moments (7,).

    The same functions as :func:`shapelib.signature.moments._coarse_raw_3d` computes of a
    fitted solid, with the expectations taken over the points: covariance ``L`` (eigenvalues
    ``l1 >= l2 >= l3``, eigenvectors ``V``), whitened points ``z = (x - c) V diag(l)^(-1/2)``,
    ``W_ijkl = E[z_i z_j z_k z_l]``, ``N = W_ijkk``, ``D = diag(l) / sum(l) - I/3``:
    ``0.5 log(l2/l1)``, ``0.5 log(l3/l1)``, ``tr N``, ``eig_max(N) / tr N``,
    ``eig_min(N) / tr N``, ``W_iijj D_ii D_jj`` and ``N_ii D_ii``.

    Parameters
    ----------
    points : (N, 3) array_like
        Any units; the invariants are scale free.
    """
    x = np.asarray(points, float)
    y = x - x.mean(axis=0)
    cov = y.T @ y / len(y)
    lam, vec = np.linalg.eigh(cov)
    lam, vec = lam[::-1], vec[:, ::-1]
    z = (y @ vec) / np.sqrt(lam)
    zz = z[:, :, None] * z[:, None, :]  # (N, 3, 3)
    w2 = np.einsum("nii,njj->ij", zz, zz) / len(z)  # W_iijj
    nmat = np.einsum("nij,nkk->ij", zz, zz) / len(z)  # N_ij = W_ijkk
    k4 = float(np.trace(nmat))
    ev = np.linalg.eigvalsh(nmat)
    dev = lam / lam.sum() - 1.0 / 3.0
    return np.array([0.5 * np.log(lam[1] / lam[0]), 0.5 * np.log(lam[2] / lam[0]), k4,
                     ev[-1] / k4, ev[0] / k4, dev @ w2 @ dev, np.diag(nmat) @ dev])


def surface_invariants(size: np.ndarray, eps: np.ndarray, n: int = 8192) -> np.ndarray:
    """:func:`data_invariants` of ``n`` area-weighted samples of a superquadric's surface (7,).

    A function of the fitted parameters only (the model's own surface, not the data); seeded.
    """
    p = SuperquadricParams(size=np.asarray(size, float), eps=np.asarray(eps, float))
    return data_invariants(sample_surface(p, n, seed=0))


def random_shape_scale(fn: Any, m: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of ``fn(size, eps)`` over random superquadrics.

    The coarse level's own recipe for its offsets and spreads: semi-axes log-uniform over a
    4:1 range, exponents uniform in [0.1, 1.9].
    """
    rng = np.random.default_rng(seed)
    vals = np.array([fn(np.exp(rng.uniform(0, np.log(4.0), 3)), rng.uniform(0.1, 1.9, 2))
                     for _ in range(m)])
    return vals.mean(axis=0), vals.std(axis=0)


def _pooled(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sd = np.concatenate([a, b]).std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    return a / sd, b / sd


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None, help="first N models of bench_real's order")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default="stability_ceiling")
    ap.add_argument("--save", default=None,
                    help="also write every half's raw vectors to this .npz (outside the repo)")
    args = ap.parse_args(argv)
    if not (DATA / "psb-train.npz").exists():
        print(f"analyze_stability_ceiling: skipped, {DATA / 'psb-train.npz'} not found")
        return 0
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    pinned = pin_one_core()
    shapelib.warmup()
    pts, labels, _ = load_psb()
    order = stratified_order(labels, args.seed)
    n = len(labels) if args.n is None else max(2, min(args.n, len(labels)))
    idx = np.sort(order[:n])
    spec = get_space(SPACE_3D)
    k = int(spec.levels["coarse"])
    off, spr, wt = spec.offset[:k], spec.spread[:k], spec.weight[:k]
    fit_c = {"a": [], "b": []}
    dat = {"a": [], "b": []}
    eps = {"a": [], "b": []}
    surf = {"a": [], "b": []}
    c0 = time.process_time()
    for i in idx:
        for tag, half in zip("ab", make_halves(pts[i], args.seed, int(i)), strict=True):
            res = shapelib.fit(half, seed=0)
            fit_c[tag].append(coarse(signature(res, space=SPACE_3D), SPACE_3D).astype(float))
            dat[tag].append(data_invariants(half))
            eps[tag].append([float(e) for e in res.params.eps])
            surf[tag].append(surface_invariants(res.params.size, res.params.eps))
    cpu = time.process_time() - c0
    fa, fb = np.array(fit_c["a"]), np.array(fit_c["b"])
    da, db = np.array(dat["a"]), np.array(dat["b"])
    da_s, db_s = wt * (da - off) / spr, wt * (db - off) / spr
    # the fit's raw invariants back from its standardised coarse level (for the pooled scale)
    ra, rb = fa * spr / wt + off, fb * spr / wt + off
    sa, sb = np.array(surf["a"]), np.array(surf["b"])
    s_off, s_spr = random_shape_scale(surface_invariants)
    variants = {"fit_coarse": (fa, fb), "data_space": (da_s, db_s),
                "data_pooled": _pooled(da, db), "fit_pooled": _pooled(ra, rb),
                "fit_surface_random_scale": ((sa - s_off) / s_spr, (sb - s_off) / s_spr),
                "fit_surface_pooled": _pooled(sa, sb)}
    figs = {name: rank_figures(a, b) for name, (a, b) in variants.items()}
    # per-component within/between ratio (median |a_i - b_i| over median |a_i - b_j|)
    per_comp = {}
    for name, (a, b) in (("fit", (ra, rb)), ("data", (da, db)), ("fit_surface", (sa, sb))):
        d_all = np.abs(a[:, None, :] - b[None, :, :])
        off_diag = ~np.eye(len(a), dtype=bool)
        per_comp[name] = [float(np.median(np.abs(a[:, j] - b[:, j]))
                                / np.median(d_all[:, :, j][off_diag])) for j in range(k)]
    report: dict[str, Any] = {
        "config": {"n_models": int(n), "seed": args.seed, "space": SPACE_3D,
                   "pinned_one_core": pinned, "argv": list(sys.argv[1:] if argv is None
                                                           else argv)},
        "fit_cpu_s": cpu, "variants": figs, "per_component_ratio": per_comp,
        "components": list(spec.components[:k]), "psb_indices": idx.tolist()}
    if args.save:
        np.savez(args.save, fit_a=ra, fit_b=rb, data_a=da, data_b=db, surf_a=sa, surf_b=sb,
                 eps_a=np.array(eps["a"]), eps_b=np.array(eps["b"]), idx=idx)
    rows = [{"vector": name, "top-1% fraction": f["top1pct_fraction"],
             "rank-1 fraction": f["rank1_fraction"], "median rank": f["median_rank"],
             "worst rank": f["worst_rank"], "within/between": f["ratio"]}
            for name, f in figs.items()]
    print(f"\nstability ceiling: {n} PSB models, seed {args.seed}, top 1% = rank <= "
          f"{figs['fit_coarse']['top1pct_k']}; fits {cpu:.0f} s CPU\n")
    print(table(rows, ["vector", "top-1% fraction", "rank-1 fraction", "median rank",
                       "worst rank", "within/between"]))
    print("\nper-component within/between (raw invariants):")
    print(table([{"component": c, **{nm: v[j] for nm, v in per_comp.items()}}
                 for j, c in enumerate(spec.components[:k])],
                ["component", *per_comp]))
    path = write_json(args.out, report)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
