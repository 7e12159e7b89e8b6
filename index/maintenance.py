"""Reruns, consistency checks, reindexing and deletion."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .codec import decompress_points, points_sha256, signature_array
from .defaults import DEFAULTS
from .errors import BadRequest, FitTimeLimit, IndexCorrupt, NotFound, StoreError
from .progress import ProgressArg, reporting, resolve
from .reads import Reads, states
from .schema import HEAD_REVISION, sqlite_schema_is_head, stored_revision
from .sync import _vectors, bump_state

if TYPE_CHECKING:
    from .records import FitRecord
    from .store import ShapeDB
    from .vectors import VectorIndex

# ``check`` reads over :mod:`index.reads` only; reruns and deletes write through the models,
# imported where they run (SQLAlchemy's ORM is ~0.45 s of a CLI start-up).

STATUSES = ("ok", "not_converged")


def _leaves(obj: Any) -> list[float] | None:
    """Numeric leaves of a JSON value in a fixed order (``None`` if non-numeric leaves)."""
    out: list[float] = []

    def walk(o: Any) -> None:
        if isinstance(o, dict):
            for k in sorted(o):
                walk(o[k])
        elif isinstance(o, list | tuple):
            for v in o:
                walk(v)
        elif isinstance(o, bool) or o is None or isinstance(o, str):
            return
        else:
            out.append(float(o))

    walk(obj)
    return out


def _max_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, bool]:
    if a.shape != b.shape:
        return float("inf"), False
    if a.size == 0:
        return 0.0, True
    d = np.abs(a - b)
    ok = bool(np.all(d <= DEFAULTS.rerun_atol + DEFAULTS.rerun_rtol * np.abs(a)))
    return float(d.max()), ok


@dataclass(frozen=True)
class RerunTask:
    """What one rerun needs, read from the store (stage 1 of :func:`rerun`; picklable, so
    the fit may run in another process)."""

    fit_id: int
    scan_id: int
    space: str
    points: np.ndarray
    kwargs: dict[str, Any]
    old: dict[str, Any]
    core: str


def _rerun_ids(db: ShapeDB, *, fit_id: int | None, all_fits: bool) -> list[int]:
    if (fit_id is None) == (not all_fits):
        raise BadRequest("give either fit_id or all_fits=True")
    if fit_id is not None:
        if db.reads.scalar("SELECT id FROM experiments WHERE id = :id",
                           {"id": int(fit_id)}) is None:
            raise NotFound(f"no fit with id {fit_id}")
        return [int(fit_id)]
    return [int(i) for i in db.reads.column(
        "SELECT id FROM experiments WHERE rerun_of IS NULL ORDER BY id")]


def _tasks(db: ShapeDB, ids: list[int]) -> Iterator[RerunTask]:
    from .records import replay_kwargs

    for i in ids:
        with db.reads.snapshot() as r:
            e = r.one("SELECT id, scan_id, signature_space, config, fit_kwargs, params, "
                      "signature, eof, versions FROM experiments WHERE id = :id", {"id": i})
            if e is None:  # deleted meanwhile
                continue
            scan = r.one("SELECT id, points, n_points, dim, points_codec FROM scans "
                         "WHERE id = :id", {"id": e["scan_id"]})
        assert scan is not None
        pts = decompress_points(scan["points"], scan["n_points"], scan["dim"],
                                scan["points_codec"])
        yield RerunTask(
            fit_id=i, scan_id=scan["id"], space=e["signature_space"], points=pts,
            kwargs=replay_kwargs(e["config"], e["fit_kwargs"]),
            old={"params": e["params"], "signature": signature_array(e["signature"]),
                 "eof": e["eof"], "versions": dict(e["versions"] or {})}, core=db.core)


def rerun_tasks(db: ShapeDB, *, fit_id: int | None = None,
                all_fits: bool = False) -> Iterator[RerunTask]:
    """The reruns :func:`rerun` executes, each read in its own short read transaction."""
    yield from _tasks(db, _rerun_ids(db, fit_id=fit_id, all_fits=all_fits))


def rerun_fit(task: RerunTask) -> FitRecord:
    """Stage 2: the fit itself (no database; may run in a child process)."""
    from .records import load_core, run_fit

    return run_fit(load_core(task.core), task.points, kwargs=task.kwargs, key=None,
                   space=task.space)


def store_rerun(db: ShapeDB, task: RerunTask, rec: FitRecord) -> dict[str, Any]:
    """Stage 3: compare ``rec`` with the original and store it in one short write
    transaction (the caller saves the index files); returns the rerun's report row."""
    from .db import write_session
    from .models import Experiment

    report = compare_rerun(task.old, rec)
    rec.metrics["rerun"] = {"of": task.fit_id, **report}
    with write_session(db.engine) as s:
        if s.get(Experiment, task.fit_id) is None:  # deleted while it was refitted
            raise NotFound(f"no fit with id {task.fit_id} (deleted during its rerun)")
        new = rec.to_experiment(scan_id=task.scan_id, rerun_of=task.fit_id)
        s.add(new)
        bump_state(s, space=rec.signature_space, dim=rec.signature_dim,
                   version=rec.signature_version)
        s.flush()
        new_id = new.id
    db.index.touch([rec.signature_space])
    return {"fit_id": task.fit_id, "new_fit_id": new_id, **report}


def rerun(
    db: ShapeDB, *, fit_id: int | None = None, all_fits: bool = False,
    progress: ProgressArg = None, timeout_s: float | None = None,
) -> list[dict[str, Any]]:
    """Re-execute stored experiments from the stored points and resolved recipe.

    The rerun calls ``core.fit(points, **config)`` with the stored ``config`` (the resolved
    recipe, see :func:`index.records.replay_kwargs`), so every choice the original fit's
    pipeline made is replayed.  Each rerun is stored as a new experiment with ``rerun_of``
    set and its report in ``metrics["rerun"]``.  Each fit runs outside any transaction
    (:func:`rerun_tasks` reads, :func:`rerun_fit` fits, :func:`store_rerun` writes), so a
    long rerun holds no database lock.

    ``progress`` is called as ``progress(done, total, report)`` after each rerun is stored
    (``None``: a bar on an interactive standard error; ``True``, ``False``: a bar or
    nothing; see :mod:`index.progress`).

    Each fit runs in a fit worker (:class:`index.isolated.IsolatedFits`, one at a time, as
    the server's fits) that is killed after ``timeout_s`` seconds (default
    ``db.settings.fit_timeout_s``, i.e. ``SHAPELIB_FIT_TIMEOUT_S``).

    Raises
    ------
    FitTimeLimit
        A fit ran past ``timeout_s``: nothing is stored for it, the reruns before it stay
        stored (the message says how many), the ones after it are not run.

    Returns
    -------
    list of dict
        Per rerun: ``fit_id``, ``new_fit_id``, ``match`` (every parameter and signature
        entry within ``DEFAULTS.rerun_atol + DEFAULTS.rerun_rtol * |value|``), ``identical``
        (bit for bit), ``max_param_diff``, ``max_signature_diff``, ``eof_diff`` and
        ``differences``: what differs, in words (values, provenance such as versions or
        kernels), empty for an identical rerun.
    """
    if (fit_id is None) == (not all_fits):
        raise BadRequest("give either fit_id or all_fits=True")
    from .isolated import IsolatedFits

    report_fn = resolve(progress, "rerun")
    ids = _rerun_ids(db, fit_id=fit_id, all_fits=all_fits)
    limit = db.settings.fit_timeout_s if timeout_s is None else float(timeout_s)
    out: list[dict[str, Any]] = []
    fits = IsolatedFits(slots=1, timeout_s=limit)
    try:
        with reporting(report_fn, len(ids)) as step:
            for t in _tasks(db, ids):
                try:
                    rec = fits.run(rerun_fit, t, core=t.core)
                except FitTimeLimit:
                    raise FitTimeLimit(
                        f"the rerun of fit {t.fit_id} ran past the time limit of {limit:g} s "
                        f"(SHAPELIB_FIT_TIMEOUT_S) and was stopped; nothing was stored for it "
                        f"({len(out)} earlier rerun(s) stored)") from None
                try:
                    row = store_rerun(db, t, rec)
                except NotFound:
                    if not all_fits:
                        raise
                    continue  # --all: a fit deleted meanwhile is skipped
                out.append(row)
                step(row)
    finally:
        fits.close()
    db.index.save()
    return out


def compare_rerun(old: dict[str, Any], rec: Any) -> dict[str, Any]:
    """The rerun report of a new record ``rec`` against the stored ``old`` fit
    (``params``, ``signature``, ``eof``, ``versions``); see :func:`rerun`."""
    pa, pb = np.array(_leaves(old["params"]) or []), np.array(_leaves(rec.params) or [])
    sa = old["signature"].astype(np.float64)
    sb = signature_array(rec.signature).astype(np.float64)
    dp, okp = _max_diff(pa, pb)
    ds, oks = _max_diff(sa, sb)
    identical = (pa.shape == pb.shape and bool(np.array_equal(pa, pb))
                 and sa.shape == sb.shape and bool(np.array_equal(sa, sb)))
    differences: list[str] = []
    if not identical:
        tol = f"tolerance {DEFAULTS.rerun_atol:g} + {DEFAULTS.rerun_rtol:g} x |value|"
        differences.append(f"parameters differ by up to {dp:.3g}, signature by up to "
                           f"{ds:.3g} ({tol}: {'within' if okp and oks else 'exceeded'})")
        new_v = rec.versions or {}
        for k in sorted(set(old["versions"]) | set(new_v)):
            if k not in ("platform",) and old["versions"].get(k) != new_v.get(k):
                differences.append(f"{k}: {old['versions'].get(k)!r} then, "
                                   f"{new_v.get(k)!r} now")
    return {"match": okp and oks, "identical": identical, "max_param_diff": dp,
            "max_signature_diff": ds,
            "eof_diff": None if old["eof"] is None or rec.eof is None
            else abs(rec.eof - old["eof"]), "differences": differences}


def delete_specimen(db: ShapeDB, *, specimen_id: int | None = None,
                    name: str | None = None) -> dict[str, Any]:
    """Delete a specimen, its scans and fits (one transaction), then its vectors."""
    if (specimen_id is None) == (name is None):
        raise BadRequest("give exactly one of specimen_id or name")
    from sqlalchemy import delete, func, select

    from .db import write_session
    from .models import Experiment, Scan, Specimen

    with write_session(db.engine) as s:
        spec = (s.get(Specimen, int(specimen_id)) if specimen_id is not None
                else s.scalar(select(Specimen).where(Specimen.name == name)))
        if spec is None:
            raise NotFound(f"no specimen {specimen_id if name is None else repr(name)}")
        rows = s.execute(select(Experiment.id, Experiment.signature_space)
                         .join(Scan, Experiment.scan_id == Scan.id)
                         .where(Scan.specimen_id == spec.id)).all()
        n_scans = s.scalar(select(func.count()).select_from(Scan)
                           .where(Scan.specimen_id == spec.id))
        per_space = Counter(r.signature_space for r in rows)
        for sp, n in per_space.items():
            bump_state(s, space=sp, dim=0, version=0, deleted=True, count=n)
        fit_ids = [r.id for r in rows]
        # Children first: do not rely on the backend's ON DELETE CASCADE being enabled.
        scan_ids = select(Scan.id).where(Scan.specimen_id == spec.id)
        s.execute(delete(Experiment).where(Experiment.scan_id.in_(scan_ids),
                                           Experiment.rerun_of.is_not(None)))
        s.execute(delete(Experiment).where(Experiment.scan_id.in_(scan_ids)))
        s.execute(delete(Scan).where(Scan.specimen_id == spec.id))
        s.execute(delete(Specimen).where(Specimen.id == spec.id))
        out = {"specimen_id": spec.id, "name": spec.name, "scans": int(n_scans or 0),
               "fits": len(fit_ids), "fit_ids": sorted(fit_ids)}
    db.index.touch(per_space)
    db.index.save()
    return out


def delete_fit(db: ShapeDB, *, fit_id: int) -> dict[str, Any]:
    """Delete one fit and the reruns of it (one transaction), then their vectors."""
    from sqlalchemy import delete, select

    from .db import write_session
    from .models import Experiment, Scan

    with write_session(db.engine) as s:
        exp = s.get(Experiment, int(fit_id))
        if exp is None:
            raise NotFound(f"no fit with id {fit_id}")
        rows = s.execute(select(Experiment.id, Experiment.signature_space).where(
            (Experiment.id == exp.id) | (Experiment.rerun_of == exp.id))).all()
        per_space = Counter(r.signature_space for r in rows)
        for sp, n in per_space.items():
            bump_state(s, space=sp, dim=0, version=0, deleted=True, count=n)
        s.execute(delete(Experiment).where(Experiment.rerun_of == exp.id))
        s.execute(delete(Experiment).where(Experiment.id == exp.id))
        out = {"fit_id": int(fit_id), "fit_ids": sorted(r.id for r in rows),
               "specimen_id": None, "fits": len(rows)}
        out["specimen_id"] = s.scalar(select(Scan.specimen_id).where(Scan.id == exp.scan_id))
    db.index.touch(per_space)
    db.index.save()
    return out


def measure_recall(vi: VectorIndex, ids: np.ndarray, vecs: np.ndarray, *,
                   k: int = DEFAULTS.recall_k, n_queries: int = DEFAULTS.recall_queries,
                   seed: int = 0) -> float:
    """recall@k of ``vi`` against exact search, stored vectors used as queries."""
    if len(ids) == 0:
        return 1.0
    rng = np.random.default_rng(seed)
    k = min(k, len(ids))
    pick = rng.choice(len(ids), size=min(n_queries, len(ids)), replace=False)
    import faiss  # on use: the CLI loads FAISS only for commands that search

    exact = faiss.IndexFlatL2(vi.dim)
    exact.add(np.ascontiguousarray(vecs, np.float32))
    _, ie = exact.search(np.ascontiguousarray(vecs[pick], np.float32), k)
    _, ia = vi.search(vecs[pick], k)
    truth = ids[ie]
    hits = sum(len(set(a.tolist()) & set(t.tolist())) for a, t in zip(ia, truth, strict=True))
    return hits / float(truth.size)


def reindex(db: ShapeDB, *, space: str | None = None, index_type: str | None = None,
            options: dict[str, Any] | None = None,
            progress: ProgressArg = None) -> list[dict[str, Any]]:
    """Rebuild the index of ``space`` (or all) from SQL; optionally switch its type.

    Returns one report per space with the recall@10 of the new index against exact search,
    the concrete ``index_type`` built and the ``configured`` type (``auto`` or pinned).
    ``progress`` is called as ``progress(done, total, row)`` after each space is rebuilt
    (``None``: a bar on an interactive standard error; see :mod:`index.progress`).
    """
    report_fn = resolve(progress, "reindex")
    names = [st.space for st in db.index.spaces()]
    if space is not None and space not in names:
        raise NotFound(f"no fits in signature space {space!r}")
    out: list[dict[str, Any]] = []
    todo = [space] if space else names
    with reporting(report_fn, len(todo)) as step:
        for sp in todo:
            out.append(_reindex_one(db, sp, index_type=index_type, options=options))
            step(out[-1])
    configured_now = {st.space: st.index_type for st in db.index.spaces()}
    for row in out:
        row["configured"] = configured_now.get(str(row["space"]), "auto")
    db.index.save(sync=False)
    if db.index.files is not None and space is None:
        for orphan in set(db.index.files.spaces_on_disk()) - set(names):
            db.index.files.remove(orphan)
    return out


def _reindex_one(db: ShapeDB, sp: str, *, index_type: str | None,
                 options: dict[str, Any] | None) -> dict[str, Any]:
    """Rebuild the index of the space ``sp``; its report row (without ``configured``)."""
    t0 = time.perf_counter()
    vi = db.index.rebuild(sp, index_type=index_type, options=options)
    build_s = time.perf_counter() - t0
    ids, vecs = _vectors(db.reads, sp, vi.dim)
    recall = 1.0 if vi.index_type == "flat" else measure_recall(vi, ids, vecs)
    return {"space": sp, "count": vi.count, "index_type": vi.index_type,
            "index_options": vi.options, "recall_at_10": recall, "build_s": build_s}


def check(db: ShapeDB, *, deep: bool = True) -> dict[str, Any]:
    """Check SQL integrity and that every index agrees exactly with SQL.

    The indexes are synced first (what that did is listed under ``repaired``; it is the normal
    recovery after a crash, not a problem).  ``deep`` also re-hashes every stored point array
    and compares every indexed vector with its stored signature.

    Returns
    -------
    dict
        ``{"ok": bool, "problems": [str], "repaired": [str], "counts": {...}}``.
    """
    problems: list[str] = []
    repaired: list[str] = []
    with db.reads.snapshot() as r:
        problems += _schema_problems(db, r)
        counts, states = _check_rows(r, problems, deep=deep)
    for sp, st in sorted(states.items()):
        try:
            vi = db.index.get(sp, actions=repaired)
        except IndexCorrupt as exc:
            problems.append(f"index {sp}: {exc}")
            continue
        ids, vecs = _vectors(db.reads, sp, st.dim)
        have = np.sort(vi.ids())
        if not np.array_equal(have, ids):
            problems.append(f"index {sp}: ids differ from SQL "
                            f"({len(np.setdiff1d(ids, have))} missing, "
                            f"{len(np.setdiff1d(have, ids))} extra)")
        elif deep and vi.index_type in ("flat", "hnsw") and len(ids):
            if not np.array_equal(vi.reconstruct(ids), vecs):
                problems.append(f"index {sp}: vectors differ from stored signatures")
    db.index.mark_all_dirty()
    db.index.save()
    if db.index.files is not None and db.index.files.read_only:
        for sp in sorted(states):  # unreadable files are problems; stale ones cannot be saved
            try:
                db.index.files.load(sp)
            except IndexCorrupt as exc:
                problems.append(f"index file {sp}: {exc}")
    elif db.index.files is not None:
        for sp, st in sorted(states.items()):
            try:
                disk = db.index.files.load(sp)
            except IndexCorrupt as exc:
                problems.append(f"index file {sp}: {exc}")
                continue
            if disk is None or disk.count != counts_of(db, sp) or disk.state_uid != st.uid:
                problems.append(f"index file {sp}: not in step with SQL after saving")
        for orphan in sorted(set(db.index.files.spaces_on_disk()) - set(states)):
            problems.append(f"index file {orphan}: no such space in SQL (run reindex)")
    return {"ok": not problems, "problems": problems, "repaired": repaired, "counts": counts,
            "read_only": bool(db.read_only or (db.index.files is not None
                                               and db.index.files.read_only))}


def counts_of(db: ShapeDB, space: str) -> int:
    """Number of fits stored in ``space``."""
    return int(db.reads.scalar("SELECT count(*) FROM experiments WHERE signature_space = "
                               ":space", {"space": space}) or 0)


def _schema_problems(db: ShapeDB, r: Reads) -> list[str]:
    """The schema is at head and, statement for statement or as Alembic compares it, the
    models' (see :mod:`index.schema`)."""
    rev = stored_revision(r)  # one row, no Alembic (HEAD_REVISION is tested)
    if rev != HEAD_REVISION:
        return [f"schema at {rev}, not {HEAD_REVISION}"]
    if r.dialect == "sqlite" and sqlite_schema_is_head(r):
        return []
    from .migrate import schema_diff  # SQLAlchemy, and Alembic unless the models match

    diff = schema_diff(db.engine)
    return [f"schema differs from the models: {diff[:3]}"] if diff else []


def _check_rows(r: Reads, problems: list[str], *, deep: bool
                ) -> tuple[dict[str, int], dict[str, Any]]:
    """Append the problems of the rows to ``problems``; the row counts and the index states
    by space."""
    if r.dialect == "sqlite":
        res = r.column("PRAGMA quick_check")
        if res != ["ok"]:
            problems.append(f"sqlite quick_check: {res[:3]}")
        fk = r.tuples("PRAGMA foreign_key_check")
        if fk:
            problems.append(f"{len(fk)} rows violate foreign keys, e.g. {tuple(fk[0])}")
    counts = {name: int(r.scalar(f"SELECT count(*) FROM {table}") or 0)
              for name, table in (("specimens", "specimens"), ("scans", "scans"),
                                  ("fits", "experiments"))}
    by_space = {st.space: st for st in states(r)}
    n = r.scalar("SELECT count(*) FROM specimens sp WHERE NOT EXISTS "
                 "(SELECT s.id FROM scans s WHERE s.specimen_id = sp.id)")
    if n:
        problems.append(f"{n} specimens have no scans")
    n = r.scalar("SELECT count(*) FROM scans s WHERE NOT EXISTS "
                 "(SELECT e.id FROM experiments e WHERE e.scan_id = s.id)")
    if n:
        problems.append(f"{n} scans have no fits")
    for row in r.all("SELECT id, signature_space, signature_dim, signature, status "
                     "FROM experiments"):
        eid, sp, sdim, status = (row["id"], row["signature_space"], row["signature_dim"],
                                 row["status"])
        st = by_space.get(sp)
        v = signature_array(row["signature"])
        if st is None:
            problems.append(f"fit {eid}: signature space {sp!r} has no index state")
        elif v.size != sdim or sdim != st.dim:
            problems.append(f"fit {eid}: signature length {v.size}, space has {st.dim}")
        elif not np.all(np.isfinite(v)):
            problems.append(f"fit {eid}: signature is not finite")
        if status not in STATUSES:
            problems.append(f"fit {eid}: unknown status {status!r}")
    if deep:
        for row in r.all("SELECT id, sha256, points, n_points, dim, points_codec FROM scans"):
            try:
                ok = points_sha256(decompress_points(row["points"], row["n_points"],
                                                     row["dim"], row["points_codec"])
                                   ) == row["sha256"]
            except (StoreError, ValueError, OSError) as exc:
                problems.append(f"scan {row['id']}: points unreadable ({exc})")
                continue
            if not ok:
                problems.append(f"scan {row['id']}: points do not match their SHA-256")
    return counts, by_space
