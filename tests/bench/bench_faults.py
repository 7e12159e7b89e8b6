"""Fault benchmark (issue 7): scripted faults, many trials, the reliability table.

Run from the repository root::

    python tests/bench/bench_faults.py [--trials 50] [--backend sqlite|postgresql|both]
                                       [--only store|hostile|all]

Faults (tests/index/fault_trials.py; the CI tests tests/index/test_faults_*.py run the same
trials a few times): kill -9 during ingest, during reindex and during export + import;
index writes failing with ENOSPC half way (simulated, and on a real full tmpfs when this
runs as root); corrupted or truncated index files.  After each fault the store is reopened
and checked: no committed fit lost, no index drift, no torn index file, ``check`` clean.
Prints a markdown table and writes ``tests/bench/results/faults.json``.  PostgreSQL runs need
``SHAPELIB_TEST_PG_URL`` (``eval "$(.ci/postgres.sh)"``).

``--only hostile`` (issue 17) runs instead the rows of the hostile-input table against a live
``shapelib serve`` and the CLI (tests/bench/hostile_rows.py; ``--hostile-trials`` kill and
SIGTERM trials of each process row, default 3) and writes ``tests/bench/results/hostile.json``,
whose table docs/reliability.md shows.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path[:0] = [str(REPO / "tests" / "index"), str(HERE), str(REPO)]

import fault_trials as ft  # noqa: E402
from _common import table, write_json  # noqa: E402
from store_helpers import PG_URL, Backend  # noqa: E402


def _run(name: str, n: int, trial: Callable[[int], dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    t0 = time.perf_counter()
    for t in range(n):
        try:
            r = trial(t)
        except Exception as exc:  # noqa: BLE001 - a crashing trial is a failed trial
            r = {"kind": name, "trial": t, "ok": False, "landed": False, "lost": 0,
                 "drift": False, "torn": [], "check_ok": False,
                 "problems": [f"trial raised {type(exc).__name__}: {exc}"]}
        rows.append(r)
        if not r["ok"]:
            print(f"  {name} trial {t} FAILED: {r['problems'][:3]} torn={r['torn']}",
                  flush=True)
    print(f"{name}: {sum(r['ok'] for r in rows)}/{n} ok in {time.perf_counter() - t0:.0f} s",
          flush=True)
    return rows


def run_backend(kind: str, trials: int, tmp: Path) -> list[dict[str, Any]]:
    b = Backend(kind, tmp, PG_URL if kind == "postgresql" else None)
    rng = np.random.default_rng(2026)
    out: list[dict[str, Any]] = []
    try:
        files = ft.write_clouds(tmp / "in", 40)
        out += _run("kill9_ingest", trials, lambda t: ft.kill_ingest_trial(
            b.url(f"i{t}"), b.index_dir(f"i{t}"), files, rng=rng, trial=t))

        with ft.open_db(b.url("r"), b.index_dir("r")) as db:
            ft.bulk_fill(db, 1500)
        out += _run("kill9_reindex", trials, lambda t: ft.kill_reindex_trial(
            b.url("r"), b.index_dir("r"), rng=rng, trial=t))

        src, sidx = b.url("src"), b.index_dir("src")
        with ft.open_db(src, sidx) as db:
            ft.fill_specimens(db, 80)
        export = tmp / "out.jsonl"
        period = ft.time_exchange(src, sidx, b.url("warm"), b.index_dir("warm"), export)
        export.unlink()
        out += _run("kill9_export_import", trials, lambda t: ft.kill_exchange_trial(
            src, sidx, b.url(f"d{t}"), b.index_dir(f"d{t}"), export, rng=rng,
            period=period, trial=t))

        out += _run("disk_full_index_write", trials, lambda t: ft.disk_full_trial(
            b.url("f"), b.index_dir("f"), rng=rng, trial=t))

        if kind == "sqlite":
            def tmpfs_trial(t: int) -> dict[str, Any]:
                with ft.tiny_tmpfs(tmp / f"mnt{t}", 512) as mnt:
                    if mnt is None:
                        return {"kind": "disk_full_tmpfs", "skipped": True, "ok": True}
                    return ft.real_disk_full_trial(b.url(f"t{t}"), mnt / "idx", trial=t)

            rows = _run("disk_full_tmpfs", max(1, trials // 5), tmpfs_trial)
            out += [r for r in rows if not r.get("skipped")]

        out += _run("corrupt_index_file", trials, lambda t: ft.damage_trial(
            b.url(f"c{t}"), b.index_dir(f"c{t}"), rng=rng, trial=t,
            damage=ft.DAMAGE[t % len(ft.DAMAGE)]))
    finally:
        b.cleanup()
    for r in out:
        r["backend"] = kind
    return out


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    keys = sorted({(r["backend"], r["kind"]) for r in rows},
                  key=lambda k: (k[0] != "sqlite", k[0], [r["kind"] for r in rows].index(k[1])))
    out = []
    for backend, kind in keys:
        rs = [r for r in rows if (r["backend"], r["kind"]) == (backend, kind)]
        out.append({
            "fault": kind, "backend": backend, "trials": len(rs),
            "fault_landed": sum(bool(r.get("landed")) for r in rs),
            "survived": sum(bool(r["ok"]) for r in rs),
            "committed_fits_lost": sum(int(r.get("lost", 0)) for r in rs),
            "index_drift": sum(bool(r.get("drift")) for r in rs),
            "torn_index_files": sum(len(r.get("torn", [])) for r in rs),
            "check_clean": sum(bool(r.get("check_ok")) for r in rs),
        })
    return out


def run_hostile(trials: int) -> None:
    """Issue 17's rows: print the table and write results/hostile.json."""
    import hostile_rows

    t0 = time.perf_counter()
    rows = hostile_rows.run(trials)
    cols = ["what", "answer", "seconds", "peak_rss_mb", "stored"]
    print(table(rows, cols))
    path = write_json("hostile", {
        "command": "python tests/bench/bench_faults.py --only hostile --hostile-trials "
                   f"{trials}",
        "seconds": time.perf_counter() - t0, "rows": rows})
    print(f"wrote {path}")
    hostile_rows.update_doc(json.loads(path.read_text()))
    print(f"updated {hostile_rows.DOC}")


def main() -> None:
    logging.getLogger("index").setLevel(logging.ERROR)  # the ENOSPC trials warn by design
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both",
                    help="both = sqlite, plus postgresql when SHAPELIB_TEST_PG_URL is set")
    ap.add_argument("--only", choices=["store", "hostile", "all"], default="store",
                    help="store: the storage fault trials; hostile: issue 17's table")
    ap.add_argument("--hostile-trials", type=int, default=3,
                    help="kill -9 / SIGTERM trials of each process row (--only hostile)")
    args = ap.parse_args()
    if args.only in ("hostile", "all"):
        run_hostile(args.hostile_trials)
        if args.only == "hostile":
            return
    kinds = ["sqlite", "postgresql"] if args.backend == "both" else [args.backend]
    if "postgresql" in kinds and not PG_URL:
        if args.backend == "postgresql":
            sys.exit("SHAPELIB_TEST_PG_URL is not set: eval \"$(.ci/postgres.sh)\"")
        kinds.remove("postgresql")
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for kind in kinds:
        with tempfile.TemporaryDirectory(prefix=f"bench-faults-{kind}-") as t:
            rows += run_backend(kind, args.trials, Path(t))
    summary = summarise(rows)
    cols = ["fault", "backend", "trials", "fault_landed", "survived", "committed_fits_lost",
            "index_drift", "torn_index_files", "check_clean"]
    print(table(summary, cols))
    path = write_json("faults", {
        "command": f"python tests/bench/bench_faults.py --trials {args.trials} "
                   f"--backend {args.backend}",
        "seconds": time.perf_counter() - t0, "summary": summary,
        "trials": [{k: v for k, v in r.items() if k != "repaired"} for r in rows]})
    print(f"wrote {path}")
    if any(s["survived"] != s["trials"] for s in summary):
        sys.exit(1)


if __name__ == "__main__":
    main()
