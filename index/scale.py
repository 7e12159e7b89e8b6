"""Index at scale: seeded synthetic signatures and the ``bench-index`` measurement.

Real signatures are not uniform noise: a space's components are standardised functions of a
handful of shape parameters (sizes, exponents, the residual profile), specimens come in
classes of unequal size, and components are correlated.  :func:`synthetic_signatures` mimics
that: a low-dimensional latent shape (``latent_dim``) drawn from a Zipf-weighted mixture of
``n_classes`` anisotropic Gaussian clusters, mapped to ``dim`` components by a fixed random
two-layer ``tanh`` embedding, plus per-component measurement noise, then standardised with
the first 10,000 draws (so a larger collection is the same distribution, not re-scaled).
Its principal-component spectrum is close to that of real fits: on 180 fitted synthetic
superquadrics (``superquadric-3d-v1``) 2/4/6/7/9 components explain 50/80/90/95/99% of the
variance; on these signatures 2/5/6/7/12.

:func:`bench_index` builds the index the store would build for ``n`` vectors
(:func:`~index.vectors.auto_index_type`, or a forced type) and measures single-query latency
on one OpenMP thread and recall@10 against exact search on held-out queries.
"""

from __future__ import annotations

import time
from typing import Any

import faiss
import numpy as np

from .defaults import DEFAULT_SPACE
from .errors import BadRequest
from .records import load_core
from .vectors import INDEX_CHOICES, VectorIndex, auto_index_type, index_options

#: The default space's length when the core does not say (``superquadric-3d-v1`` had 26
#: components when this was written).
FALLBACK_DIM = 26
#: Latent shape parameters, shape classes, noise (standardised units) of the generator.
LATENT_DIM = 6
N_CLASSES = 200
NOISE = 0.05
_CHUNK = 200_000
#: recall@k of the benchmark (the store's ``recall_k``).
RECALL_K = 10


def default_dim(core: str = "shapelib") -> int:
    """Length of the default space's signatures, as the core declares it."""
    try:
        return int(load_core(core).signature_spaces()[DEFAULT_SPACE]["dim"])
    except (ImportError, AttributeError, KeyError, TypeError, ValueError):
        return FALLBACK_DIM


class SignatureGenerator:
    """A fixed, seeded distribution of synthetic signatures (see the module doc).

    Parameters
    ----------
    dim : int
        Signature length (the default space's: :func:`default_dim`).
    seed : int
        Fixes the classes and the embedding; draws use their own seeds.
    """

    def __init__(self, dim: int, *, seed: int = 0, n_classes: int = N_CLASSES,
                 latent_dim: int = LATENT_DIM, noise: float = NOISE) -> None:
        if dim < 2:
            raise BadRequest(f"dim must be >= 2, got {dim}")
        rng = np.random.default_rng([seed, 1])
        self.dim, self.latent_dim, self.noise = int(dim), int(latent_dim), float(noise)
        self.centres = rng.normal(0.0, 1.0, (n_classes, latent_dim))
        # anisotropic within-class spread: a random linear map per class, scales 0.05..0.3
        self.spread = rng.normal(0.0, 1.0, (n_classes, latent_dim, latent_dim)) * \
            rng.uniform(0.05, 0.3, (n_classes, 1, latent_dim))
        w = 1.0 / np.arange(1, n_classes + 1) ** 0.8  # Zipf-like class sizes
        self.weights = rng.permutation(w / w.sum())
        hidden = 4 * latent_dim
        self.w1 = rng.normal(0.0, 1.0 / np.sqrt(latent_dim), (latent_dim, hidden))
        self.b1 = rng.normal(0.0, 0.3, hidden)
        self.w2 = rng.normal(0.0, 1.0 / np.sqrt(hidden), (hidden, dim))
        ref = self._raw(10_000, np.random.default_rng([seed, 2]))
        self.mean, self.std = ref.mean(0), ref.std(0) + 1e-12

    def _raw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        cls = rng.choice(len(self.weights), size=n, p=self.weights)
        z = rng.standard_normal((n, self.latent_dim))
        lat = self.centres[cls] + np.einsum("nj,njk->nk", z, self.spread[cls])
        x = np.tanh(lat @ self.w1 + self.b1) @ self.w2
        return x + rng.normal(0.0, self.noise, x.shape) * np.abs(x).mean()

    def sample(self, n: int, *, seed: int) -> np.ndarray:
        """``n`` signatures, (n, dim) float32, standardised per component."""
        if n < 0:
            raise BadRequest(f"n must be >= 0, got {n}")
        rng = np.random.default_rng([seed, 3])
        out = np.empty((n, self.dim), np.float32)
        for i in range(0, n, _CHUNK):
            m = min(_CHUNK, n - i)
            out[i:i + m] = (self._raw(m, rng) - self.mean) / self.std
        return out


def synthetic_signatures(n: int, dim: int | None = None, *, seed: int = 0) -> np.ndarray:
    """``n`` seeded synthetic signatures (n, dim) float32 (see :class:`SignatureGenerator`)."""
    return SignatureGenerator(dim or default_dim(), seed=seed).sample(n, seed=seed)


def bench_index(n: int, *, dim: int | None = None, index_type: str = "auto",
                n_queries: int = 1000, seed: int = 0,
                build_threads: int | None = None) -> dict[str, Any]:
    """Build an index of ``n`` synthetic signatures and measure it.

    Parameters
    ----------
    n : int
        Number of stored vectors (>= k).
    dim : int, optional
        Signature length (default: the default space's, :func:`default_dim`).
    index_type : str
        ``auto`` (the store's rule for ``n`` vectors) or a concrete type, default options.
    n_queries : int
        Held-out queries from the same distribution, searched one at a time.
    build_threads : int, optional
        OpenMP threads while building (default: all).

    Returns
    -------
    dict
        ``{"n", "dim", "index_type", "index_options", "build_s", "memory_mb",
        "query_p50_ms", "query_p99_ms", "recall_at_10", ...}``; ``memory_mb`` is the size of
        the serialised index in MiB (what the index file and, roughly, the RAM hold).
    """
    k = RECALL_K
    if n < k:
        raise BadRequest(f"n must be >= k ({k}), got {n}")
    if index_type not in INDEX_CHOICES:
        raise BadRequest(f"index_type must be one of {', '.join(INDEX_CHOICES)}, "
                         f"got {index_type!r}")
    if n_queries < 1:
        raise BadRequest(f"n_queries must be >= 1, got {n_queries}")
    kind = auto_index_type(n) if index_type == "auto" else index_type
    dim = int(dim or default_dim())
    gen = SignatureGenerator(dim, seed=seed)
    t0 = time.perf_counter()
    vecs = gen.sample(n, seed=seed)
    queries = gen.sample(n_queries, seed=seed + 1_000_003)  # held out: not stored vectors
    gen_s = time.perf_counter() - t0
    ids = np.arange(1, n + 1, dtype=np.int64)
    before = faiss.omp_get_max_threads()
    if build_threads:
        faiss.omp_set_num_threads(int(build_threads))
    try:
        t0 = time.perf_counter()
        vi = VectorIndex.build(space="bench", dim=dim, index_type=kind, ids=ids, vectors=vecs)
        build_s = time.perf_counter() - t0
        exact = faiss.IndexFlatL2(dim)
        exact.add(vecs)
        _, truth = exact.search(queries, k)
        del exact
    finally:
        faiss.omp_set_num_threads(before)
    memory_mb = len(faiss.serialize_index(vi.index)) / 2**20
    faiss.omp_set_num_threads(1)  # single-query latency: one thread (no OpenMP spin-up)
    try:
        for q in queries[: min(50, n_queries)]:  # warm caches
            vi.index.search(q[None], k)
        times = np.empty(n_queries)
        found = np.empty((n_queries, k), np.int64)
        for i, q in enumerate(queries):
            t = time.perf_counter()
            _, got = vi.index.search(q[None], k)
            times[i] = time.perf_counter() - t
            found[i] = got[0]
    finally:
        faiss.omp_set_num_threads(before)
    truth_ids = ids[truth]
    hits = sum(len(set(a.tolist()) & set(b.tolist())) for a, b in zip(found, truth_ids,
                                                                         strict=True))
    return {
        "n": int(n), "dim": int(dim), "index_type": kind, "index_options":
            index_options(kind), "build_s": build_s, "memory_mb": memory_mb,
        "query_p50_ms": float(np.percentile(times, 50) * 1e3),
        "query_p99_ms": float(np.percentile(times, 99) * 1e3),
        "recall_at_10": hits / float(truth_ids.size), "n_queries": int(n_queries),
        "seed": int(seed), "generate_s": gen_s,
    }
