"""Parameter-only 3D retrieval from a single extended fit (issue 13 item 2): does it beat D2?

Run from the repository root::

    python tests/bench/bench_surface_signature.py [--cache DIR] [--skip-distance]

On the fixed, balanced 244-model subset of the PSB training split that ``bench_signature
--quick`` scores (4 models of each class with >= 6; none of them is among the calibration
models of ``calibrate_extended3d.py``), each model is fitted with ``shapelib.fit`` (plain)
and ``shapelib.fit(points, model="extended")`` (seed 0; ``--cache`` shares
``bench_signature``'s pickled fits).  Sections:

distance
    The mean two-sided surface distance of each fit to the data over the box diagonal
    (``bench_decompose.two_sided``), plain and extended, with each one-sided term apart:
    data -> model and model -> data.
scores
    Leave-one-out NN / first tier / second tier of parameter-only vectors -- the
    ``extended-3d-v1`` and ``extended-3d-v2`` spaces, the v2 surface level alone, the
    ``superquadric-3d-v2`` projection of the cloud descriptors of the fitted extended surface
    (its quadrature, :func:`shapelib.signature.surface.surface_quadrature`) and of the plain
    fit's surface, the D2 histogram
    of 8,192 samples of that surface -- next to D2 and the cloud descriptors of the data points
    (not parameter-only), all computed in the same run.
stability
    The two-halves test (``bench_real.make_halves``, seed 2026, as ``bench_signature``'s
    stability section) for ``extended-3d-v1`` and ``extended-3d-v2`` on extended fits of
    the halves: the other half in the top 1 % for >= 95 % of the models.
molars
    The 59 primate molars (4,000 points each): leave-one-out genus NN / FT / ST of both
    extended spaces on extended fits, next to D2.

Target (issue 13): a parameter-only 3D space beats D2 on PSB train in NN, FT and ST.
Writes ``tests/bench/results/surface_signature.json``; CPU seconds (``time.process_time``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_signature as bs  # noqa: E402
from _common import machine, table, write_json  # noqa: E402
from bench_decompose import cloud_normals  # noqa: E402
from bench_real import make_halves, rank_figures  # noqa: E402

from shapelib.descriptors import cloud_descriptors  # noqa: E402
from shapelib.metrics import point_to_surface  # noqa: E402
from shapelib.signature import _data_level, get_space, signature  # noqa: E402
from shapelib.signature.surface import surface_quadrature  # noqa: E402

SPACES = ("extended-3d-v1", "extended-3d-v2")


def one_sided(model: Any, x: np.ndarray, nrm: np.ndarray) -> tuple[float, float]:
    """(data -> model, model -> data) mean distances over the box diagonal (the two terms of
    ``bench_decompose.two_sided``, same samples and seeds)."""
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    d1 = point_to_surface(x, model, n_ref=20000, seed=0)
    s = model.sample_surface(2000, seed=1)
    _, j = cKDTree(x).query(s)
    d2 = np.abs(np.einsum("ij,ij->i", s - x[j], nrm[j]))
    return float(d1.mean()) / diag, float(d2.mean()) / diag


def _score(x: Any, lab: np.ndarray, metric: str = "l2") -> dict[str, float]:
    return bs.retrieval_scores(bs.pairwise(np.asarray(x), metric), lab)


def section_distance(pts: np.ndarray, idx: np.ndarray, plain: list, ext: list
                     ) -> dict[str, Any]:
    rows = []
    for i, p, e in zip(idx, plain, ext, strict=True):
        x = pts[i].astype(float)
        nrm = cloud_normals(x)
        (pa, pb), (ea, eb) = one_sided(p, x, nrm), one_sided(e, x, nrm)
        rows.append({"index": int(i), "plain": 0.5 * (pa + pb), "plain_data_to_model": pa,
                     "plain_model_to_data": pb, "extended": 0.5 * (ea + eb),
                     "extended_data_to_model": ea, "extended_model_to_data": eb})
    summ = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k != "index"}
    summ["extended_below_plain_fraction"] = float(np.mean([r["extended"] < r["plain"]
                                                           for r in rows]))
    return {"median": summ, "rows": rows}


def section_scores(pts: np.ndarray, idx: np.ndarray, lab: np.ndarray, plain: list, ext: list
                   ) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in SPACES:
        out[name] = _score([signature(r, space=name) for r in ext], lab)
    k = get_space("extended-3d-v2").levels["coarse"]
    out["extended-3d-v2 [surface level only]"] = _score(
        [signature(r, space="extended-3d-v2")[k:] for r in ext], lab)
    quad = [surface_quadrature(r.params) for r in ext]
    out["v2 projection of the fitted surface's descriptors"] = _score(
        [_data_level(cloud_descriptors(q, w)) for q, w in quad], lab)
    quad = [surface_quadrature(r.params) for r in plain]
    out["v2 projection of the plain fit's surface descriptors"] = _score(
        [_data_level(cloud_descriptors(q, w)) for q, w in quad], lab)
    out["D2 of 8,192 samples of the fitted surface (L1)"] = _score(
        [bs.d2_descriptor(r.params.replace(rotation=np.eye(3), translation=np.zeros(3))
                          .sample_surface(8192, seed=0)) for r in ext], lab, "l1")
    out["D2 of the data (64 bins, L1; not parameter-only)"] = _score(
        [bs.d2_descriptor(pts[i].astype(float), seed=0) for i in idx], lab, "l1")
    out["v2 data level (the data's descriptors; not parameter-only)"] = _score(
        [_data_level(cloud_descriptors(pts[i].astype(float))) for i in idx], lab)
    return out


def section_stability(pts: np.ndarray, idx: np.ndarray) -> dict[str, Any]:
    clouds: list[np.ndarray] = []
    for i in idx:
        clouds.extend(make_halves(pts[i].astype(float), 2026, int(i)))
    res = bs.fit_all(clouds, 1, model="extended")
    out: dict[str, Any] = {"crashes": bs._crashes(res)}
    for name in SPACES:
        nan = np.full(get_space(name).dim, np.nan)
        sig = np.stack([nan if isinstance(r, str) else signature(r, space=name) for r in res])
        fig = rank_figures(sig[0::2], sig[1::2])
        fig["met"] = bool(fig["top1pct_fraction"] >= 0.95)
        out[name] = fig
    return out


def section_molars() -> dict[str, Any]:
    path = bs.DATA / "specimens" / "primate-molars" / "points.npz"
    if not path.exists():
        return {"skipped": f"{path} not found"}
    data = np.load(path)
    clouds = [p.astype(float) for p in data["points"]]
    labels = np.asarray(data["labels"])
    res = bs.fit_all(clouds, 1, model="extended")
    good = bs._ok(res)
    out: dict[str, Any] = {"crashes": bs._crashes(res)}
    for name in SPACES:
        out[name] = _score([signature(res[i], space=name) for i in good], labels[good])
    out["D2 (64 bins, L1)"] = _score([bs.d2_descriptor(c, seed=0) for c in clouds], labels,
                                     "l1")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="", help="directory for pickled fits (reused)")
    ap.add_argument("--skip-distance", action="store_true")
    args = ap.parse_args(argv)
    bs.CACHE = Path(args.cache) if args.cache else None
    path = bs.DATA / "psb-train.npz"
    if not path.exists():
        print(f"skipped: {path} not found")
        return
    data = np.load(path)
    pts, labels = data["points"], data["labels"]
    idx = bs._quick_subset(labels)
    lab = labels[idx]
    t0 = time.process_time()
    clouds = [pts[i].astype(float) for i in idx]
    plain, ext = bs.fit_all(clouds, 1), bs.fit_all(clouds, 1, model="extended")
    if bs._crashes(plain) or bs._crashes(ext):
        raise SystemExit("a PSB fit raised: " + (bs._crashes(plain) + bs._crashes(ext))[0])
    rep: dict[str, Any] = {"machine": machine(), "n": len(idx), "cpu_s": {}}
    sections = {"scores": lambda: section_scores(pts, idx, lab, plain, ext),
                "stability": lambda: section_stability(pts, idx),
                "molars": section_molars}
    if not args.skip_distance:
        sections = {"distance": lambda: section_distance(pts, idx, plain, ext), **sections}
    for name, fn in sections.items():
        ts = time.process_time()
        rep[name] = fn()
        rep["cpu_s"][name] = time.process_time() - ts
        print(f"[{name}: {rep['cpu_s'][name]:.0f} s CPU]", flush=True)
    rep["cpu_s"]["total"] = time.process_time() - t0
    if "distance" in rep:
        print("\nTwo-sided distance over the box diagonal (median over the models)")
        print(table([{"measure": k, "median": round(v, 4)}
                     for k, v in rep["distance"]["median"].items()], ["measure", "median"]))
    rows = [{"descriptor": k, **{m: round(v[m], 3) for m in ("nn", "ft", "st")}}
            for k, v in rep["scores"].items()]
    print(f"\nPSB train, {len(idx)} models (leave-one-out)")
    print(table(rows, ["descriptor", "nn", "ft", "st"]))
    d2 = rep["scores"]["D2 of the data (64 bins, L1; not parameter-only)"]
    rep["beats_d2"] = {k: all(v[m] > d2[m] for m in ("nn", "ft", "st"))
                       for k, v in rep["scores"].items() if "not parameter-only" not in k}
    print("beats D2 in NN, FT and ST:", rep["beats_d2"])
    st = rep["stability"]
    print("\nTwo halves (seed 2026): other half in the top 1 % (target >= 0.95)")
    for name in SPACES:
        print(f"  {name:16s} {st[name]['top1pct_fraction']:.3f}  median rank "
              f"{st[name]['median_rank']:.0f}  {'met' if st[name]['met'] else 'NOT met'}")
    mol = rep["molars"]
    if "skipped" not in mol:
        print("\nPrimate molars (59, genus, leave-one-out)")
        print(table([{"descriptor": k, **{m: round(v[m], 3) for m in ("nn", "ft", "st")}}
                     for k, v in mol.items() if k != "crashes"], ["descriptor", "nn", "ft", "st"]))
    write_json("surface_signature", rep)


if __name__ == "__main__":
    main()
