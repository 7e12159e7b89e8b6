"""Specimen labels: per-file labels from a CSV, the parent folder or the file stem; relabelling.

A labels CSV has a header with ``file`` and ``label`` columns; every other column becomes
metadata of the specimen (values kept as the strings the CSV holds, empty cells left out).
``file`` is a path relative to the CSV's folder (or absolute); a file not found that way is
matched by its name when exactly one input has it.
"""

from __future__ import annotations

import csv
import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import BadRequest, NotFound

if TYPE_CHECKING:
    from .store import ShapeDB

#: Ways to take a label from each file's path (``--label-from``).
LABEL_FROM = ("parent", "stem")


def read_labels_csv(path: str | os.PathLike[str]) -> dict[Path, tuple[str | None, dict[str, str]]]:
    """``{resolved file: (label, metadata)}`` of a labels CSV.

    Raises
    ------
    BadRequest
        The file cannot be read, lacks a ``file`` or ``label`` column, or names a file twice.
    """
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            cols = reader.fieldnames or []
            if "file" not in cols or "label" not in cols:
                raise BadRequest(f"labels file {p} needs 'file' and 'label' columns, has "
                                 f"{', '.join(cols) or 'none'}")
            out: dict[Path, tuple[str | None, dict[str, str]]] = {}
            for n, row in enumerate(reader, start=2):
                name = (row.get("file") or "").strip()
                if not name:
                    raise BadRequest(f"labels file {p} line {n}: empty 'file'")
                f = Path(name) if Path(name).is_absolute() else p.parent / name
                key = f.resolve()
                if key in out:
                    raise BadRequest(f"labels file {p} line {n}: {name} is listed twice")
                meta = {k: v for k, v in row.items()
                        if k not in ("file", "label") and k is not None and v not in (None, "")}
                out[key] = ((row.get("label") or "").strip() or None, meta)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise BadRequest(f"cannot read labels file {p}: {exc}") from None
    return out


def labels_for(files: Sequence[Path], *, labels_csv: str | os.PathLike[str] | None = None,
               label_from: str | None = None
               ) -> tuple[list[str | None], list[dict[str, Any] | None]]:
    """Per-file labels and metadata for :meth:`index.ShapeDB.ingest` (``None``: none given).

    Parameters
    ----------
    files : sequence of Path
        The files, as :func:`index.expand_paths` gives them.
    labels_csv : path, optional
        A labels CSV (see the module docstring); files it does not list get ``None``.
    label_from : {"parent", "stem"}, optional
        Label = the name of the file's folder, or the file name without its suffix; the CSV
        wins where both give one.
    """
    if label_from is not None and label_from not in LABEL_FROM:
        raise BadRequest(f"label_from must be one of {', '.join(LABEL_FROM)}, got "
                         f"{label_from!r}")
    labels: list[str | None] = [None] * len(files)
    metas: list[dict[str, Any] | None] = [None] * len(files)
    if label_from is not None:
        labels = [f.resolve().parent.name if label_from == "parent" else f.stem
                  for f in files]
    if labels_csv is not None:
        table = read_labels_csv(labels_csv)
        by_name = Counter(f.name for f in files)
        names = {f.name: v for f, v in table.items()}
        for i, f in enumerate(files):
            hit = table.get(f.resolve())
            if hit is None and by_name[f.name] == 1:
                hit = names.get(f.name)
            if hit is not None:
                labels[i] = hit[0] if hit[0] is not None else labels[i]
                metas[i] = hit[1]
    return labels, metas


def find_specimen(db: ShapeDB, key: str | int) -> int:
    """Id of the specimen ``key`` names: an id when it is all digits and such a specimen
    exists, otherwise a name."""
    text = str(key)
    if text.isdigit() and int(text) < 2**63:  # an id (SQL integers are 64-bit)
        found = db.reads.scalar("SELECT id FROM specimens WHERE id = :id", {"id": int(text)})
        if found is not None:
            return int(found)
    found = db.reads.scalar("SELECT id FROM specimens WHERE name = :name", {"name": text})
    if found is None:
        raise NotFound(f"no specimen with id or name {text!r}")
    return int(found)


def set_label(db: ShapeDB, *, label: str | None, specimen_id: int | None = None,
              name: str | None = None) -> dict[str, Any]:
    """Give a specimen a new label (``None`` removes it).

    Label-filtered searches cache the ids of a label per index state, and search hits
    carry the label, so every space the specimen has fits in records a change.

    Returns
    -------
    dict
        ``{"specimen_id", "name", "label", "previous"}``.
    """
    if (specimen_id is None) == (name is None):
        raise BadRequest("give exactly one of specimen_id or name")
    if label is not None and (not isinstance(label, str) or not label.strip()
                              or len(label) > 255):
        raise BadRequest("label must be a non-empty string of at most 255 characters")
    from sqlalchemy import select

    from .db import write_session
    from .models import Experiment, Scan, Specimen
    from .sync import bump_state

    with write_session(db.engine) as s:
        spec = (s.get(Specimen, int(specimen_id)) if specimen_id is not None
                else s.scalar(select(Specimen).where(Specimen.name == name)))
        if spec is None:
            raise NotFound(f"no specimen {specimen_id if name is None else repr(name)}")
        previous = spec.label
        spec.label = label
        spaces = set(s.scalars(select(Experiment.signature_space)
                               .join(Scan, Experiment.scan_id == Scan.id)
                               .where(Scan.specimen_id == spec.id).distinct()))
        for sp in sorted(spaces):
            bump_state(s, space=sp, dim=0, version=0, deleted=True, count=1)
        out = {"specimen_id": spec.id, "name": spec.name, "label": label,
               "previous": previous}
    db.index.touch(spaces)
    return out
