"""CLI start-up: wall and CPU time of the quick commands, hyperfine-style (issue 15, item 2).

Usage (from the repository root)::

    python tests/bench/bench_cli.py [--runs 9] [--ref /path/to/other/checkout [--same-args]]

A small database (six synthetic specimens, real core) is made in a temporary directory first;
then each command of :data:`COMMANDS` runs ``--runs`` times (after one warm-up run) as a fresh
``shapelib`` process, pinned to one core.  Reported per command: median wall and CPU seconds
(user + system of the child, less sensitive to a loaded machine than wall time) and the
``python -X importtime`` total of one run, with its costliest imports (``import_top``).
``--ref`` runs the same commands against another checkout (e.g. the code before the change)
on the same database, interleaved run by run with this one.  Prints a table and writes
``tests/bench/results/cli.json``.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, pin_one_core, table, write_json  # noqa: E402

#: Issue 15's target for every command below (wall seconds on the 2-core machine).
TARGET_S = 0.5
#: The commands measured (``{db}`` is the benchmark database), with the arguments a ``--ref``
#: checkout from before issue 15 takes for the same work (``None``: it has no such command).
COMMANDS: list[tuple[str, list[str], list[str] | None]] = [
    ("--version", ["--version"], ["--version"]),
    ("list", ["list", "--db", "{db}"], ["list", "--db", "{db}"]),
    ("show --fit", ["show", "--fit", "1", "--db", "{db}"], ["show", "1", "--db", "{db}"]),
    ("show SPECIMEN", ["show", "s0", "--db", "{db}"], None),
    ("query --fit", ["query", "--fit", "1", "--db", "{db}"],
     ["query", "--fit", "1", "--db", "{db}"]),
    ("check", ["check", "--db", "{db}"], ["check", "--db", "{db}"]),
]
#: The console script's body.
ENTRY = "import sys; from api.cli import main; main(sys.argv[1:])"


def _env(repo: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPELIB_")}
    env["PYTHONPATH"] = str(repo)
    return env


def make_db(directory: Path) -> Path:
    """A database of six synthetic specimens fitted by the real core."""
    import shapelib
    from index import ShapeDB

    src = directory / "scans"
    src.mkdir()
    for i in range(6):
        pts = shapelib.generate(size=[1.0, 0.5 + 0.05 * i, 0.4], eps=[0.3 + 0.2 * i, 1.0],
                                n=1000, seed=i)
        shapelib.save_points(src / f"s{i}.xyz", pts)
    db = directory / "bench.db"
    with ShapeDB(db) as store:
        rep = store.ingest([src], label="bench")
    if rep["stored"] != 6:
        raise SystemExit(f"benchmark database not built: {rep}")
    return db


def run_once(repo: Path, args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one ``shapelib ARGS`` process (it must exit 0)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", ENTRY, *args], env=_env(repo),
                         capture_output=True, text=True, cwd=str(repo))
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"shapelib {' '.join(args)} failed in {repo}: {res.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def import_times(repo: Path, args: list[str]) -> list[tuple[str, float]]:
    """``(module, cumulative seconds)`` of every ``-X importtime`` entry of one run, in the
    order Python reports them (a module's imports come before it; nesting by indentation)."""
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", ENTRY, *args],
                         env=_env(repo), capture_output=True, text=True, cwd=str(repo))
    line = re.compile(r"^import time:\s+\d+ \|\s+(\d+) \| (.*)$")
    return [(m.group(2), int(m.group(1)) / 1e6) for raw in res.stderr.splitlines()
            if (m := line.match(raw))]


def import_total_s(times: list[tuple[str, float]]) -> float:
    """Sum of the top-level (not nested) cumulative entries of :func:`import_times`."""
    return sum(s for name, s in times if not name.startswith(" "))


def import_top(times: list[tuple[str, float]], n: int = 8) -> list[list[Any]]:
    """The ``n`` costliest imports at nesting depth <= 1 (a package and what it imports
    directly): ``[name, cumulative seconds]``, costliest first."""
    shallow = [(name.strip(), s) for name, s in times
               if len(name) - len(name.lstrip(" ")) <= 2]
    return [[name, round(s, 4)] for name, s in sorted(shallow, key=lambda t: -t[1])[:n]]


def _row(name: str, samples: list[tuple[float, float]],
         times: list[tuple[str, float]]) -> dict[str, Any]:
    wall = statistics.median(w for w, _ in samples)
    return {"command": name, "wall_median_s": wall, "wall_min_s": min(w for w, _ in samples),
            "cpu_median_s": statistics.median(c for _, c in samples),
            "import_s": import_total_s(times), "import_top": import_top(times),
            "met": wall <= TARGET_S}


def measure(repo: Path, db: Path, runs: int, ref: Path | None = None, *,
            same_args: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]] | None]:
    """Rows of ``repo`` and, with ``ref``, of that checkout, run interleaved (A, B, A, B...)
    so that both see the same minutes of a shared machine's load; ``same_args``: the ref
    takes this checkout's arguments (it is from issue 15 or later), not the legacy ones."""
    rows: list[dict[str, Any]] = []
    ref_rows: list[dict[str, Any]] | None = [] if ref is not None else None
    for name, template, legacy in COMMANDS:
        args = [a.format(db=db) for a in template]
        ref_tpl = template if same_args else legacy
        ref_args = [a.format(db=db) for a in ref_tpl] if ref_tpl is not None else None
        run_once(repo, args)  # warm-up: page cache, numba/pyc caches
        if ref is not None and ref_args is not None:
            run_once(ref, ref_args)
        samples, ref_samples = [], []
        for _ in range(runs):
            samples.append(run_once(repo, args))
            if ref is not None and ref_args is not None:
                ref_samples.append(run_once(ref, ref_args))
        rows.append(_row(name, samples, import_times(repo, args)))
        if ref_rows is not None:
            assert ref is not None
            ref_rows.append(_row(name, ref_samples, import_times(ref, ref_args))
                            if ref_args is not None else {"command": name})
    return rows, ref_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=9, help="Timed runs per command.")
    ap.add_argument("--ref", type=Path, default=None,
                    help="Another checkout measured the same way (the 'before').")
    ap.add_argument("--same-args", action="store_true",
                    help="The --ref checkout takes this one's arguments (issue 15 or later).")
    a = ap.parse_args()
    pinned = pin_one_core()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        db = make_db(Path(tmp))
        rows, ref_rows = measure(REPO, db, a.runs, a.ref.resolve() if a.ref else None,
                                 same_args=a.same_args)
    if ref_rows is not None:
        for r, b in zip(rows, ref_rows, strict=True):
            r.update(before_wall_s=b.get("wall_median_s"), before_cpu_s=b.get("cpu_median_s"),
                     before_import_s=b.get("import_s"), before_import_top=b.get("import_top"))
    cols = ["command", "wall_median_s", "cpu_median_s", "import_s", "met"]
    if ref_rows is not None:
        cols[1:1] = ["before_wall_s", "before_cpu_s", "before_import_s"]
    print(f"shapelib start-up, median of {a.runs} runs, one core "
          f"(pinned: {pinned}; load average {load_before[0]:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after; shared machine), target {TARGET_S} s wall")
    print(table(rows, cols))
    for r in rows:  # where the start-up goes (-X importtime, one run, depth <= 1)
        print(f"{r['command']}: " + ", ".join(f"{m} {t:.3f}" for m, t in r["import_top"]))
        if r.get("before_import_top"):
            print("  before: " + ", ".join(f"{m} {t:.3f}" for m, t in r["before_import_top"]))
    path = write_json("cli", {
        "config": {"runs": a.runs, "target_s": TARGET_S, "pinned_one_core": pinned,
                   "ref": str(a.ref) if a.ref else None, "same_args": a.same_args,
                   "argv": sys.argv[1:],
                   "load_average": [load_before[0], os.getloadavg()[0]]},
        "rows": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
