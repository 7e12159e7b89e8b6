"""Storage commands: ingest, query, rerun, list, specimens, show, check, reindex, delete,
export, import and ``db upgrade`` / ``db current``.

Thin layer over :class:`index.ShapeDB`; every command takes ``--db`` (default ``SHAPELIB_DB``
or ``./shapelib.db``) and ``--json`` (then stdout carries only JSON).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from index import StoreError

from .common import clean_errors, cli, emit_json, register_clean_error

register_clean_error(StoreError)

if TYPE_CHECKING:
    from index import ShapeDB

_F = Callable[..., Any]

#: Exit status of ``rerun`` when a rerun does not match its original (1 is an error, 2 a
#: usage error, as for every command).
RERUN_MISMATCH_EXIT = 3


def _db_options(fn: _F) -> _F:
    fn = click.option("--json", "as_json", is_flag=True, help="Print only JSON on stdout.")(fn)
    fn = click.option("--index-dir", type=click.Path(file_okay=False), default=None,
                      help="Directory of the index files (default SHAPELIB_INDEX_DIR or "
                           "<db>.faiss/).")(fn)
    fn = click.option("--db", "db_path", default=None, metavar="PATH|URL",
                      help="SQLite file or SQLAlchemy URL (default SHAPELIB_DB or "
                           "./shapelib.db).")(fn)
    return fn


def _open(db_path: str | None, index_dir: str | None, *, create: bool = False,
          **kw: Any) -> ShapeDB:
    """The store; only writing commands pass ``create=True`` (a read of a missing SQLite file
    is one ``Error: no database at PATH`` line, never a new empty database)."""
    from index import ShapeDB  # on use: the store loads SQLAlchemy's ORM and numpy

    return ShapeDB(db_path, index_dir=index_dir, create=create, **kw)


def _new_files(db_path: str | None, index_dir: str | None) -> list[Path]:
    """The SQLite file, its WAL side files and the index directory that do not exist yet
    (what a first write creates); empty for server databases and unparsable URLs."""
    from sqlalchemy.exc import ArgumentError

    from index import load_settings

    try:
        settings = load_settings(db_path, index_dir=index_dir)
        path = settings.sqlite_path
    except (ArgumentError, ValueError):  # ShapeDB reports the bad URL
        return []
    if path is None:
        return []
    cands = [path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")]
    if settings.index_dir is not None:
        cands.append(settings.index_dir)
    return [p for p in cands if not p.exists()] if not path.exists() else []


def _remove_new(paths: list[Path]) -> None:
    """Remove what a failed first write created (the database had nothing before)."""
    import shutil

    for p in paths:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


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
@click.option("--labels", "labels_csv", type=click.Path(dir_okay=False, exists=True),
              default=None, metavar="CSV",
              help="Per-file labels: a CSV with columns file,label (file relative to the "
                   "CSV's folder); other columns become metadata.")
@click.option("--label-from", type=click.Choice(["parent", "stem"]), default=None,
              help="Label each file by its folder's name or its file name (the CSV wins).")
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
@click.option("--space", default=None, metavar="SPACE",
              help="Signature space to store (default: the fit's own, or the version of it "
                   "the library holds; `shapelib spaces` lists them), e.g. "
                   "superquadric-3d-v2 for real scans.")
@_db_options
@clean_errors
def ingest(paths: tuple[str, ...], label: str | None, labels_csv: str | None,
           label_from: str | None, meta: tuple[str, ...], models: tuple[str, ...],
           jobs: int, executor: str, scheduler: str | None,
           seed: int, n_samples: int, options: tuple[str, ...], space: str | None,
           db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Fit and store files, directories or globs (idempotent; bad files are reported)."""
    if scheduler is not None and executor != "dask":
        raise click.UsageError("--scheduler needs --executor dask")
    meta_d = _pairs(meta, "--meta")
    opts = _pairs(options, "--option", parse_json=True)
    new = _new_files(db_path, index_dir)
    try:
        rep = _ingest(paths, db_path=db_path, index_dir=index_dir, as_json=as_json,
                      labels_csv=labels_csv, label_from=label_from, label=label,
                      meta=meta_d, models=models or None, seed=seed,
                      options=opts, n_samples=n_samples, jobs=jobs, executor=executor,
                      scheduler=scheduler, space=space)
    except BaseException:
        _remove_new(new)
        raise
    if rep["stored"] == 0 and rep["exists"] == 0:
        _remove_new(new)
    if as_json:
        emit_json(rep)
    else:
        click.echo(f"{rep['stored']} stored, {rep['exists']} already stored, "
                   f"{rep['failed']} failed")
    if rep["failed"]:
        bad = [str(it["path"]) for it in rep["items"] if it["status"] == "failed"]
        _fail(f"{len(bad)} of {len(rep['items'])} inputs failed: {', '.join(bad[:5])}"
              + (" ..." if len(bad) > 5 else ""))


def _ingest(paths: tuple[str, ...], *, db_path: str | None, index_dir: str | None,
            as_json: bool, labels_csv: str | None, label_from: str | None,
            **kwargs: Any) -> dict[str, Any]:
    """``ShapeDB.ingest`` with per-file labels, each item reported as it is committed (so a
    killed or failing batch shows what was stored: a line on stdout, or with ``--json`` a
    JSON line on stderr, stdout keeping the one report document), and a progress bar on an
    interactive terminal."""
    from index import expand_paths

    inputs: list[Any] = list(paths)
    if labels_csv is not None or label_from is not None:
        from index.labels import labels_for

        files = expand_paths(paths, strict=True)
        kwargs["labels"], kwargs["metas"] = labels_for(files, labels_csv=labels_csv,
                                                       label_from=label_from)
        inputs = [str(f) for f in files]
    from index.progress import Bar

    # the bar of the Python API (index.progress), next to one line per item
    bar = Bar("ingest") if not as_json and sys.stderr.isatty() else None

    def progress(done: int, total: int, item: dict[str, Any]) -> None:
        if as_json:
            click.echo(json.dumps({k: item.get(k) for k in (
                "status", "name", "path", "fit_ids", "specimen_id", "error")},
                default=str), err=True)
        else:
            click.echo(_item_line(item))
        if bar is not None:
            bar(done, total, item)

    with _open(db_path, index_dir, create=True) as db:
        try:
            return db.ingest(inputs, progress=progress, **kwargs)
        finally:
            if bar is not None:
                bar.close()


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
@click.option("--space", default=None,
              help="Signature space to search (default: the one with most fits of the "
                   "query's dimension; `shapelib spaces` lists them).")
@click.option("--label", default=None, help="Only specimens with this label.")
@click.option("--where", multiple=True, metavar="KEY=VALUE", help="Only matching metadata.")
@click.option("--all-fits", "all_fits", is_flag=True,
              help="Rank every stored fit, reruns included (default: one per specimen).")
@_db_options
@clean_errors
def query(file: str | None, fit_id: int | None, k: int, space: str | None, label: str | None,
          where: tuple[str, ...], all_fits: bool, db_path: str | None, index_dir: str | None,
          as_json: bool) -> None:
    """Rank stored specimens by shape distance to FILE or to a stored fit.

    One result per specimen (its nearest, current fit) unless --all-fits; with --fit, the
    fit, the original it reruns and that original's reruns are never results.
    """
    if (file is None) == (fit_id is None):
        raise click.UsageError("give FILE or --fit ID (one of them)")
    with _open(db_path, index_dir) as db:
        res = db.query(path=file, fit_id=fit_id, k=k, space=space, label=label,
                       where=_pairs(where, "--where") or None, all_fits=all_fits)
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
    """Re-execute stored fits from the stored points and resolved recipe; report whether
    they match.

    Exit status 0 when every rerun matches, 3 when at least one does not (1: an error).
    --json prints ``{"reruns": [...], "match", "identical", "n_reruns", "n_mismatched"}``
    either way.
    """
    if (fit_id is None) == (not all_fits):
        raise click.UsageError("give FIT_ID or --all (one of them)")
    with _open(db_path, index_dir) as db:
        rows = db.rerun(fit_id=fit_id, all_fits=all_fits, progress=False if as_json else None)
    bad = [r for r in rows if not r["match"]]
    if as_json:
        emit_json({"reruns": rows, "match": not bad,
                   "identical": all(r["identical"] for r in rows), "n_reruns": len(rows),
                   "n_mismatched": len(bad)})
    else:
        for r in rows:
            click.echo(f"fit {r['fit_id']} -> {r['new_fit_id']}: {_match_word(r)}  max param "
                       f"diff {_fmt(r['max_param_diff'])}, max signature diff "
                       f"{_fmt(r['max_signature_diff'])}")
            for d in r["differences"] if not r["match"] else []:
                click.echo(f"    {d}")
        click.echo(f"{len(rows) - len(bad)} of {len(rows)} reruns match")
    if bad:
        sys.exit(RERUN_MISMATCH_EXIT)


# -- list / specimens / show -----------------------------------------------------------------------
@cli.command("list")
@click.option("--label", default=None, help="Only specimens with this label.")
@click.option("--space", default=None, help="Only this signature space.")
@click.option("--all-fits", "all_fits", is_flag=True,
              help="Every stored fit, reruns included (default: each specimen's current fit).")
@_db_options
@clean_errors
def list_cmd(label: str | None, space: str | None, all_fits: bool, db_path: str | None,
             index_dir: str | None, as_json: bool) -> None:
    """List stored fits: each specimen's current (newest) fit, or --all-fits."""
    with _open(db_path, index_dir) as db:
        fits = db.list_fits(label=label, space=space, all_fits=all_fits)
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
@click.argument("specimen", required=False)
@click.option("--fit", "fit_id", type=int, default=None, help="Show this fit instead.")
@_db_options
@clean_errors
def show(specimen: str | None, fit_id: int | None, db_path: str | None, index_dir: str | None,
         as_json: bool) -> None:
    """Show a specimen (id or name) with its scans and fits, or one fit (--fit ID) with
    everything about it, provenance included."""
    if (specimen is None) == (fit_id is None):
        raise click.UsageError("give SPECIMEN (id or name) or --fit ID (one of them)")
    with _open(db_path, index_dir) as db:
        if fit_id is None:
            assert specimen is not None
            sp = db.get_specimen(db.find_specimen(specimen))
        else:
            d = db.get_fit(fit_id)
    if fit_id is None:
        if as_json:
            emit_json(sp)
            return
        click.echo(f"specimen {sp['id']} {sp['name']} [{sp['label'] or '-'}] "
                   f"{json.dumps(sp['meta'])}")
        for sc in sp["scans"]:
            click.echo(f"  scan {sc['id']}: {sc['source_name']} ({sc['source_format']}), "
                       f"{sc['n_points']}x{sc['dim']} points")
        for f in sp["fits"]:
            click.echo(f"  fit {f['fit_id']}: {f['model']}  eof {_fmt(f['eof'])}  "
                       f"{f['status']}  {f.get('signature_space') or ''}".rstrip())
        return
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
    if d["rerun_report"]:
        rr = d["rerun_report"]
        click.echo(f"  rerun report: {_match_word(rr)}, max param diff "
                   f"{_fmt(rr['max_param_diff'])}, max signature diff "
                   f"{_fmt(rr['max_signature_diff'])}")
    if d["rerun_history"]:
        click.echo(f"  reruns ({len(d['rerun_history'])}):")
        for h in d["rerun_history"]:
            click.echo(f"    fit {h['fit_id']}  {h['created_at']}  {_match_word(h)}  max param "
                       f"diff {_fmt(h['max_param_diff'])}, max signature diff "
                       f"{_fmt(h['max_signature_diff'])}")


def _match_word(report: dict[str, Any]) -> str:
    if not report["match"]:
        return "MISMATCH"
    return "identical" if report.get("identical") else "match"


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
        rows = db.reindex(space=space, index_type=index_type, options=opts or None,
                          progress=False if as_json else None)
    if as_json:
        emit_json({"spaces": rows})
        return
    for r in rows:
        click.echo(f"{r['space']}: {r['count']} vectors, {r['index_type']}, "
                   f"recall@10 {r['recall_at_10']:.3f}, built in {r['build_s']:.2f} s")


@cli.command()
@click.argument("specimen", required=False)
@click.option("--name", "by_name", is_flag=True, help="SPECIMEN is a name even if numeric.")
@click.option("--fit", "fit_id", type=int, default=None,
              help="Delete only this fit (and its reruns); the specimen stays.")
@_db_options
@clean_errors
def delete(specimen: str | None, by_name: bool, fit_id: int | None, db_path: str | None,
           index_dir: str | None, as_json: bool) -> None:
    """Delete a specimen (id or name) with its scans, fits and vectors, or one fit (--fit)."""
    if (specimen is None) == (fit_id is None):
        raise click.UsageError("give SPECIMEN (id or name) or --fit ID (one of them)")
    with _open(db_path, index_dir) as db:
        if fit_id is not None:
            rep = db.delete_fit(fit_id)
        elif by_name:
            rep = db.delete_specimen(name=specimen)
        else:
            assert specimen is not None
            rep = db.delete_specimen(specimen_id=db.find_specimen(specimen))
    if as_json:
        emit_json(rep)
    elif fit_id is not None:
        click.echo(f"deleted fit {fit_id} ({rep['fits']} fits with its reruns)")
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
    """Read an export (all lines are checked before anything is written).

    Exported ids are kept where they are free (all of them in an empty database); the ids
    that had to change are printed (old -> new) and stored in the imported_ids table.
    """
    new = _new_files(db_path, index_dir)
    try:
        with _open(db_path, index_dir, create=True) as db:
            rep = db.import_(path)
    except BaseException:
        _remove_new(new)
        raise
    if rep["specimens"] == 0 and rep["skipped"] == 0:
        _remove_new(new)
    if as_json:
        emit_json(rep)
        return
    click.echo(f"imported {rep['specimens']} specimens, {rep['scans']} scans, "
               f"{rep['fits']} fits ({rep['skipped']} already present)")
    if rep["ids_kept"]:
        click.echo("every exported id kept")
        return
    click.echo(f"ids that changed (import {rep['import_uid']}, stored in imported_ids):")
    for kind, pairs in rep["id_map"].items():
        for old, new in pairs.items():
            click.echo(f"  {kind[:-1]} {old} -> {new}")


# -- db -------------------------------------------------------------------------------------------
@cli.group()
def db() -> None:
    """Database schema commands."""


@db.command()
@_db_options
@clean_errors
def upgrade(db_path: str | None, index_dir: str | None, as_json: bool) -> None:
    """Migrate the database schema to the newest revision."""
    from index.migrate import head_revision

    with _open(db_path, index_dir, create=True, upgrade=True) as store:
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
    from index.db import file_access, make_engine
    from index.migrate import current_revision, head_revision
    from index.settings import load_settings

    settings = load_settings(db_path, index_dir=index_dir)
    path = settings.sqlite_path
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}")
    # a read: a read-only file is opened read-only (a plain open would fail to write the WAL)
    engine = make_engine(settings.url, access=file_access(path) if path is not None else None)
    try:
        rev = current_revision(engine)
    finally:
        engine.dispose()
    head = head_revision()
    if as_json:
        emit_json({"url": settings.url, "revision": rev, "head": head, "current": rev == head})
    else:
        click.echo(f"{settings.url} at revision {rev or '(none)'}; head is {head}")
