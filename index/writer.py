"""The ingest writer: prepared fits stored one specimen per short write transaction.

Fits are made elsewhere (in this process, worker processes or Dask, :mod:`index.executors`);
:func:`write_stream` stores them in input order as they come, with prebuilt Core statements,
and keeps the vector indexes in step (:class:`~index.sync.IndexManager`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import BadRequest, Conflict, ReadOnlyStorage, StorageFull, StoreError
from .names import check_name

if TYPE_CHECKING:
    from sqlalchemy import CursorResult
    from sqlalchemy.exc import OperationalError
    from sqlalchemy.orm import Session

    from .store import ShapeDB
    from .worker import Prepared


@cache
def _statements() -> dict[str, Any]:
    """Statements of the ingest writer, built once (values are bound per call)."""
    from sqlalchemy import bindparam, select

    from .models import Experiment, IndexState, Scan, Specimen

    return {
        "scan_by_sha": (select(Scan.id, Scan.specimen_id, Specimen.name)
                        .join(Specimen, Scan.specimen_id == Specimen.id)
                        .where(Scan.sha256 == bindparam("sha"))),
        "specimen_by_name": select(Specimen.id, Specimen.label).where(
            Specimen.name == bindparam("name")),
        "keys_of_scan": select(Experiment.dedup_key, Experiment.id).where(
            Experiment.scan_id == bindparam("scan_id"), Experiment.dedup_key.is_not(None)),
        "space_dim": select(IndexState.dim).where(IndexState.space == bindparam("space")),
    }


def write_stream(db: ShapeDB, stream: Iterator[tuple[Prepared, str]], *,
                  labels: Sequence[str | None], metas: Sequence[dict[str, Any] | None],
                  save_every: int, step: Callable[[dict[str, Any]], None]
                  ) -> dict[str, Any]:
    items: list[dict[str, Any]] = []
    n_errors = len(db.index.errors)
    since_save = 0
    # ``prepared`` yields in input order, so labels and metadata pair up by position
    for (prep, name), label, meta in zip(stream, labels, metas, strict=True):
        try:
            item = store_one(db, prep, name=name, label=label, meta=meta)
        except (StorageFull, ReadOnlyStorage) as exc:
            db.index.save()
            stored = sum(i["status"] == "stored" for i in items)
            raise type(exc)(f"{exc} ({stored} specimen(s) of this batch were stored "
                            "before it, each reported as it was committed)") from None
        items.append(item)
        if item["status"] == "stored":
            since_save += 1
            if save_every and since_save >= save_every:
                db.index.save()
                since_save = 0
        step(item)
    if save_every:  # 0: the caller saves
        db.index.save()
    counts = {s: sum(i["status"] == s for i in items) for s in ("stored", "exists", "failed")}
    return {"items": items, **counts,
            "fit_ids": [f for i in items for f in i["fit_ids"]],
            "warnings": db.index.errors[n_errors:]}

def store_one(db: ShapeDB, prep: Prepared, *, name: str, label: str | None,
           meta: dict[str, Any] | None) -> dict[str, Any]:
    item: dict[str, Any] = {"path": prep.task.path, "name": name, "status": "failed",
                            "fit_ids": [], "specimen_id": None, "scan_id": None,
                            "error": prep.error}
    if prep.error is not None or prep.points is None:
        return item
    try:  # names from file stems meet the rule here, one failed item each
        name = item["name"] = check_name(name)
    except BadRequest as exc:
        item["error"] = str(exc)
        return item
    from sqlalchemy.exc import IntegrityError, OperationalError

    from .db import write_session

    for attempt in range(3):
        try:
            with write_session(db.engine) as s:
                write_one(s, prep, item, name=name, label=label, meta=meta)
            break
        except OperationalError as exc:
            raise storage_error(exc) from None
        except IntegrityError:
            # Another process stored the same specimen/scan/fit meanwhile: look again.
            if attempt == 2:
                raise
            item.update(status="failed", fit_ids=[])
        except StoreError as exc:
            item.update(status="failed", fit_ids=[], error=str(exc))
            return item
    db.index.touch({r.signature_space for r in prep.records})
    return item

def write_one(s: Session, prep: Prepared, item: dict[str, Any], *, name: str,
           label: str | None, meta: dict[str, Any] | None) -> None:
    """Store one prepared input in the session's transaction, with prebuilt Core
    statements on its connection (the ORM's unit of work and statement building cost
    more than the SQL itself here, for rows that are only ever inserted)."""
    from sqlalchemy import insert

    from .codec import POINTS_CODEC, compress_points
    from .models import Experiment, Scan, Specimen
    from .sync import bump_states

    st = _statements()
    assert prep.points is not None
    pts = prep.points
    c = s.connection()
    scan = c.execute(st["scan_by_sha"], {"sha": prep.sha256}).first()
    if scan is None:
        spec = c.execute(st["specimen_by_name"], {"name": name}).first()
        if spec is None:
            spec_id = _new_id(c.execute(insert(Specimen), {
                "name": name, "label": label, "meta": dict(meta or {})}))
        elif label is not None and spec.label != label:
            raise Conflict(f"specimen {name!r} exists with label {spec.label!r}, "
                           f"not {label!r}")
        else:
            spec_id = spec.id
        info = prep.info
        scan_id = _new_id(c.execute(insert(Scan), {
            "specimen_id": spec_id, "sha256": prep.sha256, "n_points": int(pts.shape[0]),
            "dim": int(pts.shape[1]),
            "source_name": _source_name(info.get("source") or prep.task.path),
            "source_format": info.get("format"), "sampling": prep.sampling, "info": info,
            "points_codec": POINTS_CODEC, "points": prep.blob or compress_points(pts)}))
        spec_name = name
    else:
        scan_id, spec_id, spec_name = scan
    existing = dict(c.execute(st["keys_of_scan"], {"scan_id": scan_id}).all())
    new: list[int] = []
    changes: dict[str, tuple[int, int, int]] = {}
    for rec in prep.records:
        if rec.dedup_key in existing:
            continue
        sp = rec.signature_space
        if sp not in changes:
            dim = c.scalar(st["space_dim"], {"space": sp})
            if dim is not None and dim != rec.signature_dim:
                raise Conflict(f"signature space {sp!r} has dimension {dim}, this fit "
                               f"gives {rec.signature_dim}")
            changes[sp] = (rec.signature_dim, rec.signature_version, 0)
        elif changes[sp][0] != rec.signature_dim:
            raise Conflict(f"signature space {sp!r} has dimension {changes[sp][0]}, "
                           f"this fit gives {rec.signature_dim}")
        new.append(_new_id(c.execute(insert(Experiment), rec.row(scan_id=scan_id))))
        d, v, n = changes[sp]
        changes[sp] = (d, v, n + 1)
    bump_states(c, changes)
    ids = new + [existing[k] for k in prep.keys if k in existing]
    item.update(status="stored" if new else "exists", fit_ids=sorted(set(ids)),
                specimen_id=spec_id, scan_id=scan_id, error=None, name=spec_name)


def storage_error(exc: OperationalError) -> StoreError:
    """The store's error for a failed write: a full disk or a read-only database get their
    own class (507 both over HTTP); anything else is re-raised as it is."""
    msg = str(exc.orig).splitlines()[0] if exc.orig is not None else str(exc)
    low = msg.lower()
    if "disk is full" in low or "database or disk is full" in low or "no space" in low:
        return StorageFull(f"the database's disk is full: {msg}; nothing more was written")
    if "readonly" in low or "read-only" in low:
        return ReadOnlyStorage(f"the database cannot be written: {msg}")
    raise exc


def _new_id(res: CursorResult[Any]) -> int:
    """Primary key of the row a Core ``INSERT`` just wrote."""
    key = res.inserted_primary_key
    assert key is not None
    return int(key[0])


def _source_name(src: Any) -> str | None:
    return None if src is None else Path(str(src)).name
