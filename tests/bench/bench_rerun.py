"""Issue 14's targets: reruns reproduce, stay out of search, and survive export/import.

For each collection -- the shared scans (``--scans``), the first N PSB training models
(``--psb N``, written as .npy files to a temporary directory) and the demo library
(``--demo``) -- it ingests with the CLI defaults into a fresh database, runs
``shapelib rerun --all --json`` (a subprocess, as a user would), then checks

* every rerun matches and is bit-identical (parameters and signatures) and the exit status;
* every current fit's top-k (k = 5, or fewer specimens) holds k distinct specimens and none
  of the query's own rerun family;
* export, then import into an empty database: every id, rerun_of link, parameter and
  signature identical.

Pinned to one core; CPU time of the CLI subprocesses (the machine is shared).

    PYTHONPATH=. python tests/bench/bench_rerun.py --scans --psb 200 --demo
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, pin_one_core, table, write_json  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def _cli(*args: str) -> tuple[int, Any, float]:
    """``shapelib ARGS --json``: (exit status, parsed stdout, CPU seconds of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    code = "import sys; from api.cli import main; sys.argv[0] = 'shapelib'; main()"
    p = subprocess.run([sys.executable, "-c", code, *args, "--json"], capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    try:
        out = json.loads(p.stdout) if p.stdout.strip() else None
    except ValueError:
        out = None
    if out is None:
        sys.stderr.write(p.stderr[-2000:])
    return p.returncode, out, cpu


def _fits(db_path: Path) -> dict[int, dict[str, Any]]:
    from index import ShapeDB

    with ShapeDB(db_path) as db:
        return {f["fit_id"]: {k: v for k, v in db.get_fit(f["fit_id"]).items()
                              if k in ("fit_id", "uid", "rerun_of", "params", "signature",
                                       "specimen_id", "scan_id", "config", "fit_kwargs")}
                for f in db.list_fits(all_fits=True)}


def _topk(db_path: Path) -> dict[str, Any]:
    from index import ShapeDB

    bad: list[int] = []
    with ShapeDB(db_path) as db:
        current = db.list_fits()
        per_space = {sp: sum(f["signature_space"] == sp for f in current)
                     for sp in {f["signature_space"] for f in current}}
        k = 0
        for f in current:
            k = min(5, per_space[f["signature_space"]] - 1)
            i = f["fit_id"]
            fam = {i, *(db.get_fit(i)["reruns"])}
            if f["rerun_of"] is not None:
                fam |= {f["rerun_of"], *db.get_fit(f["rerun_of"])["reruns"]}
            res = db.query(fit_id=i, k=k)["results"]
            if len(res) != k or len({r["specimen_id"] for r in res}) != k or (
                    fam & {r["fit_id"] for r in res}):
                bad.append(i)
    return {"k": k, "queries": len(current), "queries_failing": bad}


def run(name: str, ingest: list[str], work: Path) -> dict[str, Any]:
    db = work / f"{name}.db"
    status, rep, cpu_ingest = _cli(*ingest, "--db", str(db))
    if rep is None:
        raise SystemExit(f"{name}: ingest failed ({status})")
    status, rr, cpu_rerun = _cli("rerun", "--all", "--db", str(db))
    rows = rr["reruns"]
    top = _topk(db)
    _cli("export", str(work / f"{name}.jsonl"), "--db", str(db))
    _, im, _ = _cli("import", str(work / f"{name}.jsonl"), "--db", str(work / f"{name}-b.db"))
    a, b = _fits(db), _fits(work / f"{name}-b.db")
    return {
        "collection": name, "fits": len(rows), "match": sum(r["match"] for r in rows),
        "identical": sum(r["identical"] for r in rows), "rerun_exit": status,
        "max_param_diff": max((r["max_param_diff"] for r in rows), default=0.0),
        "max_signature_diff": max((r["max_signature_diff"] for r in rows), default=0.0),
        "mismatched": [r["fit_id"] for r in rows if not r["match"]],
        "topk_k": top["k"], "topk_queries": top["queries"],
        "topk_failing": len(top["queries_failing"]),
        "export_import_identical": a == b and bool(im and im["ids_kept"]),
        "fits_after_import": len(b),
        "cpu_ingest_s": cpu_ingest, "cpu_rerun_s": cpu_rerun,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", action="store_true")
    ap.add_argument("--psb", type=int, default=0, metavar="N")
    ap.add_argument("--demo", action="store_true")
    ap.add_argument("--out", default="rerun")
    args = ap.parse_args()
    pinned = pin_one_core()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.scans:
            rows.append(run("scans", ["ingest", str(SHARED / "scans")], work))
        if args.psb:
            data = np.load(SHARED / "psb-train.npz")
            d = work / "psb"
            d.mkdir()
            for i in range(args.psb):
                np.save(d / f"psb-{int(data['ids'][i]):04d}.npy",
                        np.asarray(data["points"][i], np.float64))
            rows.append(run(f"psb{args.psb}", ["ingest", str(d)], work))
        if args.demo:
            rows.append(run("demo", ["demo", "-n", "1"], work))
    cols = ["collection", "fits", "match", "identical", "rerun_exit", "max_param_diff",
            "max_signature_diff", "topk_k", "topk_queries", "topk_failing",
            "export_import_identical", "cpu_ingest_s", "cpu_rerun_s"]
    print(table(rows, cols))
    path = write_json(args.out, {"pinned_one_core": pinned, "shared_machine": True,
                                 "command": " ".join(sys.argv), "rows": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
