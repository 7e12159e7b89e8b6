"""Storage commands: ingest, query, rerun, list, specimens, show, check, reindex, delete,
export, import and ``db upgrade`` / ``db current``.

Thin layer over :class:`index.ShapeDB`; every command takes ``--db`` (default ``SHAPELIB_DB``
or ``./shapelib.db``) and ``--json`` (then stdout carries only JSON).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

import click

from index import ShapeDB, StoreError
from index.migrate import current_revision, head_revision

from .common import clean_errors, cli, emit_json, register_clean_error

register_clean_error(StoreError)

_F = Callable[..., Any]


def _db_options(fn: _F) -> _F:
    fn = click.option("--json", "as_json", is_flag=True, help="Print only JSON on stdout.")(fn)
    fn = click.option("--index-dir", type=click.Path(file_okay=False), default=None,
                      help="Directory of the index files (default SHAPELIB_INDEX_DIR or "
                           "<db>.faiss/).")(fn)
    fn = click.option("--db", "db_path", default=None, metavar="PATH|URL",
                      help="SQLite file or SQLAlchemy URL (default SHAPELIB_DB or "
                           "./shapelib.db).")(fn)
    return fn


def _open(db_path: str | None, index_dir: str | None, **kw: Any) -> ShapeDB:
    return ShapeDB(db_path, index_dir=index_dir, **kw)


def _pairs(values: tuple[str, ...], what: str, *, parse_json: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for v in values:
        key, sep, val = v.partition("=")
        if not sep or not key:
            raise click.BadParameter(f"expected key=value, got {v!r}", param_hint=what)
        if parse_json:
            try:
                out[key] = json.loads(val)
            except ValueError:
                out[key] = val
        else:
            out[key] = val
    return out


def _fail(message: str) -> None:
    click.echo(f"Error: {message}", err=True)
    sys.exit(1)


def _fmt(x: Any, nd: int = 4) -> str:
    return f"{x:.{nd}g}" if isinstance(x, float) else ("-" if x is None else str(x))


# -- ingest ------------------------------------------------------------------------------------
@cli.command()
@click.argument("paths", nargs=-1, required=True)
@click.option("--label", default=None, help="Label of new specimens.")
@click.option("--meta", multiple=True, metavar="KEY=VALUE", help="Metadata of new specimens.")
@click.option("--model", "models", multiple=True, help="Model(s) to fit (default by dimension).")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
              help="Fits at a time (local: this process plus N-1 worker processes; the "
                   "Dask LocalCluster: N workers, at least 2).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True,
              help="Where fits run: local processes or a Dask cluster (results are written "
                   "here, one transaction per specimen).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: start a "
                   "LocalCluster on 127.0.0.1); needs --executor dask.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of sampling and fit.")
@click.option("--samples", "n_samples", type=click.IntRange(min=1), default=4096,
              show_default=True, help="Surface samples drawn from meshes.")
@click.option("--option", "options", multiple=True, metavar="KEY=VALUE",
              help="Extra fit option (value parsed as JSON when it can be).")
@_db_options
@clean_errors
def ingest(paths: tuple[str, ...], label: str | None, meta: tuple[str, ...],
           models: tuple[str, ...], jobs: int, executor: str, scheduler: str | None,
           seed: int, n_samples: int, options: tuple[str, ...], db_path: str | None,
           index_dir: str | None, as_json: bool) -> None:
    """Fit and store files, directories or globs (idempotent; bad files are reported)."""
    if scheduler is not None and executor != "dask":
        raise click.UsageError("--scheduler needs --executor dask")
    meta_d = _pairs(meta, "--meta")
    opts = _pairs(options, "--option", parse_json=True)
    with _open(db_path, index_dir) as db:
        files = None
        bar = None
        if not as_json and sys.stderr.isatty():
            from rich.progress import Progress

            from index import expand_paths

            files = expand_paths(paths)
            bar = Progress(transient=True)
            task = bar.add_task("ingest", total=len(files))
            bar.start()

        def progress(item: dict[str, Any]) -> None:
            # each item as it is committed, so a killed or failing batch shows what was
            # stored: a line on stdout, or with --json a JSON line on stderr (stdout keeps
            # the one report document)
            if as_json:
                click.echo(json.dumps({k: item.get(k) for k in (
                    "status", "name", "path", "fit_ids", "specimen_id", "error")},
                    default=str), err=True)
            else:
                click.echo(_item_line(item))
            if bar is not None:
                bar.update(task, advance=1, description=str(item["name"]))
        try:
            rep = db.ingest(list(paths), label=label, meta=meta_d, models=models or None,
                            seed=seed, options=opts, n_samples=n_samples, jobs=jobs,
                            progress=progress, executor=executor, scheduler=scheduler)
        finally:
            if bar is not None:
                bar.stop()
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"{rep['stored']} stored, {rep['exists']} already stored, "
                   f"{rep['failed']} failed")
    if rep["failed"]:
        bad = [str(it["path"]) for it in rep["items"] if it["status"] == "failed"]
        _fail(f"{len(bad)} of {len(rep['items'])} inputs failed: {', '.join(bad[:5])}"
              + (" ..." if len(bad) > 5 else ""))


def _item_line(it: dict[str, Any]) -> str:
    if it["status"] == "failed":
        return f"failed  {it['path']}: {it['error']}"
    ids = ",".join(map(str, it["fit_ids"])) or "-"
    return f"{it['status']:7} {it['name']}  fits {ids}"


# -- query --------------------------------------------------------------------------------------
@cli.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("--fit", "fit_id", type=int, default=None, help="Query with a stored fit.")
@click.option("-k", type=click.IntRange(min=1), default=5, show_default=True,
              help="Number of results.")
@click.option("--space", default=None, help="Signature space (default: the largest).")
@click.option("--label", default=None, help="Only specimens with this label.")
@click.option("--where", multiple=True, metavar="KEY=VALUE", help="Only matching metadata.")
@_db_options
@clean_errors
def query(file: str | None, fit_id: int | None, k: int, space: str | None, label: str | None,
          where: tuple[str, ...], db_path: str | None, index_dir: str | None,
          as_json: bool) -> None:
    """Rank stored fits by shape distance to FILE or to a stored fit."""
    if (file is None) == (fit_id is None):
        raise click.UsageError("give FILE or --fit ID (one of them)")
    with _open(db_path, index_dir) as db:
        res = db.query(path=file, fit_id=fit_id, k=k, space=space, label=label,
                       where=_pairs(where, "--where") or None)
    if as_json:
        emit_json(res)
        return
    click.echo(f"space {res['space']}")
    for r in res["results"]:
        click.echo(f"{r['rank']:3}  {r['distance']:.6g}  fit {r['fit_id']}  {r['name']}"
                   f"  [{r['label'] or '-'}]")
    if not res["results"]:
        click.echo("no results")


# -- rerun --------------------------------------------------------------------------------------
@cli.command()
@click.argument("fit_id", required=False, type=int)
@click.option("--all", "all_fits", is_flag=True, help="Rerun every original fit.")
@_db_options
@clean_errors
def rerun(fit_id: int | None, all_fits: bool, db_path: str | None, index_dir: str | None,
          as_json: bool) -> None:
    """Re-execute stored fits from the stored points and config; report whether they match."""
    if (fit_id is None) == (not all_fits):
        raise click.UsageError("give FIT_ID or --all (one of them)")
    with _open(db_path, index_dir) as db:
        rows = db.rerun(fit_id=fit_id, all_fits=all_fits)
    if as_json:
        emit_json({"reruns": rows, "match": all(r["match"] for r in rows)})
        return
    for r in rows:
        click.echo(f"fit {r['fit_id']} -> {r['new_fit_id']}: "
                   f"{'match' if r['match'] else 'MISMATCH'}  max param diff "
                   f"{_fmt(r['max_param_diff'])}, max signature diff "
                   f"{_fmt(r['max_signature_diff'])}")


# -- list / specimens / show -----------------------------------------------------------------------
@cli.command("list")
@click.option("--label", default=None, help="Only specimens with this label.")
@click.option("--space", default=None, help="Only this signature space.")
@_db_options
@clean_errors
def list_cmd(label: str | None, space: str | None, db_path: str | None,
             index_dir: str | None, as_json: bool) -> None:
    """List stored fits."""
    with _open(db_path, index_dir) as db:
        fits = db.list_fits(label=label, space=space)
    if as_json:
        emit_json({"fits": fits})
        return
    for f in fits:
        rr = f" (rerun of {f['rerun_of']})" if f["rerun_of"] else ""
        click.echo(f"{f['fit_id']:6}  {f['name']}  [{f['label'] or '-'}]  {f['model']}  "
                   f"eof {_fmt(f['eof'])}  {f['status']}{rr}")


@cli.command()
@click.option("--label", default=None, help="Only specimens with this label.")
@click.option("--after", type=int, default=None, help="Page after this specimen id.")
@click.option("--limit", type=click.IntRange(1, 1000), default=100, show_default=True,
              help="Page size.")
@_db_options
@clean_errors
def specimens(label: str | None, after: int | None, limit: int, db_path: str | None,
              index_dir: str | None, as_json: bool) -> None:
    """List specimens, one keyset page at a time (``--after`` the last id shown)."""
    with _open(db_path, index_dir) as db:
        page = db.list_specimens(label=label, after=after, limit=limit)
    if as_json:
        emit_json(page)
        return
    for s in page["specimens"]:
        click.echo(f"{s['id']:6}  {s['name']}  [{s['label'] or '-'}]  {s['n_fits']} fits")
    if page["next_after"] is not None:
        click.echo(f"more: --after {page['next_after']}")


@cli.command()
@click.argument("fit_id", type=int)
@_db_options
@clean_errors
def show(fit_id: int, db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Show everything about one fit, provenance included."""
    with _open(db_path, index_dir) as db:
        d = db.get_fit(fit_id)
    if as_json:
        emit_json(d)
        return
    sp, sc = d["specimen"], d["scan"]
    click.echo(f"fit {d['fit_id']} ({d['uid']}) of specimen {sp['name']} "
               f"[{sp['label'] or '-'}] {json.dumps(sp['meta'])}")
    click.echo(f"  model {d['model']}  status {d['status']}  eof {_fmt(d['eof'])}  "
               f"nfev {d['nfev']}  runtime {_fmt(d['runtime_s'])} s")
    click.echo(f"  params {json.dumps(d['params'])}")
    click.echo(f"  signature {d['signature_space']} v{d['signature_version']} "
               f"({d['signature_dim']} values)")
    click.echo(f"  fit kwargs {json.dumps(d['fit_kwargs'])}")
    click.echo(f"  versions {json.dumps(d['versions'])}  host {d['host']}")
    click.echo(f"  started {d['started_at']}  finished {d['finished_at']}")
    click.echo(f"  scan {sc['id']}: {sc['source_name']} ({sc['source_format']}), "
               f"{sc['n_points']}x{sc['dim']} points, sha256 {sc['sha256'][:16]}..., "
               f"sampling {json.dumps(sc['sampling'])}")
    if d["rerun_of"]:
        click.echo(f"  rerun of fit {d['rerun_of']}")
    if d["reruns"]:
        click.echo(f"  reruns: {', '.join(map(str, d['reruns']))}")


# -- check / reindex / delete -------------------------------------------------------------------
@cli.command()
@click.option("--quick", is_flag=True, help="Skip re-hashing points and comparing vectors.")
@_db_options
@clean_errors
def check(quick: bool, db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Check the database and that every index agrees with it (exit 1 on problems)."""
    with _open(db_path, index_dir) as db:
        rep = db.check(deep=not quick)
    if as_json:
        emit_json(rep)
    else:
        for r in rep["repaired"]:
            click.echo(f"repaired: {r}")
        for p in rep["problems"]:
            click.echo(f"problem: {p}")
        c = rep["counts"]
        click.echo(f"{'ok' if rep['ok'] else 'PROBLEMS'}: {c['specimens']} specimens, "
                   f"{c['scans']} scans, {c['fits']} fits")
    if not rep["ok"]:
        _fail(f"{len(rep['problems'])} problem(s): {rep['problems'][0]}")


@cli.command()
@click.option("--space", default=None, help="Only this signature space.")
@click.option("--type", "index_type", type=click.Choice(["auto", "flat", "hnsw", "ivf"]),
              default=None,
              help="Switch the index type: auto (by size: flat < 20k <= hnsw < 2M <= ivf, the "
                   "default) or pin one (flat = exact).")
@click.option("--option", "options", multiple=True, metavar="KEY=VALUE",
              help="Index option, e.g. M=32, ef_search=128, nlist=1024, nprobe=16.")
@_db_options
@clean_errors
def reindex(space: str | None, index_type: str | None, options: tuple[str, ...],
            db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Rebuild the vector indexes from the database; report recall against exact search."""
    opts = _pairs(options, "--option", parse_json=True)
    if opts and index_type is None:
        raise click.UsageError("--option needs --type")
    with _open(db_path, index_dir) as db:
        rows = db.reindex(space=space, index_type=index_type, options=opts or None)
    if as_json:
        emit_json({"spaces": rows})
        return
    for r in rows:
        click.echo(f"{r['space']}: {r['count']} vectors, {r['index_type']}, "
                   f"recall@10 {r['recall_at_10']:.3f}, built in {r['build_s']:.2f} s")


@cli.command()
@click.argument("specimen")
@click.option("--name", "by_name", is_flag=True, help="SPECIMEN is a name even if numeric.")
@_db_options
@clean_errors
def delete(specimen: str, by_name: bool, db_path: str | None, index_dir: str | None,
           as_json: bool) -> None:
    """Delete a specimen (id or name) with its scans, fits and vectors."""
    with _open(db_path, index_dir) as db:
        if specimen.isdigit() and not by_name:
            rep = db.delete_specimen(specimen_id=int(specimen))
        else:
            rep = db.delete_specimen(name=specimen)
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"deleted specimen {rep['name']} ({rep['scans']} scans, {rep['fits']} fits)")


# -- export / import ------------------------------------------------------------------------------
@cli.command("export")
@click.argument("path", type=click.Path(dir_okay=False, writable=True))
@click.option("--label", default=None, help="Only specimens with this label.")
@_db_options
@clean_errors
def export_cmd(path: str, label: str | None, db_path: str | None, index_dir: str | None,
               as_json: bool) -> None:
    """Write specimens, points and fits with provenance as JSON lines."""
    with _open(db_path, index_dir) as db:
        rep = db.export(path, label=label)
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"exported {rep['specimens']} specimens, {rep['scans']} scans, "
                   f"{rep['fits']} fits to {path}")


@cli.command("import")
@click.argument("path", type=click.Path(dir_okay=False))
@_db_options
@clean_errors
def import_cmd(path: str, db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Read an export (all lines are checked before anything is written)."""
    with _open(db_path, index_dir) as db:
        rep = db.import_(path)
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"imported {rep['specimens']} specimens, {rep['scans']} scans, "
                   f"{rep['fits']} fits ({rep['skipped']} already present)")


# -- db -------------------------------------------------------------------------------------------
@cli.group()
def db() -> None:
    """Database schema commands."""


@db.command()
@_db_options
@clean_errors
def upgrade(db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Migrate the database schema to the newest revision."""
    with _open(db_path, index_dir, upgrade=True) as store:
        rev = store.revision
        url = store.settings.url
    if as_json:
        emit_json({"url": url, "revision": rev, "head": head_revision()})
    else:
        click.echo(f"{url} at revision {rev}")


@db.command()
@_db_options
@clean_errors
def current(db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Show the schema revision of the database (without migrating it)."""
    from index.db import make_engine
    from index.settings import load_settings

    settings = load_settings(db_path, index_dir=index_dir)
    path = settings.sqlite_path
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}")
    engine = make_engine(settings.url)
    try:
        rev = current_revision(engine)
    finally:
        engine.dispose()
    head = head_revision()
    if as_json:
        emit_json({"url": settings.url, "revision": rev, "head": head, "current": rev == head})
    else:
        click.echo(f"{settings.url} at revision {rev or '(none)'}; head is {head}")
