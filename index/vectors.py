"""FAISS indexes of signature vectors and their files on disk.

One index per signature space, always an ``IndexIDMap2`` whose ids are experiment ids, over

* ``flat``: ``IndexFlatL2`` (exact; supports in-place removal),
* ``hnsw``: ``IndexHNSWFlat`` (approximate, fast at large sizes; rebuilt on removal),
* ``ivf``: ``IndexIVFFlat`` trained on the vectors at build time (rebuilt on removal).

A space's configured type may also be ``auto`` (the default): :func:`auto_index_type` picks
one of the three by the number of vectors, with the thresholds of
:class:`~index.defaults.StoreDefaults` (flat < 20k <= hnsw < 2M <= ivf).  ``shapelib
bench-index`` uses the same rule.

FAISS reports squared L2; :meth:`VectorIndex.search` returns it and callers take the square
root.  Files: ``<space>.<sha16>.faiss`` (named by its own checksum, written to a temporary
file, fsynced, then renamed) and the sidecar ``<space>.json``, replaced atomically last: the
sidecar is the commit point, so a kill at any moment leaves either the old or the new pair.
No pickle: the index is FAISS's own serialisation, the sidecar is JSON.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .defaults import AUTO, DEFAULTS, INDEX_CHOICES, INDEX_TYPES
from .errors import BadRequest, IndexCorrupt, ReadOnlyStorage


def _faiss() -> Any:
    """The ``faiss`` module, imported on first use (the CLI's read commands never need it)."""
    import faiss

    return faiss


try:  # POSIX advisory locks; elsewhere the checksums still catch a torn pair
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

#: Default options per index type (merged under the options the user gives).
DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "flat": {},
    # M=32, efSearch=128: recall@10 >= 0.99 on 100k synthetic signatures (bench_index.py).
    "hnsw": {"M": 32, "ef_construction": 80, "ef_search": 128},
    # nlist None: 4*sqrt(n) capped so that every list gets >= 39 training vectors.
    "ivf": {"nlist": None, "nprobe": 16},
}
SIDECAR_FORMAT = "shapelib-faiss-sidecar-v1"
#: Searches of at most this many queries run on one OpenMP thread: measured on 2 busy cores,
#: one query over 100k flat vectors took 52 ms with 2 threads (spinning) and 0.6 ms with 1.
_SMALL_BATCH = 8


@contextlib.contextmanager
def _single_thread(active: bool) -> Iterator[None]:
    if not active:
        yield
        return
    before = _faiss().omp_get_max_threads()
    _faiss().omp_set_num_threads(1)
    try:
        yield
    finally:
        _faiss().omp_set_num_threads(before)


def id_selector(ids: np.ndarray) -> Any:
    """A FAISS selector of ``ids`` (s,) int64 for :meth:`VectorIndex.search`."""
    return _faiss().IDSelectorBatch(np.ascontiguousarray(ids, np.int64))


def auto_index_type(n: int, current: str | None = None) -> str:
    """The index type for ``n`` vectors under ``auto`` (the one rule, see the module doc).

    ``current`` (the type now in use) adds hysteresis: a space only moves down to a smaller
    type when ``n`` falls below ``auto_hysteresis`` times that threshold.
    """
    d = DEFAULTS
    flat_max, hnsw_max = d.auto_flat_max, d.auto_hnsw_max
    if current == "hnsw":
        flat_max = int(flat_max * d.auto_hysteresis)
    elif current == "ivf":
        flat_max = int(flat_max * d.auto_hysteresis)
        hnsw_max = int(hnsw_max * d.auto_hysteresis)
    if n < flat_max:
        return "flat"
    return "hnsw" if n < hnsw_max else "ivf"


def resolve_index_type(index_type: str, n: int, current: str | None = None) -> str:
    """``index_type`` itself, or for ``auto`` the concrete type for ``n`` vectors."""
    if index_type == AUTO:
        return auto_index_type(n, current)
    index_options(index_type)  # validates
    return index_type


def index_options(index_type: str, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Full options of ``index_type``: defaults updated with ``options`` (checked).

    ``auto`` takes no options (each chosen type runs with its defaults); it returns ``{}``.
    """
    if index_type == AUTO:
        if options:
            raise BadRequest("the auto index type takes no options; pin a type to tune it")
        return {}
    if index_type not in INDEX_TYPES:
        raise BadRequest(f"index_type must be one of {', '.join(INDEX_CHOICES)}, "
                         f"got {index_type!r}")
    out = dict(DEFAULT_OPTIONS[index_type])
    for k, v in (options or {}).items():
        if k not in out:
            raise BadRequest(f"unknown option {k!r} for a {index_type} index")
        out[k] = v
    return out


@dataclass
class VectorIndex:
    """An in-memory FAISS index of one space plus the change counters it reflects.

    Attributes
    ----------
    space : str
        Signature space name.
    dim : int
        Vector dimension.
    index_type : str
        One of :data:`INDEX_TYPES`.
    options : dict
        Full options of the index type.
    index : faiss.IndexIDMap2
        The index; ids are experiment ids (int64).
    state_uid, seq, delete_seq : str, int, int
        The ``index_state`` row values this index is known to match.
    """

    space: str
    dim: int
    index_type: str
    options: dict[str, Any]
    index: Any
    state_uid: str = ""
    seq: int = 0
    delete_seq: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def build(
        cls, *, space: str, dim: int, index_type: str = "flat",
        options: dict[str, Any] | None = None, ids: np.ndarray | None = None,
        vectors: np.ndarray | None = None,
    ) -> VectorIndex:
        """A new index of ``vectors`` (m, dim) float32 with ``ids`` (m,) int64."""
        opts = index_options(index_type, options)
        ids = np.zeros(0, np.int64) if ids is None else np.ascontiguousarray(ids, np.int64)
        vecs = (np.zeros((0, dim), np.float32) if vectors is None
                else np.ascontiguousarray(vectors, np.float32).reshape(-1, dim))
        inner: Any
        if index_type == "flat":
            inner = _faiss().IndexFlatL2(dim)
        elif index_type == "hnsw":
            inner = _faiss().IndexHNSWFlat(dim, int(opts["M"]))
            inner.hnsw.efConstruction = int(opts["ef_construction"])
            inner.hnsw.efSearch = int(opts["ef_search"])
        else:
            n = len(vecs)
            nlist = opts["nlist"] or max(1, min(int(4 * math.sqrt(max(n, 1))), n // 39))
            quantizer = _faiss().IndexFlatL2(dim)
            inner = _faiss().IndexIVFFlat(quantizer, dim, int(nlist), _faiss().METRIC_L2)
            inner.train(vecs if n >= nlist else np.zeros((max(int(nlist), 1), dim), np.float32))
            inner.nprobe = min(int(opts["nprobe"]), int(nlist))
            # ownership passes to the C++ index (no double free when Python lets go)
            quantizer.this.disown()  # type: ignore[attr-defined]
            inner.own_fields = True
        idmap = _faiss().IndexIDMap2(inner)
        inner.this.disown()
        idmap.own_fields = True
        vi = cls(space=space, dim=dim, index_type=index_type, options=opts, index=idmap)
        if len(ids):
            vi.add(ids, vecs)
        return vi

    @property
    def count(self) -> int:
        """Number of vectors."""
        return int(self.index.ntotal)

    def ids(self) -> np.ndarray:
        """All ids, (count,) int64."""
        return _faiss().vector_to_array(self.index.id_map).astype(np.int64)

    @property
    def last_id(self) -> int:
        """Largest id in the index (0 when empty)."""
        ids = self.ids()
        return int(ids.max()) if ids.size else 0

    def add(self, ids: np.ndarray, vectors: np.ndarray) -> None:
        """Add ``vectors`` (m, dim) with ``ids`` (m,)."""
        ids = np.ascontiguousarray(ids, np.int64)
        if ids.size == 0:
            return
        vecs = np.ascontiguousarray(vectors, np.float32).reshape(len(ids), self.dim)
        self.index.add_with_ids(vecs, ids)

    def remove(self, ids: np.ndarray) -> bool:
        """Remove ``ids`` in place; ``False`` if this index type needs a rebuild instead."""
        ids = np.ascontiguousarray(ids, np.int64)
        if ids.size == 0:
            return True
        if self.index_type != "flat":
            return False
        self.index.remove_ids(_faiss().IDSelectorBatch(ids))
        return True

    def reconstruct(self, ids: np.ndarray) -> np.ndarray:
        """Stored vectors of ``ids``, (m, dim) float32 (flat and hnsw only)."""
        return np.stack([self.index.reconstruct(int(i)) for i in ids]) if len(ids) else \
            np.zeros((0, self.dim), np.float32)

    def search(
        self, queries: np.ndarray, k: int, *, subset: np.ndarray | None = None,
        selector: Any = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """k nearest neighbours.

        Parameters
        ----------
        queries : (m, dim) float
        k : int
        subset : (s,) int64, optional
            Restrict the search to these ids (FAISS id selector).
        selector : faiss.IDSelector, optional
            A ready selector instead of ``subset`` (:func:`id_selector`; building one over
            50,000 ids costs about a millisecond, so callers that reuse a subset keep it).

        Returns
        -------
        d2 : (m, k) float32
            Squared L2 distances (``inf`` where fewer than k hits).
        ids : (m, k) int64
            Experiment ids (``-1`` where fewer than k hits).
        """
        q = np.ascontiguousarray(np.asarray(queries, np.float32).reshape(-1, self.dim))
        k = max(1, min(int(k), max(self.count, 1)))
        params: Any = None
        if subset is not None and selector is None:
            selector = id_selector(subset)
        if selector is not None:
            sel = selector
            if self.index_type == "hnsw":
                params = _faiss().SearchParametersHNSW(  # type: ignore[attr-defined,call-arg]
                    sel=sel, efSearch=int(self.options["ef_search"]))
            elif self.index_type == "ivf":
                params = _faiss().SearchParametersIVF(  # type: ignore[attr-defined,call-arg]
                    sel=sel, nprobe=int(self.options["nprobe"]))
            else:
                params = _faiss().SearchParameters(sel=sel)  # type: ignore[call-arg]
            params._sel = sel  # keep alive during the call
        with _single_thread(len(q) <= _SMALL_BATCH):
            d2, ids = self.index.search(q, k, params=params)
        d2 = np.where(ids < 0, np.inf, d2)
        return d2, ids

    def to_bytes(self) -> bytes:
        """FAISS serialisation of the index."""
        return _faiss().serialize_index(self.index).tobytes()

    @classmethod
    def from_bytes(cls, data: bytes, **fields: Any) -> VectorIndex:
        """Inverse of :meth:`to_bytes`; ``fields`` are the dataclass fields other than index."""
        index = _faiss().deserialize_index(np.frombuffer(data, dtype=np.uint8))
        if not isinstance(index, _faiss().IndexIDMap2):
            raise IndexCorrupt("index file is not an IndexIDMap2")
        vi = cls(index=index, **fields)
        if vi.index_type == "hnsw":
            hnsw: Any = _faiss().downcast_index(index.index)
            hnsw.hnsw.efSearch = int(vi.options["ef_search"])
        elif vi.index_type == "ivf":
            ivf = _faiss().extract_index_ivf(index)
            ivf.nprobe = min(int(vi.options["nprobe"]), int(ivf.nlist))
        return vi


def _writable_dir(d: Path) -> bool:
    """Can this process create files in ``d`` (or create ``d``, when its nearest existing
    ancestor is a writable directory)?"""
    p = d
    while not p.exists() and p != p.parent:
        p = p.parent
    return p.is_dir() and os.access(p, os.W_OK | os.X_OK)


def _safe(space: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", space)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every platform can fsync a directory
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_all(fd: int, data: bytes) -> None:
    """Write ``data`` to the open file ``fd`` and fsync it (closes ``fd``).

    A separate function so that tests can make it fail half way (disk full).
    """
    with os.fdopen(fd, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a fsynced temporary file in the same directory.

    On any error (``ENOSPC`` included) the temporary file is removed and ``path`` is left
    as it was.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        write_all(fd, data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


_SIDECAR_KEYS = ("file", "sha256", "dim", "index_type", "index_options", "state_uid", "seq",
                 "delete_seq", "count")


class IndexFiles:
    """The index directory: one ``<space>.json`` sidecar and one index file per space."""

    def __init__(self, directory: Path, *, read_only: bool = False) -> None:
        self.dir = Path(directory)
        #: The files are read, never written: the database is read-only (``read_only``), or
        #: the directory (or, when it does not exist, its parent) cannot be written.
        self.read_only = read_only or not _writable_dir(self.dir)

    @contextlib.contextmanager
    def _lock(self, exclusive: bool) -> Iterator[None]:
        if self.dir.exists() and not self.dir.is_dir():
            raise BadRequest(f"index directory {self.dir} is a file, not a directory; move it "
                             "away (the indexes are rebuilt from the database)")
        if self.read_only:
            if exclusive:
                raise ReadOnlyStorage(f"index directory {self.dir} is read-only")
            lock = self.dir / ".lock"
            if fcntl is None or not lock.is_file():  # no writer can exist: nothing to lock
                yield
                return
            with open(lock, "rb") as f:  # a shared flock needs no write access
                fcntl.flock(f.fileno(), fcntl.LOCK_SH)
                try:
                    yield
                finally:
                    fcntl.flock(f.fileno(), fcntl.LOCK_UN)
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        if fcntl is None:  # pragma: no cover
            yield
            return
        lock = self.dir / ".lock"
        # flock takes either kind of lock on a file opened for reading: a lock file left
        # read-only (copied from a read-only place) must not stop a writable folder
        with open(lock, "rb" if lock.exists() else "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def sidecar_path(self, space: str) -> Path:
        """Path of the sidecar of ``space``."""
        return self.dir / f"{_safe(space)}.json"

    def spaces_on_disk(self) -> list[str]:
        """Spaces that have a sidecar."""
        if not self.dir.is_dir():
            return []
        out = []
        for p in sorted(self.dir.glob("*.json")):
            with contextlib.suppress(OSError, ValueError, TypeError, KeyError):
                out.append(str(json.loads(p.read_text())["space"]))  # damaged: skipped
        return out

    def save(self, vi: VectorIndex) -> dict[str, Any]:
        """Write ``vi`` and its sidecar atomically; return the sidecar."""
        data = vi.to_bytes()
        digest = hashlib.sha256(data).hexdigest()
        name = f"{_safe(vi.space)}.{digest[:16]}.faiss"
        sidecar = {
            "format": SIDECAR_FORMAT, "space": vi.space, "dim": vi.dim, "metric": "l2",
            "count": vi.count, "index_type": vi.index_type, "index_options": vi.options,
            "last_id": vi.last_id, "state_uid": vi.state_uid, "seq": vi.seq,
            "delete_seq": vi.delete_seq, "file": name, "sha256": digest,
            "faiss_version": _faiss().__version__,
        }
        with self._lock(exclusive=True):
            atomic_write(self.dir / name, data)  # even if present: it may be corrupt
            atomic_write(self.sidecar_path(vi.space), json.dumps(sidecar, indent=1).encode())
            self._clean(vi.space, keep=name)
        return sidecar

    def _clean(self, space: str, keep: str) -> None:
        # Under the exclusive lock nobody else is writing, so any other file is stale.
        prefix = _safe(space)
        for p in self.dir.glob(f"{prefix}.*.faiss"):
            if p.name != keep:
                with contextlib.suppress(OSError):
                    p.unlink()
        for p in self.dir.glob(f".{prefix}.*.tmp"):
            with contextlib.suppress(OSError):
                p.unlink()

    def read_sidecar(self, space: str) -> dict[str, Any] | None:
        """The sidecar of ``space`` or ``None`` when absent."""
        p = self.sidecar_path(space)
        if not p.exists():
            return None
        try:
            side = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise IndexCorrupt(f"sidecar {p.name} unreadable: {exc}") from None
        if not isinstance(side, dict) or side.get("format") != SIDECAR_FORMAT or side.get(
                "space") != space:
            raise IndexCorrupt(f"sidecar {p.name} has an unknown format")
        missing = [k for k in _SIDECAR_KEYS if k not in side]
        if missing:
            raise IndexCorrupt(f"sidecar {p.name} lacks {', '.join(missing)}")
        return dict(side)

    def load(self, space: str) -> VectorIndex | None:
        """The saved index of ``space`` (``None`` when there is none).

        Raises
        ------
        IndexCorrupt
            Sidecar unreadable, file missing, checksum or count mismatch, FAISS read error.
        """
        with self._lock(exclusive=False):
            side = self.read_sidecar(space)
            if side is None:
                return None
            path = self.dir / str(side["file"])
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise IndexCorrupt(f"index file {path.name} unreadable: {exc}") from None
        if hashlib.sha256(data).hexdigest() != side["sha256"]:
            raise IndexCorrupt(f"index file {path.name} does not match its checksum")
        try:
            vi = VectorIndex.from_bytes(
                data, space=space, dim=int(side["dim"]), index_type=str(side["index_type"]),
                options=dict(side["index_options"]), state_uid=str(side["state_uid"]),
                seq=int(side["seq"]), delete_seq=int(side["delete_seq"]), meta=side,
            )
        except RuntimeError as exc:
            raise IndexCorrupt(f"index file {path.name} cannot be read: {exc}") from None
        if vi.count != int(side["count"]) or vi.index.d != vi.dim:
            raise IndexCorrupt(f"index file {path.name} disagrees with its sidecar")
        return vi

    def remove(self, space: str) -> None:
        """Delete the files of ``space``."""
        with self._lock(exclusive=True):
            self._clean(space, keep="")
            with contextlib.suppress(OSError):
                self.sidecar_path(space).unlink()
