"""Where the time of one upload goes (issue 17's load targets), stage by stage.

Run from the repository root::

    OMP_NUM_THREADS=1 python tests/bench/profile_upload.py [--n 20] [--seed-specimens 200]

Uploads distinct real shapes (Princeton Shape Benchmark training models, 2,048 surface points
each, from ``../shared/data/psb-train.npz``) as XYZ files into a temporary store, in this
process, exactly as ``POST /specimens`` does (:class:`api.storage.Library` with its fit
children), timing each stage with CPU time (``time.process_time``, this process) and wall time:

* ``parse``: ``load_upload`` of the bytes (the server's thread);
* ``fit_here``: the same fit in this process (:func:`index.worker.prepare`): its CPU is the
  fit's own cost; then what it is made of, each again on its own: ``fit_only`` (the model
  fit, :func:`shapelib.fit`), ``signature`` (the signature vector of the default space,
  computed on first use), ``result_dict`` (the stored metrics, ``to_dict``), ``compress``
  (the stored points' zlib);
* ``child``: the same fit in the server's fit worker (``IsolatedFits.prepare``, one slot):
  CPU is the worker's own (psutil), so CPU minus ``fit_here`` CPU is the per-request
  overhead of fitting in a worker;
* ``child_noop``: a call that fits 8 points with the test fake (the round trip only; this
  process's CPU);
* ``store``: the write transaction (``store_prepared`` minus its index save);
* ``index_save``: the FAISS catch-up and the atomic, fsynced index file write after it.

Prints a table (median and p90 per stage) and writes ``results/profile_upload.json``.  The
machine may be shared: CPU seconds are the comparable figures, wall seconds show waiting.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(REPO / "tests" / "index"))  # the fake core of child_noop

from _common import table, write_json  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "psb-train.npz"
if not DATA.is_file():
    DATA = Path("/work/shared/data/psb-train.npz")


def xyz(points: np.ndarray) -> bytes:
    buf = io.StringIO()
    np.savetxt(buf, points, fmt="%.7g")
    return buf.getvalue().encode()


class Clock:
    """CPU and wall seconds of a block, appended to ``rows[stage]``."""

    def __init__(self, rows: dict[str, list[tuple[float, float]]], stage: str) -> None:
        self.rows, self.stage = rows, stage

    def __enter__(self) -> Clock:
        self.c, self.w = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *_: Any) -> None:
        self.rows.setdefault(self.stage, []).append(
            (time.process_time() - self.c, time.perf_counter() - self.w))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="uploads profiled")
    ap.add_argument("--seed-specimens", type=int, default=200,
                    help="specimens stored first (the index the uploads join)")
    ap.add_argument("--out", default="profile_upload",
                    help="results/<out>.json; only the default updates the docs")
    ap.add_argument("--render-ab", nargs=2, metavar=("BASE", "BRANCH"),
                    help="only write the A/B table of docs/reliability.md from two results "
                         "names (runs of this script on two commits in the same minutes)")
    args = ap.parse_args()
    if args.render_ab:
        update_ab(*args.render_ab)
        return
    if not DATA.is_file():
        raise SystemExit(f"needs {DATA} (the shared real data)")
    import psutil

    from api import fitting
    from api.settings import ApiSettings
    from api.storage import Library
    from index.worker import prepare

    try:
        from index.worker import fit_points
    except ImportError:  # older commits
        fit_points = None
    try:
        from index.codec import compress_points
        from index.records import signature_in as split
    except ImportError:  # older commits: no breakdown of fit_here
        split = None

    import shapelib as core

    psb = np.load(DATA)["points"].astype(np.float64)
    rows: dict[str, list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="profile-upload-") as t:
        settings = ApiSettings(db=str(Path(t) / "p.db"))
        lib = Library(settings.model_copy(update={"fit_processes": 1}))
        try:
            t0 = time.perf_counter()
            for i in range(args.seed_specimens):  # seeded without the children
                task = lib.writer.points_task(psb[i], seed=0)
                lib.writer.store_prepared(prepare(task), name=f"seed{i}")
            seed_s = time.perf_counter() - t0
            assert lib.fits is not None
            lib.fits.prepare(lib.writer.points_task(psb[0], seed=0))  # forkserver started
            from multiprocessing import forkserver

            server = psutil.Process(forkserver._forkserver._forkserver_pid)  # type: ignore[attr-defined]

            def worker_cpu() -> float:
                """CPU of every fit process: the forkserver's live children and those it
                reaped (a process per fit, as before the persistent workers, is counted
                too: this script also runs on older commits)."""
                t = server.cpu_times()
                total = t.children_user + t.children_system
                for kid in server.children():
                    with contextlib.suppress(psutil.Error):
                        k = kid.cpu_times()
                        total += k.user + k.system
                return float(total)
            for j in range(args.n):
                k = args.seed_specimens + j
                data = xyz(psb[k])
                with Clock(rows, "parse"):
                    pts, info = fitting.load_upload(data, f"m{k}.xyz", n_samples=4096, seed=0,
                                                    max_bytes=settings.max_upload_bytes)
                task = lib.writer.points_task(pts, seed=0, source=f"m{k}.xyz", info=info)
                cpu_before = worker_cpu()
                with Clock(rows, "fit_here"):
                    prepare(task)
                if split is not None:  # what fit_here is made of, stage by stage
                    kwargs = {"model": "superquadric", "seed": 0}
                    with Clock(rows, "  fit_only"):
                        res = core.fit(pts, **kwargs)
                    with Clock(rows, "  signature"):
                        split(core, res, None)
                    with Clock(rows, "  result_dict"):
                        res.to_dict()
                    with Clock(rows, "  compress"):
                        compress_points(pts)
                with Clock(rows, "child"):
                    prep = lib.fits.prepare(task)
                c, w = rows["child"][-1]  # CPU: the fit worker's own, not this process's
                rows["child"][-1] = (worker_cpu() - cpu_before, w)
                if hasattr(lib.fits, "run"):  # (older commits have no run)
                    with Clock(rows, "child_noop"):
                        lib.fits.run(fit_points, "store_fakecore", pts[:8], {},
                                     core=lib.core)
                db = lib.writer
                real_save = db.index.save
                saves: list[tuple[float, float]] = []

                def timed_save(*a: Any, _real: Any = real_save,
                               _saves: list[tuple[float, float]] = saves, **kw: Any) -> Any:
                    c, w = time.process_time(), time.perf_counter()
                    try:
                        return _real(*a, **kw)
                    finally:
                        _saves.append((time.process_time() - c, time.perf_counter() - w))

                db.index.save = timed_save  # type: ignore[method-assign]
                try:
                    with Clock(rows, "store+save"):
                        with lib.writing() as w:
                            w.store_prepared(prep, name=f"m{k}")
                finally:
                    db.index.save = real_save  # type: ignore[method-assign]
                cs, ws = map(sum, zip(*saves, strict=True)) if saves else (0.0, 0.0)
                rows.setdefault("index_save", []).append((cs, ws))
                c, w = rows["store+save"].pop()
                rows.setdefault("store", []).append((c - cs, w - ws))
            del rows["store+save"]
        finally:
            lib.close()
    out = []
    for stage, vals in rows.items():
        a = np.asarray(vals)
        out.append({"stage": stage, "cpu_p50_ms": float(np.median(a[:, 0]) * 1e3),
                    "cpu_p90_ms": float(np.percentile(a[:, 0], 90) * 1e3),
                    "wall_p50_ms": float(np.median(a[:, 1]) * 1e3),
                    "wall_p90_ms": float(np.percentile(a[:, 1], 90) * 1e3)})
    print(table(out, ["stage", "cpu_p50_ms", "cpu_p90_ms", "wall_p50_ms", "wall_p90_ms"]))
    load = os.getloadavg()
    print(f"\n{args.n} uploads of PSB models into {args.seed_specimens} stored; load average "
          f"{load[0]:.1f} (seeding took {seed_s:.1f} s)")
    path = write_json(args.out, {"config": vars(args), "loadavg": load, "stages": out})
    print(f"wrote {path.relative_to(REPO)}")
    if args.out == "profile_upload":
        update_doc(json.loads(path.read_text()))


DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- profile:begin (profile_upload.py) -->", "<!-- profile:end -->"


def update_doc(payload: dict[str, Any]) -> None:
    """Replace the generated profile table of docs/reliability.md."""
    cfg, m = payload["config"], payload.get("machine", {})
    lines = [f"`python tests/bench/profile_upload.py --n {cfg['n']} --seed-specimens "
             f"{cfg['seed_specimens']}` ({m.get('cores', '?')} cores, {m.get('date', '?')}, "
             f"load average {payload['loadavg'][0]:.1f}; milliseconds):", "",
             "| stage | CPU p50 | CPU p90 | wall p50 | wall p90 |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['stage']} | {r['cpu_p50_ms']:.1f} | {r['cpu_p90_ms']:.1f} | "
              f"{r['wall_p50_ms']:.1f} | {r['wall_p90_ms']:.1f} |" for r in payload["stages"]]
    text = DOC.read_text()
    head, sep, rest = text.partition(BEGIN)
    if not sep:
        raise SystemExit(f"{DOC} has no {BEGIN} marker")
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n" + "\n".join(lines) + f"\n{END}{tail}")



AB_BEGIN, AB_END = "<!-- profile-ab:begin (profile_upload.py --render-ab) -->", \
    "<!-- profile-ab:end -->"


def update_ab(base: str, branch: str) -> None:
    """The fit stages of two runs side by side (CPU p50, ms) in docs/reliability.md."""
    runs = [json.loads((REPO / "tests" / "bench" / "results" / f"{n}.json").read_text())
            for n in (base, branch)]
    stages = [{r["stage"]: r for r in run["stages"]} for run in runs]
    lines = [f"Same-minutes A/B (`results/{base}.json` on main before this work, "
             f"`results/{branch}.json` on this branch; load average "
             f"{runs[0]['loadavg'][0]:.1f} and {runs[1]['loadavg'][0]:.1f}), CPU p50 in ms:",
             "", f"| stage | {base} | {branch} |", "| --- | --- | --- |"]
    for st in ("fit_here", "  fit_only", "  signature", "  result_dict", "  compress", "child",
               "store", "index_save"):
        if st in stages[0] and st in stages[1]:  # (older commits have no breakdown)
            lines.append(f"| {st} | {stages[0][st]['cpu_p50_ms']:.1f} | "
                         f"{stages[1][st]['cpu_p50_ms']:.1f} |")
    text = DOC.read_text()
    head, sep, rest = text.partition(AB_BEGIN)
    if not sep:
        raise SystemExit(f"{DOC} has no {AB_BEGIN} marker")
    _, _, tail = rest.partition(AB_END)
    DOC.write_text(f"{head}{AB_BEGIN}\n" + "\n".join(lines) + f"\n{AB_END}{tail}")


if __name__ == "__main__":
    main()
