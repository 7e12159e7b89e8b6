"""Read-only views of the store: fit summaries, full fit records, specimens, scans, spaces.

Every read is fixed SQL over :mod:`index.reads` (``sqlite3`` on a SQLite file, the engine
elsewhere), so ``shapelib list`` and ``show`` load neither SQLAlchemy nor numpy.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from .defaults import DEFAULTS
from .errors import BadRequest, NotFound
from .reads import Reads, Row, signature_values, states

if TYPE_CHECKING:
    import numpy as np

    from .store import ShapeDB

MAX_PAGE = DEFAULTS.max_page

#: The columns of a fit summary (``e``: experiments, ``s``: scans, ``sp``: specimens).
_SUMMARY_SELECT = (
    "SELECT e.id AS fit_id, sp.id AS specimen_id, sp.name AS name, sp.label AS label, "
    "s.id AS scan_id, s.source_name AS source, e.model AS model, "
    "e.signature_space AS signature_space, e.status AS status, e.eof AS eof, "
    "e.runtime_s AS runtime_s, e.rerun_of AS rerun_of, e.created_at AS created_at "
    "FROM experiments e JOIN scans s ON e.scan_id = s.id "
    "JOIN specimens sp ON s.specimen_id = sp.id")
_SCAN_COLUMNS = "id, sha256, n_points, dim, source_name, source_format, sampling"
_SPECIMEN_COLUMNS = "id, name, label, meta, created_at"


def iso(t: datetime | None) -> str | None:
    """ISO 8601 in UTC (SQLite hands back naive datetimes, which are UTC here)."""
    if t is None:
        return None
    return (t if t.tzinfo else t.replace(tzinfo=UTC)).astimezone(UTC).isoformat()


def fit_summary(row: Row) -> dict[str, Any]:
    """Short JSON-ready description of a fit (a row of the summary select)."""
    return {**row, "created_at": iso(row["created_at"])}


def list_fits(db: ShapeDB, *, label: str | None = None, space: str | None = None,
              specimen_id: int | None = None, after: int | None = None,
              limit: int | None = None, all_fits: bool = False) -> list[dict[str, Any]]:
    """Fits ordered by id, optionally filtered; ``after``/``limit`` page through them.

    One fit per specimen, its *current* one, unless ``all_fits``: the newest of its fits
    (of ``space`` when given), so after a rerun the rerun stands for the specimen; the
    history is in ``all_fits`` and in :func:`get_fit`'s ``reruns``.
    """
    where: list[str] = []
    params: dict[str, Any] = {}
    if not all_fits:
        inner = ("SELECT max(e2.id) FROM experiments e2 JOIN scans s2 ON e2.scan_id = s2.id"
                 + (" WHERE e2.signature_space = :space" if space is not None else "")
                 + " GROUP BY s2.specimen_id")
        where.append(f"e.id IN ({inner})")
    for cond, name, value in (("sp.label = :label", "label", label),
                              ("e.signature_space = :space", "space", space),
                              ("sp.id = :specimen_id", "specimen_id", specimen_id),
                              ("e.id > :after", "after", after)):
        if value is not None:
            where.append(cond)
            params[name] = value
    sql = _SUMMARY_SELECT + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY e.id"
    if limit is not None:
        sql += " LIMIT :limit"
        params["limit"] = int(limit)
    return [fit_summary(r) for r in db.reads.all(sql, params)]


def _one(r: Reads, table: str, columns: str, row_id: int) -> Row | None:
    return r.one(f"SELECT {columns} FROM {table} WHERE id = :id", {"id": int(row_id)})


def get_fit(db: ShapeDB, *, fit_id: int) -> dict[str, Any]:
    """Everything about one fit: result, config, provenance, scan and specimen."""
    with db.reads.snapshot() as r:
        summary = r.all(_SUMMARY_SELECT + " WHERE e.id = :id", {"id": int(fit_id)})
        if not summary:
            raise NotFound(f"no fit with id {fit_id}")
        e = _one(r, "experiments", "*", fit_id)
        assert e is not None
        scan = _one(r, "scans", _SCAN_COLUMNS + ", info, points_codec, created_at",
                    e["scan_id"])
        assert scan is not None
        spec = _one(r, "specimens", _SPECIMEN_COLUMNS, summary[0]["specimen_id"])
        assert spec is not None
        rerun_rows = r.all("SELECT id, params, signature, eof, versions, metrics, created_at "
                           "FROM experiments WHERE rerun_of = :id ORDER BY id",
                           {"id": int(fit_id)})
    reruns = [x["id"] for x in rerun_rows]
    history = [{"fit_id": x["id"], "created_at": iso(x["created_at"]), **_rerun_report(e, x)}
               for x in rerun_rows]
    return {
        **fit_summary(summary[0]),
        "uid": e["uid"], "success": e["success"], "message": e["message"], "nfev": e["nfev"],
        "params": e["params"], "metrics": e["metrics"], "fit_kwargs": e["fit_kwargs"],
        "config": e["config"], "seed": e["seed"], "versions": e["versions"], "host": e["host"],
        "started_at": iso(e["started_at"]), "finished_at": iso(e["finished_at"]),
        "signature": signature_values(e["signature"]),
        "signature_version": e["signature_version"], "signature_dim": e["signature_dim"],
        "reruns": reruns, "rerun_history": history,
        "rerun_report": (e["metrics"] or {}).get("rerun"),
        "scan": {"id": scan["id"], "sha256": scan["sha256"], "n_points": scan["n_points"],
                 "dim": scan["dim"], "source_name": scan["source_name"],
                 "source_format": scan["source_format"], "sampling": scan["sampling"],
                 "info": scan["info"], "points_codec": scan["points_codec"],
                 "created_at": iso(scan["created_at"])},
        "specimen": {"id": spec["id"], "name": spec["name"], "label": spec["label"],
                     "meta": spec["meta"], "created_at": iso(spec["created_at"])},
    }


def _rerun_report(orig: Row, rerun: Row) -> dict[str, Any]:
    """``match``, ``identical``, differences... of ``rerun`` against ``orig``: the report
    stored with the rerun (its ``metrics["rerun"]``), or computed now for older reruns."""
    stored = (rerun["metrics"] or {}).get("rerun")
    if isinstance(stored, dict) and "match" in stored:
        return {k: v for k, v in stored.items() if k != "of"}
    from types import SimpleNamespace

    from .codec import signature_array
    from .maintenance import compare_rerun

    old = {"params": orig["params"], "signature": signature_array(orig["signature"]),
           "eof": orig["eof"], "versions": dict(orig["versions"] or {})}
    return compare_rerun(old, SimpleNamespace(params=rerun["params"],
                                              signature=rerun["signature"],
                                              eof=rerun["eof"], versions=rerun["versions"]))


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
    where: list[str] = []
    params: dict[str, Any] = {"limit": int(limit) + 1}
    if label is not None:
        where.append("sp.label = :label")
        params["label"] = label
    if after is not None:
        where.append("sp.id > :after")
        params["after"] = after
    rows = db.reads.all(
        "SELECT sp.id AS id, sp.name AS name, sp.label AS label, sp.meta AS meta, "
        "sp.created_at AS created_at, (SELECT count(e.id) FROM experiments e JOIN scans s "
        "ON e.scan_id = s.id WHERE s.specimen_id = sp.id) AS n_fits FROM specimens sp"
        + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY sp.id LIMIT :limit",
        params)
    page = [{**r, "created_at": iso(r["created_at"])} for r in rows[:limit]]
    return {"specimens": page, "next_after": page[-1]["id"] if len(rows) > limit else None}


def get_specimen(db: ShapeDB, *, specimen_id: int) -> dict[str, Any]:
    """One specimen with its scans (without points) and the summaries of its fits."""
    with db.reads.snapshot() as r:
        sp = _one(r, "specimens", _SPECIMEN_COLUMNS, specimen_id)
        if sp is None:
            raise NotFound(f"no specimen with id {specimen_id}")
        scans = [{**sc, "created_at": iso(sc["created_at"])} for sc in r.all(
            f"SELECT {_SCAN_COLUMNS}, created_at FROM scans WHERE specimen_id = :id "
            "ORDER BY id", {"id": int(specimen_id)})]
        out = {**sp, "created_at": iso(sp["created_at"]), "scans": scans}
        out["fits"] = list_fits(db, specimen_id=int(specimen_id), all_fits=True)
    return out


def specimen_label(db: ShapeDB, *, name: str) -> tuple[bool, str | None]:
    """``(exists, label)`` of the specimen called ``name``."""
    row = db.reads.one("SELECT label FROM specimens WHERE name = :name", {"name": name})
    return (False, None) if row is None else (True, row["label"])


def scan_points(db: ShapeDB, *, scan_id: int) -> np.ndarray:
    """The stored points ``(n, d)`` float64 of a scan, exactly as fitted."""
    from .codec import decompress_points

    sc = db.reads.one("SELECT points, n_points, dim, points_codec FROM scans WHERE id = :id",
                      {"id": int(scan_id)})
    if sc is None:
        raise NotFound(f"no scan with id {scan_id}")
    return decompress_points(sc["points"], sc["n_points"], sc["dim"], sc["points_codec"])


def count_fits(db: ShapeDB) -> int:
    """Number of stored fits (all spaces)."""
    return int(db.reads.scalar("SELECT count(*) FROM experiments") or 0)


def spaces(db: ShapeDB) -> list[dict[str, Any]]:
    """Signature spaces with stored fits."""
    with db.reads.snapshot() as r:
        counts = {row["signature_space"]: row["n"] for row in r.all(
            "SELECT signature_space, count(*) AS n FROM experiments GROUP BY signature_space")}
        return [{"space": st.space, "dim": st.dim, "version": st.version,
                 "count": counts.get(st.space, 0), "index_type": st.index_type,
                 "index_options": st.index_options} for st in states(r)]
