"""Benchmark of :mod:`shapelib.signature`: invariance, determinism and retrieval on real data.

Run from the repository root::

    python tests/bench/bench_signature.py [--quick] [--jobs 2]

Sections
--------
invariance
    40 random shapes per dimension (a quarter of them ambiguous: equal sizes with square-ish or
    diamond-ish sections, equal exponents), each in 5 random rigid poses with a random scale
    in 0.1-10, fresh sampling (500-3000 points), shuffled points and 1 % Gaussian noise; every
    cloud is fitted with :func:`shapelib.fit` and leave-one-out nearest neighbour by Euclidean
    signature distance must find the same shape (target >= 99 %).
ambiguous
    Held-out ambiguous shapes only (another seed; every one equal sizes with a square-ish or
    diamond-ish section, or equal exponents; 3D: 40 shapes x 5 poses; 2D: the 6 distinct ones
    that fit x 20 poses), otherwise as ``invariance``.  Both sections put each miss down to
    the fit when the query's or its match's fit is in a wrong basin (RMS residual above 1.5 %
    of the size at 1 % noise) or the query's fitted surface is nearer (:func:`shape_gap`) the
    matched shape's truth than its own, else to the signature.
determinism
    The same cloud and seed, fitted twice, give bit-identical signatures.
psb
    Princeton Shape Benchmark training split (``../shared/data/psb-train.npz``): leave-one-out
    nearest neighbour, first tier and second tier per signature space, next to the D2 shape
    distribution (Osada et al. 2002) computed in the same run.
stability
    Issue 12's two-halves test for every 3D space: each PSB model's points split into two
    disjoint halves, each randomly rotated, rescaled 0.1-10 and given 1 % noise
    (``bench_real.make_halves``, seed 2026); for each model the rank of the other half among
    all other-half vectors (L2, both directions).  Target: the other half in the top 1 % for
    >= 95 % of the models (plain spaces on the default fit, extended ones on extended fits
    unless ``--extended none``; ``--quick``: the 244-model subset).
molars
    The 59 real primate molars (``../shared/data/specimens/primate-molars/points.npz``, 4,000
    points each, 4 genera): leave-one-out genus nearest neighbour, first and second tier, for
    every 3D space (plain spaces on the default fit, extended spaces on ``model="extended"``
    fits) next to D2 (L1) in the same run.
outlines
    The Momocs outlines (``../shared/data/outlines/*.jsonl``): the same scores (plain spaces
    on the default fit, extended spaces on ``model="extended"`` fits) against normalised
    elliptic Fourier descriptors of the data (pyefd, 10 harmonics); ``summary``: per
    parameter-only space (:data:`PARAMETER_ONLY_2D`) the files where its first tier beats
    EFD's (target: >= 5 of 7); ``stability_2d``: two resampled, posed copies at 1 % noise of
    every fourth outline (:func:`outline_stability`), the other copy's rank and the
    within/between variance ratio of every level of every 2D space.

Sections that need ``../shared/data`` are skipped with a message when it is absent.  Results
are printed as a table and written to ``tests/bench/results/signature.json``.  ``--quick``
uses 20 shapes per dimension, 244 PSB models (4 from each class of >= 6) and three outline
sets (about 3 minutes on 2 cores); the full run takes about 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import shapelib  # noqa: E402
from shapelib.generate import generate_with_truth  # noqa: E402
from shapelib.rotation import random_rotation  # noqa: E402
from shapelib.signature import (  # noqa: E402
    attach_residuals,
    signature,
    signature_spaces,
    space_for,
)

DATA = REPO.parent / "shared" / "data"
RESULTS = Path(__file__).resolve().parent / "results" / "signature.json"


# ---------------------------------------------------------------------------- synthetic shapes
def _fib_dirs(n: int, dim: int) -> np.ndarray:
    """Near-uniform unit directions (n, dim): a Fibonacci sphere (3D) or equal angles (2D)."""
    if dim == 2:
        t = np.linspace(-np.pi, np.pi, n, endpoint=False)
        return np.stack([np.cos(t), np.sin(t)], axis=1)
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _log_radius(size: np.ndarray, eps: np.ndarray, u: np.ndarray) -> np.ndarray:
    """log of the radial function of a model (own frame, unit volume) along directions u."""
    from shapelib.params import SuperquadricParams
    from shapelib.superquadric import log_implicit, volume

    p = SuperquadricParams(size=size, eps=eps)
    a = size / volume(p) ** (1.0 / len(size))
    e = eps[0]
    return -0.5 * e * log_implicit(u, a, eps, derivatives=False).lf


def _alignments(dim: int) -> list[np.ndarray]:
    """Axis permutations, each also turned by pi/4 about every axis (2D: about the origin)."""
    import itertools

    from shapelib.rotation import exp_so3, rot2d

    if dim == 2:
        return [np.eye(2), np.eye(2)[[1, 0]], rot2d(np.pi / 4)]
    perms = [np.eye(3)[list(p)] for p in itertools.permutations(range(3))]
    turns = [np.eye(3)] + [exp_so3(np.pi / 4 * np.eye(3)[k]) for k in range(3)]
    return [t @ p for p in perms for t in turns]


def shape_gap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """RMS log-radius gap between two models scaled to unit volume, best of fixed alignments.

    Independent of :mod:`shapelib.signature`: used only to keep the random shapes distinct.
    """
    dim = len(a[0])
    u = _fib_dirs(800 if dim == 3 else 360, dim)
    ra = _log_radius(a[0], a[1], u)
    return min(float(np.sqrt(np.mean((ra - _log_radius(b[0], b[1], u @ r.T)) ** 2)))
               for r in _alignments(dim))


GENERIC_MIX = ("generic", "square", "diamond", "equal", "generic")
AMBIGUOUS = ("square", "diamond", "equal")


def random_shapes(dim: int, n: int, rng: np.random.Generator, min_gap: float = 0.03,
                  kinds: Sequence[str] = GENERIC_MIX
                  ) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """``n`` random (size, eps, kind) with a mix of generic and ambiguous shapes.

    Kinds cycle through ``kinds``, by default: generic, square (``a1 == a2``, section exponent
    0.1-0.3), diamond (``a1 == a2``, section exponent 1.6-1.9), equal exponents (3D) / equal
    sizes (2D), generic.
    Semi-axes are log-uniform in [0.3, 1]; exponents uniform in [0.1, 1.9].  A draw closer
    than ``min_gap`` (RMS log radius, i.e. ~3 % -- three times the noise) to an earlier shape
    under the best axis-aligned or pi/4-turned alignment (:func:`shape_gap`) is redrawn, so
    the shapes are distinct as *surfaces* (a square with e2 = 0.15 and a diamond with
    e2 = 1.85 at the same proportions are one shape and may not both be drawn).  A kind that
    finds no room in 50 draws falls back to generic when ``kinds`` has it, else hands over to
    the next kind, and when every kind is full fewer than ``n`` shapes are returned (in 2D
    ``a1 == a2`` is a one-parameter family with room for only a few distinct shapes).
    """
    out: list[tuple[np.ndarray, np.ndarray, str]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        kind = kinds[len(out) % len(kinds)]
        if "generic" in kinds:
            if tries > 50:  # that family is full (2D: a1 == a2 is one-parameter)
                kind = "generic"
        elif tries > 50 * len(kinds):  # every family is full: fewer shapes
            break
        else:  # a full family hands over to the next
            kind = kinds[(len(out) + tries // 50) % len(kinds)]
        a = np.exp(rng.uniform(np.log(0.3), 0.0, dim))
        e = rng.uniform(0.1, 1.9, 2 if dim == 3 else 1)
        if kind in ("square", "diamond"):  # 2D: near-equal, the exact family is tiny
            a[1] = a[0] if dim == 3 else a[0] * rng.uniform(0.85, 1.0)
            e[-1] = rng.uniform(0.1, 0.3) if kind == "square" else rng.uniform(1.6, 1.9)
        elif kind == "equal":
            if dim == 3:
                e[1] = e[0]
            else:
                a[1] = a[0]
        if all(shape_gap((a, e), (b, f)) >= min_gap for b, f, _ in out):
            out.append((a, e, kind))
            tries = 0
    return out


def synthetic_clouds(dim: int, n_shapes: int, n_poses: int, seed: int, noise: float = 0.01,
                     kinds: Sequence[str] = GENERIC_MIX
                     ) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
    """Clouds of random shapes in random poses: (clouds, shape index per cloud, kinds)."""
    rng = np.random.default_rng(seed)
    shapes = random_shapes(dim, n_shapes, rng, kinds=kinds)
    model = "superquadric" if dim == 3 else "superellipse"
    clouds, ids = [], []
    for s, (a, e, _) in enumerate(shapes):
        for _ in range(n_poses):
            scale = 10.0 ** rng.uniform(-1.0, 1.0)
            n = int(rng.integers(500, 3001))
            pts, _truth = generate_with_truth(model, size=a * scale, eps=e, n=n, noise=noise,
                                              pose="random", seed=int(rng.integers(2**31)))
            pts = pts @ random_rotation(rng, dim).T + rng.normal(0.0, 10.0 * scale, dim)
            clouds.append(pts[rng.permutation(len(pts))])
            ids.append(s)
    return clouds, np.array(ids), [k for _, _, k in shapes]


# ---------------------------------------------------------------------------- fitting
def _fit_one(args: tuple[np.ndarray, int, str]) -> Any:
    pts, seed, model = args
    try:
        res = shapelib.fit(pts, model=model, seed=seed)
    except Exception as exc:  # noqa: BLE001 - a crashing fit is recorded and reported
        return f"{type(exc).__name__}: {exc}"
    return attach_residuals(res, pts)


#: Directory of pickled fit lists (``--cache``); None: no cache.
CACHE: Path | None = None


def _ok(results: Sequence[Any]) -> np.ndarray:
    """Indices of the results that are fits (not crash messages)."""
    return np.array([i for i, r in enumerate(results) if not isinstance(r, str)], dtype=int)


def _crashes(results: Sequence[Any]) -> list[str]:
    return [r for r in results if isinstance(r, str)]


def fit_all(clouds: Sequence[np.ndarray], jobs: int, model: str = "superquadric",
            use_cache: bool = True) -> list[Any]:
    """Fit every cloud (seed 0), in ``jobs`` processes; results carry their residual profile.

    A fit that raises is returned as its error message; the sections leave it out of the
    scores and report how many crashed.  With ``--cache DIR`` the list is pickled under a
    hash of the clouds and the model, and reused (the signature code reruns on it; delete
    the directory after changing the fitter).
    """
    import hashlib
    import pickle

    work = [(np.asarray(c, float), 0, model) for c in clouds]
    path = None
    if CACHE is not None and use_cache:
        h = hashlib.sha256(model.encode())
        for w in work:
            h.update(np.ascontiguousarray(w[0]).tobytes())
        path = CACHE / f"fits-{h.hexdigest()[:20]}.pkl"
        if path.exists():
            return [r if isinstance(r, str) else attach_residuals(r, w[0])
                    for r, w in zip(pickle.loads(path.read_bytes()), work, strict=True)]
    if jobs <= 1:
        out = [_fit_one(w) for w in work]
    else:
        with ProcessPoolExecutor(jobs) as ex:
            out = list(ex.map(_fit_one, work, chunksize=4))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(out))
    return out


# ---------------------------------------------------------------------------- retrieval scores
def pairwise(x: np.ndarray, metric: str = "l2") -> np.ndarray:
    """Pairwise distances (n, n) between rows of ``x`` (float64), L2 or L1."""
    x = np.asarray(x, float)
    if metric == "l1":
        return np.abs(x[:, None, :] - x[None, :, :]).sum(-1)
    sq = np.sum(x * x, axis=1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * x @ x.T
    return np.sqrt(np.maximum(d2, 0.0))


def retrieval_scores(dist: np.ndarray, labels: Sequence[Any]) -> dict[str, float]:
    """Leave-one-out nearest neighbour, first tier and second tier (PSB conventions).

    For a query of class C (|C| > 1): NN is 1 when its nearest other item is in C; first tier
    is the fraction of C's other |C| - 1 members among the |C| - 1 nearest; second tier the
    same among the 2(|C| - 1) nearest.  Averaged over queries; singleton classes are skipped.
    """
    lab = np.asarray(labels)
    n = len(lab)
    d = np.array(dist, float, copy=True)
    np.fill_diagonal(d, np.inf)
    nn, ft, st = [], [], []
    for i in range(n):
        same = lab == lab[i]
        k = int(same.sum()) - 1
        if k < 1:
            continue
        order = np.argsort(d[i], kind="stable")[: n - 1]
        hit = same[order]
        nn.append(float(hit[0]))
        ft.append(float(hit[:k].sum()) / k)
        st.append(float(hit[: 2 * k].sum()) / k)
    return {"nn": float(np.mean(nn)), "ft": float(np.mean(ft)), "st": float(np.mean(st)),
            "n_queries": len(nn)}


# ---------------------------------------------------------------------------- baselines
def d2_descriptor(points: np.ndarray, bins: int = 64, n_pairs: int = 200_000, seed: int = 0,
                  max_ratio: float = 3.0) -> np.ndarray:
    """D2 shape distribution (Osada et al. 2002): histogram of random pairwise distances.

    Distances are divided by their mean (scale invariance) and binned over
    ``[0, max_ratio]``; the histogram sums to 1 (compare with L1).
    """
    rng = np.random.default_rng(seed)
    x = np.asarray(points, float)
    i = rng.integers(0, len(x), n_pairs)
    j = rng.integers(0, len(x), n_pairs)
    keep = i != j
    d = np.linalg.norm(x[i[keep]] - x[j[keep]], axis=1)
    h, _ = np.histogram(d / d.mean(), bins=bins, range=(0.0, max_ratio))
    return h / h.sum()


def efd_descriptor(outline: np.ndarray, order: int = 10) -> np.ndarray:
    """Normalised elliptic Fourier descriptors (pyefd), flattened, first 3 constants dropped."""
    import pyefd

    c = pyefd.elliptic_fourier_descriptors(np.asarray(outline, float), order=order,
                                           normalize=True)
    return c.ravel()[3:]


# ---------------------------------------------------------------------------- sections
def _spaces_for(dim: int) -> list[str]:
    """The plain-fit spaces of ``dim`` (not the extended ones, nor the multi-part ones,
    which describe decompositions: ``bench_parts_signature.py``)."""
    return [n for n, s in signature_spaces().items()
            if s["spatial_dim"] == dim and s["model"] not in ("extended", "parts")]


def _extended_spaces(dim: int) -> list[str]:
    return [n for n, s in signature_spaces().items()
            if s["spatial_dim"] == dim and s["model"] == "extended"]


def levels_table(results: Sequence[Any], labels: Sequence[Any], dim: int
                 ) -> dict[str, dict[str, float]]:
    """Scores of every plain space of ``dim`` at its full length and at its coarse level."""
    out: dict[str, dict[str, float]] = {}
    for name in _spaces_for(dim):
        spec = signature_spaces()[name]
        sig = np.stack([signature(r, space=name) for r in results])
        out[name] = retrieval_scores(pairwise(sig), labels)
        k = spec["levels"]["coarse"]
        out[name + " [coarse]"] = retrieval_scores(pairwise(sig[:, :k]), labels)
    return out


def _gap_to(res: Any, shape: tuple[np.ndarray, np.ndarray, str]) -> float:
    """:func:`shape_gap` between a fit's surface and a true shape."""
    return shape_gap((res.params.size, res.params.eps), (shape[0], shape[1]))


def bench_invariance(dim: int, n_shapes: int, n_poses: int, jobs: int, seed: int,
                     kinds: Sequence[str] = GENERIC_MIX) -> dict[str, Any]:
    rng_shapes = np.random.default_rng(seed)  # the draw synthetic_clouds makes first
    shapes = random_shapes(dim, n_shapes, rng_shapes, kinds=kinds)
    clouds, ids, kinds = synthetic_clouds(dim, n_shapes, n_poses, seed, kinds=kinds)
    t0 = time.perf_counter()
    results = fit_all(clouds, jobs)
    t_fit = time.perf_counter() - t0
    good = _ok(results)
    crashes = _crashes(results)
    results = [results[i] for i in good]
    ids = ids[good]
    # how far each fit's surface is from its truth (shape_gap: pi/4 turns and axis swaps
    # allowed); distinct shapes are >= 0.03 apart
    fit_gap = np.array([_gap_to(r, shapes[s]) for r, s in zip(results, ids, strict=True)])
    name = space_for(results[0])
    per_space = {}
    for sp in _spaces_for(dim):
        ds = pairwise(np.stack([signature(r, space=sp) for r in results]))
        np.fill_diagonal(ds, np.inf)
        per_space[sp] = float((ids[np.argmin(ds, axis=1)] == ids).mean())
    sig = np.stack([signature(r) for r in results])
    d = pairwise(sig)
    np.fill_diagonal(d, np.inf)
    nn = np.argmin(d, axis=1)
    ok = ids[nn] == ids
    kind_of = np.array([kinds[i] for i in ids])
    by_kind = {k: float(ok[kind_of == k].mean()) for k in sorted(set(kind_of.tolist()))}
    rel_rms = np.array([r.metrics["rms_radial"] / float(np.max(r.params.size)) for r in results])
    fails = [{"cloud": int(i), "shape": int(ids[i]), "kind": kinds[ids[i]],
              "matched": int(ids[nn[i]]), "kind_matched": kinds[ids[nn[i]]],
              "fit_rms_rel": float(rel_rms[i]), "fit_gap": float(fit_gap[i]),
              "fit_gap_to_matched": _gap_to(results[i], shapes[ids[nn[i]]]),
              "matched_fit_gap": float(fit_gap[nn[i]])}
             for i in np.flatnonzero(~ok)]
    bad_fit = rel_rms > 1.5 * 0.01  # residual well above the 1 % noise: a wrong basin
    for f in fails:  # the fit's fault: a wrong basin, or a surface nearer the other truth
        wrong = bad_fit[f["cloud"]] or bad_fit[nn[f["cloud"]]]
        nearer = f["fit_gap_to_matched"] <= f["fit_gap"]
        f["cause"] = "fit" if wrong or nearer else "signature"
    intra = [float(d[i, j]) for i in range(len(ids)) for j in range(len(ids))
             if i < j and ids[i] == ids[j]]
    inter = d[ids[:, None] != ids[None, :]]
    return {"space": name, "dim": dim, "n_clouds": len(ids), "loo_nn": float(ok.mean()),
            "loo_nn_per_space": per_space, "loo_nn_by_kind": by_kind,
            "n_shapes": len(kinds),
            "fit_crashes": crashes,
            "failures": fails, "fit_s_total": t_fit,
            "n_bad_fits": int(bad_fit.sum()),
            "n_far_fits": int((fit_gap > 0.03).sum()),
            "misses_due_to_fit": sum(f["cause"] == "fit" for f in fails),
            "misses_due_to_signature": sum(f["cause"] == "signature" for f in fails),
            "loo_nn_good_fits": float(ok[~bad_fit].mean()) if (~bad_fit).any() else None,
            "intra_median": float(np.median(intra)), "intra_max": float(np.max(intra)),
            "inter_p01": float(np.percentile(inter, 1)), "inter_min": float(inter.min())}


def bench_determinism(jobs: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for dim, model in ((3, "superquadric"), (2, "superellipse")):
        size = (1.0, 0.6, 0.4) if dim == 3 else (1.0, 0.5)
        eps = (0.4, 1.3) if dim == 3 else (0.5,)
        pts, _ = generate_with_truth(model, size=size, eps=eps, n=1500, noise=0.01, seed=7)
        a, b = fit_all([pts, pts], jobs=1, use_cache=False)  # two real fits, never cached
        out[f"{dim}d_identical"] = bool(np.array_equal(signature(a).view(np.uint32),
                                                       signature(b).view(np.uint32)))
    return out


def bench_psb(jobs: int, quick: bool, extended: str = "quick") -> dict[str, Any]:
    path = DATA / "psb-train.npz"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    data = np.load(path)
    pts, labels = data["points"], data["labels"]
    idx = np.arange(len(labels))
    if quick:
        idx = _quick_subset(labels)
    t0 = time.perf_counter()
    results = fit_all([pts[i].astype(float) for i in idx], jobs)
    t_fit = time.perf_counter() - t0
    good = _ok(results)
    crashes = _crashes(results)
    results = [results[i] for i in good]
    idx = idx[good]
    lab = labels[idx]
    table = levels_table(results, lab, 3)
    d2 = np.stack([d2_descriptor(pts[i].astype(float), seed=0) for i in idx])
    table["D2 (64 bins, L1)"] = retrieval_scores(pairwise(d2, "l1"), lab)
    table["D2 (64 bins, L2)"] = retrieval_scores(pairwise(d2, "l2"), lab)
    out: dict[str, Any] = {"n": len(idx), "n_classes": len(set(lab.tolist())),
                           "fit_s_total": t_fit, "fit_crashes": crashes, "scores": table,
                           "ablation": ablation(results, lab)}
    if extended != "none":
        out["extended"] = psb_extended(pts, labels, idx if extended == "full" else
                                       _quick_subset(labels), jobs)
    return out


def _quick_subset(labels: np.ndarray) -> np.ndarray:
    """Classes with >= 6 members, the first 4 of each: a fixed, balanced subset (244)."""
    keep: list[int] = []
    for c in sorted(set(labels.tolist())):
        m = np.flatnonzero(labels == c)
        if len(m) >= 6:
            keep.extend(m[:4].tolist())
    return np.array(keep)


def ablation(results: Sequence[Any], lab: np.ndarray) -> dict[str, dict[str, float]]:
    """Per-block ablation of the 3D plain spaces: each block alone and every block but it."""
    out: dict[str, dict[str, float]] = {}
    v1 = np.stack([signature(r, space="superquadric-3d-v1") for r in results])
    blocks = {"coarse": range(0, 7), "lr quantiles": range(7, 11),
              "region fractions": range(11, 18), "region mean lr": range(18, 25),
              "region rms lr": range(25, 32)}
    for b, rng in blocks.items():
        only = list(rng)
        rest = [i for i in range(v1.shape[1]) if i not in rng]
        out[f"v1 {b} only"] = retrieval_scores(pairwise(v1[:, only]), lab)
        out[f"v1 without {b}"] = retrieval_scores(pairwise(v1[:, rest]), lab)
    v2 = np.stack([signature(r, space="superquadric-3d-v2") for r in results])
    out["v2 data level only"] = retrieval_scores(pairwise(v2[:, 7:]), lab)
    return out


def psb_extended(pts: np.ndarray, labels: np.ndarray, idx: np.ndarray, jobs: int
                 ) -> dict[str, Any]:
    """Extended fits (``model="extended"``) of the models ``idx``: every 3D space on them."""
    t0 = time.perf_counter()
    results = fit_all([pts[i].astype(float) for i in idx], jobs, model="extended")
    good = _ok(results)
    res = [results[i] for i in good]
    lab = labels[idx[good]]
    table: dict[str, dict[str, float]] = {}
    for name in _spaces_for(3) + _extended_spaces(3):
        sig = np.stack([signature(r, space=name) for r in res])
        table[name + " (extended fit)"] = retrieval_scores(pairwise(sig), lab)
    plain = fit_all([pts[i].astype(float) for i in idx[good]], jobs)
    okp = _ok(plain)
    for name in _spaces_for(3):
        sig = np.stack([signature(plain[i], space=name) for i in okp])
        table[name + " (plain fit, same models)"] = retrieval_scores(pairwise(sig), lab[okp])
    d2 = np.stack([d2_descriptor(pts[i].astype(float), seed=0) for i in idx[good]])
    table["D2 (64 bins, L1), same models"] = retrieval_scores(pairwise(d2, "l1"), lab)
    return {"n": len(res), "n_classes": len(set(lab.tolist())), "fit_s_total":
            time.perf_counter() - t0, "fit_crashes": _crashes(results), "scores": table}


def bench_stability(jobs: int, quick: bool, extended: str = "quick",
                    seed: int = 2026) -> dict[str, Any]:
    from bench_real import make_halves, rank_figures

    path = DATA / "psb-train.npz"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    pts = np.load(path)["points"]
    idx = _quick_subset(np.load(path)["labels"]) if quick else np.arange(len(pts))
    clouds: list[np.ndarray] = []
    for i in idx:
        clouds.extend(make_halves(pts[i].astype(float), seed, int(i)))
    models = ["superquadric"] + ([] if extended == "none" else ["extended"])
    out: dict[str, Any] = {"n_models": len(idx), "seed": seed, "target_top1pct": 0.95,
                           "spaces": {}}
    for model in models:
        results = fit_all(clouds, jobs, model=model)
        names = _extended_spaces(3) if model == "extended" else _spaces_for(3)
        for name in names:
            nan = np.full(signature_spaces()[name]["dim"], np.nan)
            sig = np.stack([nan if isinstance(r, str) else signature(r, space=name)
                            for r in results])
            fig = rank_figures(sig[0::2], sig[1::2])
            fig["met"] = bool(fig["top1pct_fraction"] >= 0.95)
            out["spaces"][name] = fig
        out[f"{model}_fit_crashes"] = _crashes(results)
    return out


def bench_molars(jobs: int) -> dict[str, Any]:
    path = DATA / "specimens" / "primate-molars" / "points.npz"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    data = np.load(path)
    clouds = [p.astype(float) for p in data["points"]]
    labels = np.asarray(data["labels"])
    table: dict[str, dict[str, float]] = {}
    crashes: dict[str, list[str]] = {}
    for model in ("superquadric", "extended"):
        results = fit_all(clouds, jobs, model=model)
        good = _ok(results)
        crashes[model] = _crashes(results)
        res = [results[i] for i in good]
        names = _extended_spaces(3) if model == "extended" else _spaces_for(3)
        for name in names:
            sig = np.stack([signature(r, space=name) for r in res])
            table[name] = retrieval_scores(pairwise(sig), labels[good])
            if name in ("superquadric-3d-v1", "combined-3d-v2"):  # fitted parameters alone
                k = signature_spaces()[name]["levels"]["coarse"]
                table[name + " [coarse]"] = retrieval_scores(pairwise(sig[:, :k]),
                                                            labels[good])
    d2 = np.stack([d2_descriptor(c, seed=0) for c in clouds])
    table["D2 (64 bins, L1)"] = retrieval_scores(pairwise(d2, "l1"), labels)
    return {"n": len(labels), "n_classes": len(set(labels.tolist())), "fit_crashes": crashes,
            "scores": table}


def _extended_2d_spaces() -> list[str]:
    return [n for n, s in signature_spaces().items()
            if s["spatial_dim"] == 2 and s["model"] == "extended"]


#: 2D spaces computed from the fitted parameters only (no data points), and their levels.
PARAMETER_ONLY_2D = ("extended-2d-v2", "superellipse-2d-v1 [coarse]")


def bench_outlines(jobs: int, quick: bool) -> dict[str, Any]:
    """Retrieval on every Momocs file (plain spaces on plain fits, extended spaces on extended
    fits, EFD of the data), the parameter-only spaces' first-tier wins against EFD, and the
    2D stability figures (:func:`outline_stability`)."""
    if not (DATA / "outlines").exists():
        return {"skipped": f"{DATA / 'outlines'} not found"}
    out: dict[str, Any] = {}
    sets = load_outlines(quick)
    for stem, outl_all, lab_all in sets:
        plain_all = fit_all(outl_all, jobs)
        ext_all = fit_all(outl_all, jobs, model="extended")
        good = np.array([i for i in range(len(outl_all)) if not isinstance(plain_all[i], str)
                         and not isinstance(ext_all[i], str)], dtype=int)
        results = [plain_all[i] for i in good]
        ext = [ext_all[i] for i in good]
        outl = [outl_all[i] for i in good]
        lab = [lab_all[i] for i in good]
        table = levels_table(results, lab, 2)
        for name in _extended_2d_spaces():
            sig = np.stack([signature(r, space=name) for r in ext])
            table[name] = retrieval_scores(pairwise(sig), lab)
        efd = np.stack([efd_descriptor(o) for o in outl])
        table["EFD (10 harmonics)"] = retrieval_scores(pairwise(efd), lab)
        out[stem] = {"n": len(lab), "n_classes": len(set(lab)),
                     "fit_crashes": _crashes(plain_all) + _crashes(ext_all), "scores": table}
    out["summary"] = _outline_summary(dict(out))
    out["stability_2d"] = outline_stability(sets, jobs)
    return out


def _outline_summary(files: dict[str, Any]) -> dict[str, Any]:
    """First tier of each parameter-only 2D space against EFD per file, and files won."""
    out: dict[str, Any] = {}
    for name in PARAMETER_ONLY_2D:
        ft = {k: v["scores"][name]["ft"] for k, v in files.items() if name in v["scores"]}
        efd = {k: files[k]["scores"]["EFD (10 harmonics)"]["ft"] for k in ft}
        won = sorted(k for k in ft if ft[k] > efd[k])
        out[name] = {"ft": ft, "efd_ft": efd, "files_won": won, "n_won": len(won),
                     "n_files": len(ft), "target_met": len(won) >= 5}
    return out


def outline_stability(sets: Sequence[tuple[str, list[np.ndarray], list[Any]]], jobs: int
                      ) -> dict[str, Any]:
    """Two resampled copies (:func:`resample_outline`) of every STABILITY_STEP-th outline of
    each file, each fitted with ``model="extended"``: for every 2D space, the other copy's
    rank among all copies (``bench_real.rank_figures``) and per level the within/between
    ratio (mean over components of the pair-difference variance / 2, divided by the
    variance over every outline's fit; pooled over the files)."""
    from bench_real import rank_figures

    sig_a: dict[str, list[np.ndarray]] = {}
    sig_b: dict[str, list[np.ndarray]] = {}
    ref: dict[str, list[np.ndarray]] = {}
    crashes: list[str] = []
    names = [n for n, s in signature_spaces().items()
             if s["spatial_dim"] == 2 and s["model"] != "parts"]
    n_pairs = 0
    for _stem, outl, _lab in sets:
        full = [r for r in fit_all(outl, jobs, model="extended") if not isinstance(r, str)]
        _, clouds = resampling_pairs(outl, STABILITY_SEED, STABILITY_STEP, STABILITY_OFFSET)
        res = fit_all(clouds, jobs, model="extended")
        crashes += _crashes(res)
        ok = [k for k in range(0, len(res), 2)
              if not isinstance(res[k], str) and not isinstance(res[k + 1], str)]
        n_pairs += len(ok)
        for name in names:
            sig_a.setdefault(name, []).append(np.stack([signature(res[k], name) for k in ok]))
            sig_b.setdefault(name, []).append(np.stack([signature(res[k + 1], name)
                                                        for k in ok]))
            ref.setdefault(name, []).append(np.stack([signature(r, name) for r in full]))
    out: dict[str, Any] = {"n_pairs": n_pairs, "seed": STABILITY_SEED, "step": STABILITY_STEP,
                           "offset": STABILITY_OFFSET, "fit_crashes": crashes, "spaces": {}}
    for name in names:
        a, b, x = (np.concatenate(v[name]) for v in (sig_a, sig_b, ref))
        fig = rank_figures(a, b)
        within = np.mean((a - b) ** 2, axis=0) / 2
        between = np.var(x, axis=0)
        lv: dict[str, float] = {}
        start = 0
        for level, end in signature_spaces()[name]["levels"].items():
            sl = slice(start, end)
            keep = between[sl] > 0
            lv[level] = float(np.mean(within[sl][keep] / between[sl][keep])) if keep.any() \
                else float("nan")
            start = end
        fig["within_between"] = lv
        out["spaces"][name] = fig
    return out


# ---------------------------------------------------------------------------- outlines
#: Outline pairs for the 2D stability figures: every STABILITY_STEP-th outline of each file,
#: from STABILITY_OFFSET (tests/bench/calibrate_outline.py uses offset 0 and another seed, so
#: the stability figures are measured on outlines the calibration never saw).
STABILITY_STEP, STABILITY_OFFSET, STABILITY_SEED = 4, 2, 2026


def load_outlines(quick: bool = False) -> list[tuple[str, list[np.ndarray], list[Any]]]:
    """(file stem, outlines (n_i, 2), labels) of every Momocs file, sorted by name."""
    files = sorted((DATA / "outlines").glob("*.jsonl"))
    if quick:
        files = [f for f in files if f.stem in ("bot", "hearts", "apodemus")]
    out = []
    for f in files:
        rows = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
        out.append((f.stem, [np.asarray(r["points"], float) for r in rows],
                    [r["label"] for r in rows]))
    return out


def resample_outline(outline: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One resampled, posed, noisy copy of a closed outline (n, 2) -> (n, 2).

    As many points as the outline, equally spaced in arc length from a random phase along
    its polygon, 1 % Gaussian noise (of the RMS distance to the centroid), a random rotation,
    scale 0.1-10 and shift, and a random cyclic start.
    """
    from shapelib.rotation import rot2d

    x = np.asarray(outline, float)
    closed = np.vstack([x, x[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    n = len(x)
    t = (np.arange(n) + rng.uniform()) * s[-1] / n
    pts = np.stack([np.interp(t, s, closed[:, k]) for k in range(2)], axis=1)
    c = pts.mean(axis=0)
    rms = float(np.sqrt(np.mean(np.sum((pts - c) ** 2, axis=1))))
    pts = pts + rng.normal(0.0, 0.01 * rms, pts.shape)
    scale = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
    pts = scale * (pts - c) @ rot2d(rng.uniform(-np.pi, np.pi)).T + rng.normal(
        0.0, 10.0 * scale * rms, 2)
    return np.roll(pts, int(rng.integers(n)), axis=0)


def resampling_pairs(outlines: Sequence[np.ndarray], seed: int, step: int, offset: int
                     ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Indices ``offset::step`` and two resampled copies of each (a0, b0, a1, b1, ...)."""
    idx = np.arange(offset, len(outlines), step)
    clouds: list[np.ndarray] = []
    for i in idx:
        rng = np.random.default_rng([seed, int(i)])
        clouds.extend([resample_outline(outlines[i], rng), resample_outline(outlines[i], rng)])
    return idx, clouds


# ---------------------------------------------------------------------------- report
def _print_scores(title: str, scores: dict[str, dict[str, float]]) -> None:
    print(f"\n{title}")
    print(f"  {'descriptor':48s} {'dim':>4s} {'NN':>6s} {'FT':>6s} {'ST':>6s}")
    spaces = signature_spaces()
    for name, s in scores.items():
        base = name.split(" [")[0].split(" (")[0]
        if base in spaces:
            dim = spaces[base]["levels"]["coarse"] if "[coarse]" in name else spaces[base]["dim"]
        elif name.startswith("D2"):
            dim = 64
        else:
            dim = 37
        print(f"  {name:48s} {dim:4d} {s['nn']:6.3f} {s['ft']:6.3f} {s['st']:6.3f}")


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sets (a few minutes)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the fits")
    ap.add_argument("--seed", type=int, default=2024, help="seed of the synthetic shapes")
    ap.add_argument("--only", default="", help="comma list of sections to run")
    ap.add_argument("--extended", choices=("none", "quick", "full"), default="quick",
                    help="extended fits of PSB: none, the 244-model subset, or every model")
    ap.add_argument("--cache", default="", help="directory for pickled fits (reused)")
    args = ap.parse_args(argv)
    global CACHE
    CACHE = Path(args.cache) if args.cache else None
    only = set(filter(None, args.only.split(",")))
    t0 = time.perf_counter()
    report: dict[str, Any] = {
        "quick": bool(args.quick), "seed": args.seed, "python": platform.python_version(),
        "shapelib": shapelib.__version__, "spaces": signature_spaces(),
    }
    sections: dict[str, Callable[[], Any]] = {
        "invariance": lambda: {
            f"{d}d": bench_invariance(d, 20 if args.quick else 40, 5, args.jobs, args.seed + d)
            for d in (3, 2)},
        # held-out ambiguous shapes only (issue 12): another seed, every kind ambiguous
        "ambiguous": lambda: {
            f"{d}d": bench_invariance(d, 10 if args.quick else 40, 5 if d == 3 else 20,
                                      args.jobs, args.seed + 100 + d, kinds=AMBIGUOUS)
            for d in (3, 2)},
        "determinism": lambda: bench_determinism(args.jobs),
        "psb": lambda: bench_psb(args.jobs, args.quick, args.extended),
        "stability": lambda: bench_stability(args.jobs, args.quick, args.extended),
        "molars": lambda: bench_molars(args.jobs),
        "outlines": lambda: bench_outlines(args.jobs, args.quick),
    }
    for name, fn in sections.items():
        if only and name not in only:
            continue
        ts = time.perf_counter()
        report[name] = fn()
        report[name + "_s"] = time.perf_counter() - ts
        print(f"[{name}: {report[name + '_s']:.1f} s]", flush=True)
    report["total_s"] = time.perf_counter() - t0
    _report(report)
    if only and RESULTS.exists():  # sections not run this time: keep the last run's, marked
        old = json.loads(RESULTS.read_text())
        for name in sections:
            if name not in report and name in old:
                report[name] = old[name]
                report[name + "_s"] = old.get(name + "_s")
                report.setdefault("carried_over", []).append(name)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(report, indent=2, default=float))
    print(f"\nwrote {RESULTS.relative_to(REPO)} ({report['total_s']:.0f} s)")
    return report


def _report(rep: dict[str, Any]) -> None:
    for sec, title in (("invariance", "Invariance"), ("ambiguous", "Ambiguous shapes")):
        if sec not in rep:
            continue
        print(f"\n{title} (LOO nearest neighbour finds the same shape; target >= 0.99)")
        for k, v in rep[sec].items():
            print(f"  {k}: per space {v['loo_nn_per_space']}")
            print(f"  {k}: {v['n_shapes']} shapes; per kind of query {v['loo_nn_by_kind']}")
            print(f"  {k}: {v['space']:22s} LOO-NN {v['loo_nn']:.3f} over {v['n_clouds']} "
                  f"clouds; intra median {v['intra_median']:.3f} max {v['intra_max']:.3f}; "
                  f"inter 1% {v['inter_p01']:.3f} min {v['inter_min']:.3f}; "
                  f"{len(v['failures'])} failures")
            if v["fit_crashes"]:
                print(f"      {len(v['fit_crashes'])} fits raised (left out): "
                      f"{v['fit_crashes'][0]}")
            print(f"      {v['n_bad_fits']} fits with RMS residual > 1.5 % of the size "
                  f"(wrong basin); LOO-NN over the other clouds {v['loo_nn_good_fits']:.3f}")
            print(f"      {v['n_far_fits']} fits farther than 0.03 from their truth; misses "
                  f"due to the fit {v['misses_due_to_fit']}, to the signature "
                  f"{v['misses_due_to_signature']}")
            for f in v["failures"]:
                print(f"      cloud {f['cloud']} shape {f['shape']} ({f['kind']}) -> shape "
                      f"{f['matched']} ({f['kind_matched']}); fit RMS "
                      f"{100 * f['fit_rms_rel']:.1f} % of size, gap to its truth "
                      f"{f['fit_gap']:.3f}, to the matched truth {f['fit_gap_to_matched']:.3f} "
                      f"(matched fit to its truth {f['matched_fit_gap']:.3f}): {f['cause']}")
    if "determinism" in rep:
        print(f"\nDeterminism (bit-identical signature for same cloud + seed): "
              f"{rep['determinism']}")
    if "psb" in rep:
        p = rep["psb"]
        if "skipped" in p:
            print(f"\nPSB: skipped ({p['skipped']})")
        else:
            _print_scores(f"PSB train ({p['n']} models, {p['n_classes']} classes)", p["scores"])
            if p["fit_crashes"]:
                print(f"  {len(p['fit_crashes'])} fits raised and are left out "
                      f"(D2 too): {p['fit_crashes'][0]}")
            print("\n  ablation (NN / FT / ST)")
            for k, v in p["ablation"].items():
                print(f"  {k:34s}      {v['nn']:6.3f} {v['ft']:6.3f} {v['st']:6.3f}")
            if "extended" in p:
                e = p["extended"]
                _print_scores(f"PSB, extended fits ({e['n']} models, {e['n_classes']} "
                              f"classes, {e['fit_s_total']:.0f} s)", e["scores"])
    if "stability" in rep:
        st = rep["stability"]
        if "skipped" in st:
            print(f"\nStability: skipped ({st['skipped']})")
        else:
            print(f"\nStability, two halves ({st['n_models']} PSB models; other half in the "
                  "top 1 %, target >= 0.95)")
            for name, f in st["spaces"].items():
                print(f"  {name:34s} top1% {f['top1pct_fraction']:.3f} rank1 "
                      f"{f['rank1_fraction']:.3f} median rank {f['median_rank']:.0f} worst "
                      f"{f['worst_rank']}  {'met' if f['met'] else 'NOT met'}")
    if "molars" in rep:
        m = rep["molars"]
        if "skipped" in m:
            print(f"\nMolars: skipped ({m['skipped']})")
        else:
            _print_scores(f"Primate molars ({m['n']} specimens, {m['n_classes']} genera)",
                          m["scores"])
            for model, c in m["fit_crashes"].items():
                if c:
                    print(f"  {len(c)} {model} fits raised and are left out: {c[0]}")
    if "outlines" in rep:
        o = rep["outlines"]
        if "skipped" in o:
            print(f"\nOutlines: skipped ({o['skipped']})")
        else:
            for k, v in o.items():
                if isinstance(v, dict) and "scores" in v:
                    _print_scores(f"Outlines {k} ({v['n']}, {v['n_classes']} classes)",
                                  v["scores"])
            for name, sm in o.get("summary", {}).items():
                print(f"\n  {name}: first tier above EFD in {sm['n_won']} of {sm['n_files']} "
                      f"files (target 5): {', '.join(sm['files_won']) or 'none'}")
                for k, ft in sm["ft"].items():
                    print(f"    {k:9s} {ft:.3f} vs EFD {sm['efd_ft'][k]:.3f}")
            st2 = o.get("stability_2d")
            if st2:
                print(f"\n  2D stability ({st2['n_pairs']} resampled pairs, extended fits): "
                      "other copy in the top 1 %, rank 1, within/between per level")
                for name, f in st2["spaces"].items():
                    lv = ", ".join(f"{k} {v:.3f}" for k, v in f["within_between"].items())
                    print(f"    {name:22s} top1% {f['top1pct_fraction']:.3f} rank1 "
                          f"{f['rank1_fraction']:.3f}  {lv}")


if __name__ == "__main__":
    main()
