"""Every numeric default and limit of the storage layer, in one documented place."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StoreDefaults:
    """Defaults of :mod:`index`.

    Attributes
    ----------
    n_samples : int
        Surface samples drawn from a mesh on ingest (the query uses the stored value).
    save_every : int
        Ingest writes the index files after this many stored specimens (and at the end); the
        files are only a cache, so this trades I/O against catch-up work after a crash.
    max_k : int
        Largest ``k`` a query may ask for.
    max_page : int
        Largest page of a specimen listing.
    rerun_rtol, rerun_atol : float
        A rerun "matches" when every parameter and signature entry ``b`` of the rerun is
        within ``atol + rtol * |b|`` of the original (the fit is seeded, so on the same
        platform the difference is 0; other BLAS builds round differently).
    recall_k, recall_queries : int
        Recall of an approximate index is measured as recall@k over this many stored vectors
        used as queries, against exact search.
    auto_flat_max, auto_hnsw_max : int
        The ``auto`` index type (the default of every space): exact ``flat`` below
        ``auto_flat_max`` vectors, ``hnsw`` below ``auto_hnsw_max``, ``ivf`` from there on.
        Measured on 2 cores, 26-D synthetic signatures, one query on one thread
        (``shapelib bench-index``; tests/bench/results/index_scale.json): flat costs ~0.1 ms
        per 10k vectors, so at 20k it is still ~0.2 ms and exact, while HNSW (M=32,
        efSearch=128) answers in well under 1 ms at recall@10 >= 0.95 up to 10^6 and beyond;
        past ~2M vectors HNSW needs > 700 MB and builds for many minutes, so IVF
        (nlist ~ 4 sqrt(n)) takes over.
    row_cache : int
        Summary rows of search hits kept in memory per signature space (about 350 bytes
        each); they are dropped whenever a fit of the space is deleted (see
        :mod:`index.fastread`).  0 turns the cache off.
    auto_hysteresis : float
        A space switches back to the smaller index type only when it shrinks below this
        fraction of the threshold, so deletes around a threshold do not rebuild repeatedly.
    """

    n_samples: int = 4096
    save_every: int = 100
    max_k: int = 1000
    max_page: int = 1000
    rerun_rtol: float = 1e-6
    rerun_atol: float = 1e-9
    recall_k: int = 10
    recall_queries: int = 200
    auto_flat_max: int = 20_000
    auto_hnsw_max: int = 2_000_000
    auto_hysteresis: float = 0.8
    row_cache: int = 100_000


DEFAULTS = StoreDefaults()

#: Concrete vector index types (see :mod:`index.vectors`).
INDEX_TYPES = ("flat", "hnsw", "ivf")
#: What a space may be configured with: a concrete type, or ``auto`` (chosen by size).
INDEX_CHOICES = ("auto", *INDEX_TYPES)
AUTO = "auto"
#: The signature space of ``shapelib bench-index`` (the 3D default).  Kept here, with
#: no imports, so that the CLI can name it in its help without loading FAISS.
DEFAULT_SPACE = "combined-3d-v2"
