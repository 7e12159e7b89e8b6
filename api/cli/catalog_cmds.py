"""Catalogue commands: ``spaces`` (the signature spaces and what each is for) and ``label``
(relabel a stored specimen).  Thin layer over :class:`index.ShapeDB`, like ``db_cmds``."""

from __future__ import annotations

from typing import Any

import click

from .common import clean_errors, cli, emit_json
from .db_cmds import _db_options, _open

# -- spaces -------------------------------------------------------------------------------------
#: What each signature space is for (the core's descriptions say how it is built).
SPACE_USE = {
    "superquadric-3d-v1": "3D, default of plain fits: the fitted model's shape and the "
                          "residual profile of the data about it",
    "superquadric-3d-v2": "3D real scans: the model's shape plus pose-invariant descriptors of "
                          "the points (better retrieval on PSB and the real scans; choose it "
                          "with --space)",
    "superellipse-2d-v1": "2D outlines, default of plain fits",
    "extended-3d-v1": "3D extended fits (spline exponent functions): finer shape detail",
    "extended-2d-v1": "2D extended fits (spline exponent function): finer outline detail",
    "extended-2d-v2": "2D extended fits, parameters only: the fitted curve's own Fourier "
                      "descriptors and a stable exponent level (best outline retrieval of "
                      "the parameter-only spaces; choose it with --space)",
    "extended-3d-v2": "3D extended fits, from the fitted parameters only: descriptors of the "
                      "fitted surface, the part that is reproducible between samplings",
}


@cli.command()
@_db_options
@clean_errors
def spaces(db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """List the signature spaces: dimension, model, what each is for, fits stored in each
    (when the database exists)."""
    import shapelib
    from index import NotFound

    core = shapelib.signature_spaces()
    stored: dict[str, dict[str, Any]] = {}
    try:
        with _open(db_path, index_dir) as db:
            stored = {r["space"]: r for r in db.spaces()}
    except NotFound:  # no database: the core's spaces only
        pass
    rows = []
    for name in sorted(set(core) | set(stored)):
        c, st = core.get(name, {}), stored.get(name, {})
        rows.append({"space": name, "dim": c.get("dim", st.get("dim")),
                     "model": c.get("model"), "spatial_dim": c.get("spatial_dim"),
                     "use": SPACE_USE.get(name) or str(c.get("description", "")).split(".")[0],
                     "fits": st.get("count", 0), "index_type": st.get("index_type"),
                     "description": c.get("description")})
    if as_json:
        emit_json({"spaces": rows})
        return
    for r in rows:
        click.echo(f"{r['space']:20} {r['dim']:>3} values  {r['fits']:>6} fits  {r['use']}")


@cli.command("label")
@click.argument("specimen")
@click.argument("label", required=False)
@click.option("--remove", is_flag=True, help="Remove the label instead.")
@_db_options
@clean_errors
def label_cmd(specimen: str, label: str | None, remove: bool, db_path: str | None,
          index_dir: str | None, as_json: bool) -> None:
    """Give SPECIMEN (id or name) the label LABEL (or --remove its label)."""
    if (label is None) != remove:
        raise click.UsageError("give LABEL or --remove (one of them)")
    with _open(db_path, index_dir) as db:
        rep = db.set_label(specimen_id=db.find_specimen(specimen), label=label)
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"specimen {rep['name']}: label {rep['previous'] or '-'} -> "
                   f"{rep['label'] or '-'}")
