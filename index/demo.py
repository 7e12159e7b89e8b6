"""A labelled synthetic library: six shape classes in random poses and scales.

Used by ``shapelib demo``, the benchmark and the retrieval tests.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .records import load_core

if TYPE_CHECKING:
    from .store import ShapeDB

#: Class name -> (relative semi-axes a1, a2, a3; exponents eps1, eps2).
SHAPE_CLASSES: dict[str, tuple[tuple[float, float, float], tuple[float, float]]] = {
    "sphere": ((1.0, 1.0, 1.0), (1.0, 1.0)),
    "cube": ((1.0, 1.0, 1.0), (0.2, 0.2)),
    "cylinder": ((0.6, 0.6, 1.6), (0.2, 1.0)),
    "diamond": ((1.0, 1.0, 1.0), (1.8, 1.8)),
    "ellipsoid": ((0.6, 1.0, 1.8), (1.0, 1.0)),
    "pillow": ((1.4, 1.4, 0.5), (1.0, 0.3)),
}


def specimen_points(cls: str, rng: np.random.Generator, *, n: int, core: Any) -> tuple[
        np.ndarray, dict[str, Any]]:
    """Points (n, 3) of one random member of ``cls`` and its generating parameters."""
    size, eps = SHAPE_CLASSES[cls]
    scale = float(rng.uniform(0.5, 2.0))
    jitter = rng.uniform(0.93, 1.07, size=3)
    sz = tuple(float(v) for v in np.asarray(size) * jitter * scale)
    ep = tuple(float(np.clip(e + rng.uniform(-0.05, 0.05), 0.1, 1.9)) for e in eps)
    gen_seed = int(rng.integers(2**31))
    pts = core.generate(model="superquadric", size=sz, eps=ep, n=n, noise=0.0, outliers=0.0,
                        pose="random", seed=gen_seed)
    return np.asarray(pts, float), {"size": list(sz), "eps": list(ep), "scale": scale,
                                    "generate_seed": gen_seed}


def build_library(db: ShapeDB, *, n_per_class: int = 6, seed: int = 0, n_points: int = 2000,
                  k: int = 5) -> dict[str, Any]:
    """Generate, ingest, query and rerun a labelled library of the six classes.

    Parameters
    ----------
    db : ShapeDB
    n_per_class : int
        Specimens per class (names ``<class>-<i>``, label = class).
    seed : int
        Seed of the whole library (shapes, poses, fits).
    n_points : int
        Points per specimen.
    k : int
        Neighbours for precision@k.

    Returns
    -------
    dict
        ``{"specimens", "classes", "fit_ids", "space", "stored", "exists", "query",
        "rerun", "precision_at_k", "k", "per_class"}``.
    """
    core = load_core(db.core)
    rng = np.random.default_rng(seed)
    fit_ids: list[int] = []
    label_of: dict[int, str] = {}
    counts = {"stored": 0, "exists": 0}
    for cls in SHAPE_CLASSES:
        for i in range(n_per_class):
            pts, gen = specimen_points(cls, rng, n=n_points, core=core)
            item = db.ingest_points(pts, name=f"{cls}-{i:02d}", label=cls,
                                    meta={"class": cls, "synthetic": "true"}, seed=seed,
                                    source=f"generate:{cls}", info={"generate": gen})
            counts[item["status"]] += 1
            fit_ids += item["fit_ids"]
            for f in item["fit_ids"]:
                label_of[f] = cls
    hits: dict[str, list[float]] = {c: [] for c in SHAPE_CLASSES}
    for f in fit_ids:
        res = db.query(fit_id=f, k=k)["results"]
        hits[label_of[f]].append(sum(r["label"] == label_of[f] for r in res) / k)
    first = db.query(fit_id=fit_ids[0], k=k)
    rerun = db.rerun(fit_id=fit_ids[0], progress=False)[0]
    per_class = {c: float(np.mean(v)) for c, v in hits.items() if v}
    return {
        "specimens": len(fit_ids), "classes": list(SHAPE_CLASSES), "fit_ids": fit_ids,
        "space": first["space"], **counts, "query": first, "rerun": rerun,
        "precision_at_k": float(np.mean([x for v in hits.values() for x in v])), "k": k,
        "per_class": per_class,
    }
