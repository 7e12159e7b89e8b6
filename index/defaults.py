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
    """

    n_samples: int = 4096
    save_every: int = 100
    max_k: int = 1000
    max_page: int = 1000
    rerun_rtol: float = 1e-6
    rerun_atol: float = 1e-9
    recall_k: int = 10
    recall_queries: int = 200


DEFAULTS = StoreDefaults()
