"""Export and import as JSON lines, with points and provenance; the round trip is exact.

One line per specimen::

    {"format": "shapelib-export-v1",
     "specimen": {"id", "name", "label", "meta", "created_at"},
     "scans": [{"id", "sha256", "n_points", "dim", "source_name", "source_format", "sampling",
                "info", "created_at", "points": [[x, y, z], ...],
                "fits": [{"id", "uid", "rerun_of", "rerun_of_uid", "model", ...,
                          "signature": [...]}]}]}

Floats are written with Python's shortest round-trip repr, so float64 points and float32
signatures come back bit for bit; fits are identified by ``uid`` across databases, so an
import is idempotent and ``export(import(export(db)))`` equals ``export(db)``.

Ids: an import keeps every exported id that is free in the target database (all of them in
an empty one, so ids and ``rerun_of`` links round-trip exactly); a row whose id is taken gets
a new one, and the mapping is returned (``id_map``) and stored in ``imported_ids``.  Files
written before ids were exported (no ``"id"``) get new ids.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import uuid
from collections import Counter
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from sqlalchemy import select, text
from sqlalchemy.orm import Session

from .catalog import iso
from .codec import (
    POINTS_CODEC,
    canonical_points,
    compress_points,
    decompress_points,
    points_sha256,
    signature_array,
    signature_bytes,
)
from .db import write_session
from .errors import BadRequest, Conflict
from .models import Experiment, ImportedId, IndexState, Scan, Specimen
from .sync import bump_state

if TYPE_CHECKING:
    from .store import ShapeDB

FORMAT = "shapelib-export-v1"
_FIT_FIELDS = ("model", "dedup_key", "fit_kwargs", "config", "seed", "versions", "host",
               "runtime_s", "nfev", "status", "success", "message", "params", "eof", "metrics",
               "signature_space", "signature_version", "signature_dim")
_TIMES = ("started_at", "finished_at", "created_at")


def export(
    db: ShapeDB, *, path: str | os.PathLike[str], label: str | None = None
) -> dict[str, Any]:
    """Write every specimen (or those with ``label``) to ``path``; return counts.

    The file appears complete or not at all: it is written to a temporary file next to
    ``path`` (``.<name>.*.tmp``), fsynced and renamed over ``path``; a killed export leaves at
    most that hidden temporary file and any previous ``path`` untouched.
    """
    n = Counter[str]()
    target = Path(path)
    if not target.parent.is_dir():
        raise BadRequest(f"directory of {os.fspath(path)} does not exist")
    with _atomic_text(target) as f, db.reads.snapshot() as r:
        specs = r.all("SELECT * FROM specimens"
                      + (" WHERE label = :label" if label is not None else "") + " ORDER BY id",
                      {"label": label} if label is not None else {})
        for spec in specs:
            scans = []
            for scan in r.all("SELECT * FROM scans WHERE specimen_id = :id ORDER BY id",
                              {"id": spec["id"]}):
                exps = r.all("SELECT * FROM experiments WHERE scan_id = :id ORDER BY id",
                             {"id": scan["id"]})
                uid_of = {e["id"]: e["uid"] for e in exps}
                fits = []
                for e in exps:
                    d = {k: e[k] for k in _FIT_FIELDS}
                    d.update({k: iso(e[k]) for k in _TIMES})
                    d["id"], d["uid"], d["rerun_of"] = e["id"], e["uid"], e["rerun_of"]
                    d["rerun_of_uid"] = uid_of.get(e["rerun_of"]) if e["rerun_of"] else None
                    d["signature"] = signature_array(e["signature"]).tolist()
                    fits.append(d)
                pts = decompress_points(scan["points"], scan["n_points"], scan["dim"],
                                        scan["points_codec"])
                scans.append({
                    "id": scan["id"], "sha256": scan["sha256"], "n_points": scan["n_points"],
                    "dim": scan["dim"],
                    "source_name": scan["source_name"], "source_format": scan["source_format"],
                    "sampling": scan["sampling"], "info": scan["info"],
                    "created_at": iso(scan["created_at"]), "points": pts.tolist(),
                    "fits": fits,
                })
                n["scans"] += 1
                n["fits"] += len(fits)
            line = {"format": FORMAT,
                    "specimen": {"id": spec["id"], "name": spec["name"],
                                 "label": spec["label"], "meta": spec["meta"],
                                 "created_at": iso(spec["created_at"])},
                    "scans": scans}
            f.write(json.dumps(line, separators=(",", ":")) + "\n")
            n["specimens"] += 1
    return {"path": os.fspath(path), "specimens": n["specimens"], "scans": n["scans"],
            "fits": n["fits"]}


@contextlib.contextmanager
def _atomic_text(path: Path) -> Iterator[TextIO]:
    """A text file that replaces ``path`` atomically when the block ends without error."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _time(v: Any, where: str) -> datetime:
    try:
        return datetime.fromisoformat(str(v))
    except ValueError:
        raise BadRequest(f"{where}: bad timestamp {v!r}") from None


def _parse(line: str, lineno: int) -> dict[str, Any]:
    where = f"line {lineno}"
    try:
        d = json.loads(line)
    except ValueError as exc:
        raise BadRequest(f"{where}: not JSON ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise BadRequest(f"{where}: not a {FORMAT} line")
    try:
        spec = d["specimen"]
        if not isinstance(spec["name"], str) or not spec["name"]:
            raise BadRequest(f"{where}: specimen name must be a non-empty string")
        spec["created_at"] = _time(spec["created_at"], where)
        for sc in d["scans"]:
            pts = canonical_points(sc["points"])
            if not np.all(np.isfinite(pts)):
                raise BadRequest(f"{where}: points are not finite")
            if pts.shape != (sc["n_points"], sc["dim"]) or points_sha256(pts) != sc["sha256"]:
                raise BadRequest(f"{where}: points do not match their sha256/shape")
            sc["points"] = pts
            sc["created_at"] = _time(sc["created_at"], where)
            for fit in sc["fits"]:
                sig = np.asarray(fit["signature"], np.float32)
                if sig.ndim != 1 or sig.size != fit["signature_dim"] or not np.all(
                        np.isfinite(sig)):
                    raise BadRequest(f"{where}: fit {fit.get('uid')} has a bad signature")
                fit["signature"] = signature_bytes(sig)
                for k in _TIMES:
                    fit[k] = _time(fit[k], where)
                for k in (*_FIT_FIELDS, "uid", "rerun_of_uid"):
                    fit[k]  # noqa: B018 - presence check
    except (KeyError, TypeError) as exc:
        raise BadRequest(f"{where}: missing or malformed field {exc}") from None
    return d


def _wanted_id(d: dict[str, Any]) -> int | None:
    v = d.get("id")
    return int(v) if isinstance(v, int) and not isinstance(v, bool) and v > 0 else None


def _free(s: Session, model: type[Specimen | Scan | Experiment], wanted: int | None
          ) -> int | None:
    """``wanted`` if no row of ``model`` has it (in the database or this transaction)."""
    return wanted if wanted is not None and s.get(model, wanted) is None else None


def _sync_sequence(s: Session, table: str) -> None:
    """PostgreSQL: move the id sequence past rows inserted with explicit ids (SQLite's
    AUTOINCREMENT counter follows them by itself)."""
    if s.get_bind().dialect.name == "postgresql":
        s.execute(text(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), "
                       f"(SELECT MAX(id) FROM {table}))"))


def import_(db: ShapeDB, *, path: str | os.PathLike[str]) -> dict[str, Any]:
    """Import an export file: validate every line, then write all in one transaction.

    Every exported id that is free here is kept (all of them in an empty database); rows
    whose id is taken get new ids, reported in ``id_map`` and stored in ``imported_ids``.

    Returns
    -------
    dict
        ``{"path", "lines", "specimens", "scans", "fits", "skipped", "ids_kept": bool,
        "id_map": {"specimens": {old: new}, "scans": {...}, "fits": {...}},
        "import_uid"}`` (``id_map`` lists only ids that changed; keys are strings, as in
        JSON).

    Raises
    ------
    BadRequest
        A line is malformed (nothing is written).
    Conflict
        A specimen exists with another label, or a space with another dimension.
    """
    try:
        with open(path, encoding="utf-8") as f:
            lines = [_parse(line, i) for i, line in enumerate(f, start=1) if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise BadRequest(f"cannot read {os.fspath(path)}: {exc}") from None
    n = Counter[str]()
    spaces: Counter[str] = Counter()
    id_map: dict[str, dict[str, int]] = {"specimens": {}, "scans": {}, "fits": {}}
    import_uid = uuid.uuid4().hex

    def mapped(kind: str, old: int | None, new: int) -> None:
        if old is not None and old != new:
            id_map[kind][str(old)] = new

    with write_session(db.engine) as s:
        for d in lines:
            sd = d["specimen"]
            spec = s.scalar(select(Specimen).where(Specimen.name == sd["name"]))
            if spec is None:
                keep = _free(s, Specimen, _wanted_id(sd))
                spec = Specimen(id=keep, name=sd["name"], label=sd["label"],
                                meta=sd["meta"] or {}, created_at=sd["created_at"])
                s.add(spec)
                s.flush()
                if keep is not None:
                    _sync_sequence(s, "specimens")
                n["specimens"] += 1
            elif spec.label != sd["label"]:
                raise Conflict(f"specimen {sd['name']!r} exists with label {spec.label!r}, "
                               f"not {sd['label']!r}")
            mapped("specimens", _wanted_id(sd), spec.id)
            for sc in d["scans"]:
                scan = s.scalar(select(Scan).where(Scan.sha256 == sc["sha256"]))
                if scan is None:
                    keep = _free(s, Scan, _wanted_id(sc))
                    scan = Scan(id=keep, specimen=spec, sha256=sc["sha256"],
                                n_points=sc["n_points"], dim=sc["dim"],
                                source_name=sc["source_name"],
                                source_format=sc["source_format"], sampling=sc["sampling"],
                                info=sc["info"], points_codec=POINTS_CODEC,
                                points=compress_points(sc["points"]),
                                created_at=sc["created_at"])
                    s.add(scan)
                    s.flush()
                    if keep is not None:
                        _sync_sequence(s, "scans")
                    n["scans"] += 1
                mapped("scans", _wanted_id(sc), scan.id)
                id_of: dict[str, int] = {}
                by_key = dict(s.execute(select(Experiment.dedup_key, Experiment.id).where(
                    Experiment.scan_id == scan.id, Experiment.dedup_key.is_not(None))).all())
                for fit in sorted(sc["fits"], key=lambda f: f["rerun_of_uid"] is not None):
                    old = s.scalar(select(Experiment.id).where(Experiment.uid == fit["uid"]))
                    if old is None and fit["dedup_key"] is not None:
                        old = by_key.get(fit["dedup_key"])
                    if old is not None:
                        id_of[fit["uid"]] = old
                        mapped("fits", _wanted_id(fit), old)
                        n["skipped"] += 1
                        continue
                    st = s.get(IndexState, fit["signature_space"])
                    if st is not None and st.dim != fit["signature_dim"]:
                        raise Conflict(f"signature space {fit['signature_space']!r} has "
                                       f"dimension {st.dim}, the import has "
                                       f"{fit['signature_dim']}")
                    parent = fit["rerun_of_uid"]
                    keep = _free(s, Experiment, _wanted_id(fit))
                    e = Experiment(id=keep, scan_id=scan.id, uid=fit["uid"],
                                   rerun_of=id_of.get(parent) if parent else None,
                                   signature=fit["signature"],
                                   **{k: fit[k] for k in (*_FIT_FIELDS, *_TIMES)})
                    s.add(e)
                    s.flush()
                    if keep is not None:
                        _sync_sequence(s, "experiments")
                    id_of[fit["uid"]] = e.id
                    mapped("fits", _wanted_id(fit), e.id)
                    bump_state(s, space=fit["signature_space"], dim=fit["signature_dim"],
                               version=fit["signature_version"])
                    spaces[fit["signature_space"]] += 1
                    n["fits"] += 1
        source = os.fspath(path)[-1024:]
        for kind, pairs in id_map.items():
            for old_id, new_id in pairs.items():
                s.add(ImportedId(import_uid=import_uid, kind=kind.removesuffix("s"),
                                 source_id=int(old_id), new_id=new_id, source=source))
    db.index.touch(spaces)
    db.index.save()
    return {"path": os.fspath(path), "lines": len(lines), "specimens": n["specimens"],
            "scans": n["scans"], "fits": n["fits"], "skipped": n["skipped"],
            "ids_kept": not any(id_map.values()), "id_map": id_map, "import_uid": import_uid}
