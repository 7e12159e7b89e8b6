"""k-nearest-neighbour queries over stored signatures.

A query shape is fitted with the same configuration (model, options, seed) and sampling as the
stored fits of the signature space (the most common one when they differ), so its signature is
comparable.  Filters (label, metadata) become a FAISS id selector built from SQL.
"""

from __future__ import annotations

import copy
import math
import re
import sys
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .codec import canonical_points, signature_array
from .defaults import DEFAULTS
from .errors import BadRequest, NotFound
from .fastread import Summary, row_dict

if TYPE_CHECKING:
    from .store import ShapeDB

MAX_K = DEFAULTS.max_k


def reference_config(db: ShapeDB, space: str) -> dict[str, Any]:
    """Fit kwargs and sampling used by most original fits of ``space``.

    Aggregates every fit of the space (~0.1 s at 100,000 fits), so the answer is kept in
    ``db.memo`` for as long as the space's index state (which every added or deleted fit
    bumps) is unchanged.

    Returns
    -------
    dict
        ``{"fit_kwargs": {...}, "sampling": {...}, "dim": int}``.
    """
    state = db.index.sql_state(space)
    key = ("reference", space, state)
    hit = db.memo.get(key) if state is not None else None
    if hit is None:
        hit = _reference_config(db, space)
        if state is not None:
            db.memo.put(key, hit)
    return copy.deepcopy(hit)


def _reference_config(db: ShapeDB, space: str) -> dict[str, Any]:
    # the newest fit of the most common dedup key (model, options, seed) of the space
    row = db.reads.one(
        "SELECT e.fit_kwargs AS fit_kwargs, s.sampling AS sampling, s.dim AS dim "
        "FROM experiments e JOIN scans s ON e.scan_id = s.id WHERE e.id = ("
        "SELECT max(id) FROM experiments WHERE signature_space = :space "
        "AND dedup_key IS NOT NULL GROUP BY dedup_key ORDER BY count(*) DESC, dedup_key "
        "LIMIT 1)", {"space": space})
    if row is None:
        raise NotFound(f"no original fits in signature space {space!r}")
    return {"fit_kwargs": dict(row["fit_kwargs"]), "sampling": dict(row["sampling"]),
            "dim": row["dim"]}


def choose_space(db: ShapeDB, *, space: str | None, point_dim: int | None) -> str:
    """``space`` if given (checked), else the largest space matching the point dimension.

    The fit counts per space and dimension (an aggregate over all fits) are kept in
    ``db.memo`` while no space's index state changes.
    """
    states = tuple(db.reads.all_states())
    names = [space_name for space_name, *_ in states]
    if space is not None:
        if space not in names:
            raise NotFound(f"no fits in signature space {space!r}")
        return space
    if not names:
        raise NotFound("the database has no fits yet")
    counts: Counter[str] = Counter()
    for sp, dim, n in space_dim_counts(db, states):
        if point_dim is None or dim == point_dim:
            counts[sp] += n
    if not counts:
        raise NotFound(f"no stored fits of {point_dim}-D points")
    return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]


def space_dim_counts(db: ShapeDB, states: tuple[tuple[str, str, int, int], ...] | None = None
                     ) -> tuple[tuple[str, int, int], ...]:
    """``(space, point dimension, number of fits)`` of every stored space and dimension.

    An aggregate over all fits, kept in ``db.memo`` while no space's index state changes
    (``states``: :meth:`index.reads.Reads.all_states`, read here when not given).
    """
    key = ("space_dims", tuple(db.reads.all_states()) if states is None else states)
    rows = db.memo.get(key)
    if rows is None:
        rows = tuple((str(r["signature_space"]), int(r["dim"]), int(r["n"])) for r in db.reads.all(
            "SELECT e.signature_space AS signature_space, s.dim AS dim, count(*) AS n "
            "FROM experiments e JOIN scans s ON e.scan_id = s.id "
            "GROUP BY e.signature_space, s.dim"))
        db.memo.put(key, rows)
    return rows


def library_spaces(db: ShapeDB, known: Iterable[str]) -> dict[str, str]:
    """The space a fit is stored in when none is asked for, where it is not the fit's own.

    A library keeps the version of a space it was built with: for each of the core's
    ``known`` spaces that has no fits here while another version of it does (the same name
    up to its ``-vN`` suffix: ``combined-3d-v1`` for ``combined-3d-v2``), the version with
    most fits (ties: the newer).  Returns ``{fit's own space: library's space}``; empty for
    a new library, so that it starts on the core's defaults.
    """
    counts: Counter[str] = Counter()
    for sp, _dim, n in space_dim_counts(db):
        counts[sp] += n
    out: dict[str, str] = {}
    for name in known:
        if counts.get(name):
            continue
        family = [sp for sp in counts if space_family(sp) == space_family(name)]
        if family:
            out[name] = max(family, key=lambda sp: (counts[sp], _version(sp)))
    return out


def space_family(name: str) -> str:
    """A space's name without its version suffix (``combined-3d`` of ``combined-3d-v2``)."""
    return _VERSION.sub("", name)


def _version(name: str) -> int:
    m = _VERSION.search(name)
    return int(m.group(0)[2:]) if m else 0


_VERSION = re.compile(r"-v\d+$")


#: A specimen's metadata value as text, per dialect (what SQLAlchemy renders for
#: ``Specimen.meta[key].as_string()``; ``:k`` is the key's bound JSON path).
_META_TEXT = {"sqlite": "CAST(json_extract(sp.meta, :{k}) AS VARCHAR)",
              "postgresql": "CAST((sp.meta ->> :{k}) AS VARCHAR)"}


def fit_ids(db: ShapeDB, *, space: str, label: str | None = None,
            where: dict[str, str] | None = None) -> np.ndarray:
    """Ids (int64) of the fits in ``space`` whose specimen has ``label`` and the ``where``
    metadata values."""
    sql = ("SELECT e.id FROM experiments e JOIN scans s ON e.scan_id = s.id "
           "JOIN specimens sp ON s.specimen_id = sp.id WHERE e.signature_space = :space")
    params: dict[str, Any] = {"space": space}
    if label is not None:
        sql += " AND sp.label = :label"
        params["label"] = label
    dialect = db.reads.dialect
    for i, (key, value) in enumerate((where or {}).items()):
        if dialect not in _META_TEXT:
            raise BadRequest(f"metadata filters are not supported on {dialect}")
        sql += f" AND {_META_TEXT[dialect].format(k=f'k{i}')} = :v{i}"
        params[f"k{i}"] = f'$."{key}"' if dialect == "sqlite" else key
        params[f"v{i}"] = str(value)
    return np.array(db.reads.column(sql, params), np.int64)


def fit_signature(db: ShapeDB, fit_id: int) -> tuple[str, np.ndarray]:
    """``(signature space, signature (dim,) float32)`` of a stored fit."""
    row = db.reads.signature(int(fit_id))
    if row is None:
        raise NotFound(f"no fit with id {fit_id}")
    return str(row[0]), signature_array(row[1])


def describe(db: ShapeDB, ids: list[int], *,
             epoch: tuple[str, str, int] | None = None) -> dict[int, dict[str, Any]]:
    """Summary rows of fits ``ids`` keyed by id (one query for those not cached).

    ``epoch``: ``(space, uid, delete_seq)`` of the index state the ids come from; rows are
    then served from and kept in ``db.rows`` (see :mod:`index.fastread`).
    """
    if not ids:
        return {}
    cached: dict[int, Any] = {}
    if epoch is not None and db.rows.capacity > 0:
        cached = db.rows.rows(epoch[0], (epoch[1], epoch[2]))
    missing = [i for i in ids if i not in cached]
    new = {r.fit_id: _compact(r) for r in _describe_rows(db, missing)} if missing else {}
    if new and epoch is not None:
        db.rows.put(cached, new)
    out = {}
    for i in ids:
        r = cached.get(i) or new.get(i)
        if r is not None:
            out[i] = row_dict(r)
    return out


def _compact(r: Summary) -> Summary:
    """A row to keep: repeated strings (model, space, label) shared, not copied per row."""
    return r._replace(model=_intern(r.model), signature_space=_intern(r.signature_space),
                      label=_intern(r.label))


def _intern(v: Any) -> Any:
    return sys.intern(v) if isinstance(v, str) else v


def _describe_rows(db: ShapeDB, ids: list[int]) -> list[Summary]:
    return db.reads.describe(ids)


Describe = Callable[[list[int]], dict[int, dict[str, Any]]]


def root_of(fit_id: int, describe_fn: Describe,
            rows: dict[int, dict[str, Any]] | None = None) -> int:
    """The original fit that ``fit_id`` is a rerun (of a rerun...) of; itself if original.

    ``rows``: summary rows already at hand, looked in before ``describe_fn``.
    """
    seen = {int(fit_id)}
    cur = int(fit_id)
    while True:
        row = (rows or {}).get(cur) or describe_fn([cur]).get(cur)
        parent = None if row is None else row.get("rerun_of")
        if parent is None or int(parent) in seen:
            return cur
        cur = int(parent)
        seen.add(cur)


def ranked_hits(search: Callable[[int], tuple[np.ndarray, np.ndarray]],
                describe_fn: Describe, *, k: int, total: int, exclude: Iterable[int] = (),
                query_fit: int | None = None, all_fits: bool = False
                ) -> list[dict[str, Any]]:
    """The ranked results of a k-NN search, one per specimen unless ``all_fits``.

    Reruns are versions of an experiment, not new specimens: by default each specimen
    appears once, with its nearest fit (of equally near ones, the newest: the current
    version of a rerun experiment), and the search is widened until ``k`` specimens are
    found or the index is exhausted.  ``query_fit``: the fit queried with; it, the original
    it is a rerun of and every rerun of that original are never results.

    Parameters
    ----------
    search : callable
        ``search(n) -> (d2 (n,), ids (n,))``, the ``n`` nearest (ids < 0: none).
    describe_fn : callable
        Summary rows by id (``specimen_id`` and ``rerun_of`` are used).
    k, total : int
        Results wanted; vectors in the index (the widest search).
    exclude : iterable of int
        Ids never returned.
    """
    excl = {int(e) for e in exclude}
    root = None if query_fit is None else root_of(int(query_fit), describe_fn)
    if query_fit is not None:
        excl.add(int(query_fit))
    # one rerun per fit (rerun --all) doubles the hits per specimen: fetch for that first
    n = min(max(total, 1), int(k) + len(excl) if all_fits else 2 * (int(k) + len(excl)) + 8)
    while True:
        d2, ids = search(n)
        hits = [(int(i), float(d)) for i, d in zip(ids, d2, strict=True)
                if i >= 0 and int(i) not in excl]
        info = describe_fn([i for i, _ in hits])
        # a fit deleted by another process since the index was synced has no row
        hits = [(i, d) for i, d in hits if i in info and (
            root is None or root_of(i, describe_fn, info) != root)]
        if all_fits:
            picked = hits[: int(k)]
            break
        best: dict[int, tuple[int, float]] = {}
        for i, d in hits:
            sid = int(info[i]["specimen_id"])
            if sid not in best or (d == best[sid][1] and i > best[sid][0]):
                best[sid] = (i, d)
        picked = sorted(best.values(), key=lambda h: h[1])[: int(k)]
        if len(picked) >= int(k) or n >= total:
            break
        n = min(total, 4 * n)
    return [{**info[i], "rank": rank, "distance": math.sqrt(max(d, 0.0))}
            for rank, (i, d) in enumerate(picked, start=1)]


def query_vector(db: ShapeDB, signature: np.ndarray, *, space: str, k: int = 10,
                 label: str | None = None, where: dict[str, str] | None = None,
                 exclude: Any = (), query_fit: int | None = None,
                 all_fits: bool = False) -> list[dict[str, Any]]:
    """Ranked fits nearest to ``signature`` in ``space`` (Euclidean ``distance``), one per
    specimen unless ``all_fits``; ``query_fit`` and its rerun family are left out (see
    :func:`ranked_hits`)."""
    if not 1 <= int(k) <= MAX_K:
        raise BadRequest(f"k must be between 1 and {MAX_K}, got {k}")
    vi = db.index.get(space)
    sig = np.asarray(signature, np.float32).ravel()
    if sig.size != vi.dim or not np.all(np.isfinite(sig)):
        raise BadRequest(f"signature must be {vi.dim} finite numbers for space {space!r}")
    subset = (fit_ids(db, space=space, label=label, where=where)
              if label is not None or where else None)
    excl = {int(e) for e in exclude}
    if subset is not None:
        subset = subset[~np.isin(subset, list(excl))] if excl else subset
        if subset.size == 0:
            return []
    epoch = (space, vi.state_uid, vi.delete_seq)

    def search(n: int) -> tuple[np.ndarray, np.ndarray]:
        d2, ids = vi.search(sig[None, :], n, subset=subset)
        return d2[0], ids[0]

    return ranked_hits(search, lambda ids: describe(db, ids, epoch=epoch), k=int(k),
                       total=int(vi.count if subset is None else subset.size), exclude=excl,
                       query_fit=query_fit, all_fits=all_fits)


def query(
    db: ShapeDB, *, path: str | Path | None = None, points: Any = None,
    fit_id: int | None = None, space: str | None = None, k: int = 10,
    label: str | None = None, where: dict[str, str] | None = None, all_fits: bool = False,
) -> dict[str, Any]:
    """Find the stored fits most similar to a file, a point array or a stored fit.

    Exactly one of ``path``, ``points``, ``fit_id``.  One result per specimen (its nearest,
    current fit) unless ``all_fits``; a stored fit, the original it reruns and all reruns of
    that original are excluded from its results (see :func:`ranked_hits`).

    Returns
    -------
    dict
        ``{"space", "query": {...}, "results": [{"fit_id", "specimen_id", "name", "label",
        "distance", "rank", ...}]}``.
    """
    given = [x is not None for x in (path, points, fit_id)]
    if sum(given) != 1:
        raise BadRequest("give exactly one of path, points or fit_id")
    q: dict[str, Any]
    if fit_id is not None:
        fit_space, sig = fit_signature(db, int(fit_id))
        if space is not None and space != fit_space:
            raise BadRequest(f"fit {fit_id} is in space {fit_space!r}, not {space!r}")
        space = fit_space
        q = {"fit_id": int(fit_id)}
        results = query_vector(db, sig, space=space, k=k, label=label, where=where,
                               query_fit=int(fit_id), all_fits=all_fits)
        return {"space": space, "query": q, "results": results}
    from .records import load_core, signature_in

    core = load_core(db.core)
    clean = getattr(core, "ShapelibError", ValueError)
    try:
        if path is not None:
            p = Path(path)
            if not p.is_file():
                raise BadRequest(f"{p}: no such file")
            chosen = choose_space(db, space=space, point_dim=None)
            ref = reference_config(db, chosen)
            pts, info = core.load_points_info(str(p), **ref["sampling"])
            dim = np.asarray(pts).shape[-1]
            if space is None and dim != ref["dim"]:  # e.g. a 2-D outline in a mostly 3-D DB
                chosen = choose_space(db, space=None, point_dim=int(dim))
                ref = reference_config(db, chosen)
                pts, info = core.load_points_info(str(p), **ref["sampling"])
            space = chosen
        else:
            pts = canonical_points(points)
            info = {"source": None, "format": "array"}
            space = choose_space(db, space=space, point_dim=int(pts.shape[1]))
            ref = reference_config(db, space)
        arr = canonical_points(pts)
        if not np.all(np.isfinite(arr)):
            raise BadRequest("query points contain NaN or infinite coordinates")
        res = core.fit(arr, **ref["fit_kwargs"])
    except clean as exc:
        raise BadRequest(str(exc).splitlines()[0]) from None
    try:  # in the stored fits' space, which may be older than the core's default
        qsig, _ = signature_in(core, res, space)
    except (clean, ValueError) as exc:
        raise BadRequest(f"query fit: {str(exc).splitlines()[0]}") from None
    q = {"source": info.get("source"), "fit_kwargs": ref["fit_kwargs"],
         "sampling": ref["sampling"], "eof": float(res.eof),
         "params": res.params.to_dict() if hasattr(res.params, "to_dict") else res.params}
    results = query_vector(db, qsig, space=space, k=k, label=label, where=where,
                           all_fits=all_fits)
    return {"space": space, "query": q, "results": results}
