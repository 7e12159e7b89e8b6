"""Read-only views of the store: fit summaries, full fit records, specimens, scans, spaces."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import func, select

from .codec import decompress_points, signature_array
from .db import read_session
from .defaults import DEFAULTS
from .errors import BadRequest, NotFound
from .models import Experiment, IndexState, Scan, Specimen

if TYPE_CHECKING:
    from .store import ShapeDB

MAX_PAGE = DEFAULTS.max_page


def iso(t: datetime | None) -> str | None:
    """ISO 8601 in UTC (SQLite hands back naive datetimes, which are UTC here)."""
    if t is None:
        return None
    return (t if t.tzinfo else t.replace(tzinfo=UTC)).astimezone(UTC).isoformat()


def fit_summary(e: Experiment, scan: Scan, spec: Specimen) -> dict[str, Any]:
    """Short JSON-ready description of a fit."""
    return {"fit_id": e.id, "specimen_id": spec.id, "name": spec.name, "label": spec.label,
            "scan_id": scan.id, "source": scan.source_name, "model": e.model,
            "signature_space": e.signature_space, "status": e.status, "eof": e.eof,
            "runtime_s": e.runtime_s, "rerun_of": e.rerun_of, "created_at": iso(e.created_at)}


def list_fits(db: ShapeDB, *, label: str | None = None, space: str | None = None,
              specimen_id: int | None = None, after: int | None = None,
              limit: int | None = None, all_fits: bool = False) -> list[dict[str, Any]]:
    """Fits ordered by id, optionally filtered; ``after``/``limit`` page through them.

    One fit per specimen, its *current* one, unless ``all_fits``: the newest of its fits
    (of ``space`` when given), so after a rerun the rerun stands for the specimen; the
    history is in ``all_fits`` and in :func:`get_fit`'s ``reruns``.
    """
    stmt = (select(Experiment, Scan, Specimen).join(Scan, Experiment.scan_id == Scan.id)
            .join(Specimen, Scan.specimen_id == Specimen.id).order_by(Experiment.id))
    if not all_fits:
        current = (select(func.max(Experiment.id)).join(Scan, Experiment.scan_id == Scan.id)
                   .group_by(Scan.specimen_id))
        if space is not None:
            current = current.where(Experiment.signature_space == space)
        stmt = stmt.where(Experiment.id.in_(current))
    if label is not None:
        stmt = stmt.where(Specimen.label == label)
    if space is not None:
        stmt = stmt.where(Experiment.signature_space == space)
    if specimen_id is not None:
        stmt = stmt.where(Specimen.id == specimen_id)
    if after is not None:
        stmt = stmt.where(Experiment.id > after)
    if limit is not None:
        stmt = stmt.limit(limit)
    with read_session(db.engine) as s:
        return [fit_summary(e, sc, sp) for e, sc, sp in s.execute(stmt).all()]


def get_fit(db: ShapeDB, *, fit_id: int) -> dict[str, Any]:
    """Everything about one fit: result, config, provenance, scan and specimen."""
    with read_session(db.engine) as s:
        e = s.get(Experiment, int(fit_id))
        if e is None:
            raise NotFound(f"no fit with id {fit_id}")
        scan = s.get(Scan, e.scan_id)
        assert scan is not None
        spec = s.get(Specimen, scan.specimen_id)
        assert spec is not None
        rerun_rows = list(s.scalars(select(Experiment).where(Experiment.rerun_of == e.id)
                                    .order_by(Experiment.id)))
        reruns = [r.id for r in rerun_rows]
        history = [{"fit_id": r.id, "created_at": iso(r.created_at), **_rerun_report(e, r)}
                   for r in rerun_rows]
        return {
            **fit_summary(e, scan, spec),
            "uid": e.uid, "success": e.success, "message": e.message, "nfev": e.nfev,
            "params": e.params, "metrics": e.metrics, "fit_kwargs": e.fit_kwargs,
            "config": e.config, "seed": e.seed, "versions": e.versions, "host": e.host,
            "started_at": iso(e.started_at), "finished_at": iso(e.finished_at),
            "signature": signature_array(e.signature).tolist(),
            "signature_version": e.signature_version, "signature_dim": e.signature_dim,
            "reruns": reruns, "rerun_history": history,
            "rerun_report": (e.metrics or {}).get("rerun"),
            "scan": {"id": scan.id, "sha256": scan.sha256, "n_points": scan.n_points,
                     "dim": scan.dim, "source_name": scan.source_name,
                     "source_format": scan.source_format, "sampling": scan.sampling,
                     "info": scan.info, "points_codec": scan.points_codec,
                     "created_at": iso(scan.created_at)},
            "specimen": {"id": spec.id, "name": spec.name, "label": spec.label,
                         "meta": spec.meta, "created_at": iso(spec.created_at)},
        }


def _rerun_report(orig: Experiment, rerun: Experiment) -> dict[str, Any]:
    """``match``, ``identical``, differences... of ``rerun`` against ``orig``: the report
    stored with the rerun (its ``metrics["rerun"]``), or computed now for older reruns."""
    stored = (rerun.metrics or {}).get("rerun")
    if isinstance(stored, dict) and "match" in stored:
        return {k: v for k, v in stored.items() if k != "of"}
    from types import SimpleNamespace

    from .maintenance import compare_rerun

    old = {"params": orig.params, "signature": signature_array(orig.signature),
           "eof": orig.eof, "versions": dict(orig.versions or {})}
    return compare_rerun(old, SimpleNamespace(params=rerun.params, signature=rerun.signature,
                                              eof=rerun.eof, versions=rerun.versions))


def list_specimens(db: ShapeDB, *, label: str | None = None, after: int | None = None,
                   limit: int = 100) -> dict[str, Any]:
    """One keyset page of specimens ordered by id.

    Returns
    -------
    dict
        ``{"specimens": [...], "next_after": id or None}``; pass ``next_after`` as ``after``
        to get the next page.
    """
    if not 1 <= limit <= MAX_PAGE:
        raise BadRequest(f"limit must be between 1 and {MAX_PAGE}, got {limit}")
    n_fits = (select(func.count(Experiment.id)).join(Scan, Experiment.scan_id == Scan.id)
              .where(Scan.specimen_id == Specimen.id).scalar_subquery())
    stmt = select(Specimen, n_fits).order_by(Specimen.id).limit(limit + 1)
    if label is not None:
        stmt = stmt.where(Specimen.label == label)
    if after is not None:
        stmt = stmt.where(Specimen.id > after)
    with read_session(db.engine) as s:
        rows = s.execute(stmt).all()
    page = [{"id": sp.id, "name": sp.name, "label": sp.label, "meta": sp.meta,
             "created_at": iso(sp.created_at), "n_fits": n} for sp, n in rows[:limit]]
    return {"specimens": page, "next_after": page[-1]["id"] if len(rows) > limit else None}


def get_specimen(db: ShapeDB, *, specimen_id: int) -> dict[str, Any]:
    """One specimen with its scans (without points) and the summaries of its fits."""
    with read_session(db.engine) as s:
        sp = s.get(Specimen, int(specimen_id))
        if sp is None:
            raise NotFound(f"no specimen with id {specimen_id}")
        scans = [{"id": sc.id, "sha256": sc.sha256, "n_points": sc.n_points, "dim": sc.dim,
                  "source_name": sc.source_name, "source_format": sc.source_format,
                  "sampling": sc.sampling, "created_at": iso(sc.created_at)}
                 for sc in s.scalars(select(Scan).where(Scan.specimen_id == sp.id)
                                     .order_by(Scan.id))]
        out = {"id": sp.id, "name": sp.name, "label": sp.label, "meta": sp.meta,
               "created_at": iso(sp.created_at), "scans": scans}
    out["fits"] = list_fits(db, specimen_id=int(specimen_id), all_fits=True)
    return out


def specimen_label(db: ShapeDB, *, name: str) -> tuple[bool, str | None]:
    """``(exists, label)`` of the specimen called ``name``."""
    with db.engine.connect() as c:
        row = c.execute(select(Specimen.label).where(Specimen.name == name)).first()
    return (False, None) if row is None else (True, row.label)


def scan_points(db: ShapeDB, *, scan_id: int) -> np.ndarray:
    """The stored points ``(n, d)`` float64 of a scan, exactly as fitted."""
    with read_session(db.engine) as s:
        sc = s.get(Scan, int(scan_id))
        if sc is None:
            raise NotFound(f"no scan with id {scan_id}")
        return decompress_points(sc.points, sc.n_points, sc.dim, sc.points_codec)


def count_fits(db: ShapeDB) -> int:
    """Number of stored fits (all spaces)."""
    with db.engine.connect() as c:
        return int(c.execute(select(func.count()).select_from(Experiment)).scalar() or 0)


def spaces(db: ShapeDB) -> list[dict[str, Any]]:
    """Signature spaces with stored fits."""
    with read_session(db.engine) as s:
        counts = dict(s.execute(select(Experiment.signature_space, func.count())
                                .group_by(Experiment.signature_space)).all())
        return [{"space": st.space, "dim": st.dim, "version": st.version,
                 "count": counts.get(st.space, 0), "index_type": st.index_type,
                 "index_options": st.index_options}
                for st in s.scalars(select(IndexState).order_by(IndexState.space))]
