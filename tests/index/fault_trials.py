"""Scripted fault trials shared by tests/index/test_faults_*.py (a few trials, in CI) and
tests/bench/bench_faults.py (50 each).

Every trial injects one fault into a store driven by the fake core (store_fakecore, fast
fits), then restarts and asserts the invariants:

* no committed fit lost: every fit id a child process reported *after* its commit is there;
* atomic units: a specimen is stored whole or not at all, an import all or nothing, an
  export file complete or absent;
* no index drift after restart: the synced index holds exactly the SQL ids, and every stored
  signature finds itself at distance 0;
* ``check`` is clean, and no index file on disk is torn (the checksummed pair of files is
  either the old or the new one).

Each trial returns a dict ``{"kind", "trial", "ok", "landed", "lost", "drift", "torn",
"check_ok", "problems", "seconds", ...}`` and never raises for a violated invariant (the
caller asserts ``ok``), so the benchmark can count failures.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
FAKE = "store_fakecore"
SPACE = "fake-3d-v1"


def cloud(seed: int, n: int = 120, dim: int = 3) -> np.ndarray:
    """A seeded anisotropic Gaussian cloud (distinct signature per seed)."""
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, dim)) * (1.0 + rng.uniform(0, 3, size=dim))


def write_clouds(directory: Path, n: int, *, start: int = 0) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(start, start + n):
        p = directory / f"s{i:04d}.npy"
        if not p.exists():
            np.save(p, cloud(i))
        out.append(p)
    return out


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO), env.get("PYTHONPATH", "")])
    return env


def _spawn(code: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", code, *args], env=child_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _kill(proc: subprocess.Popen[str]) -> tuple[bool, str]:
    """SIGKILL ``proc``; (True if it was still running, i.e. the kill landed; its stdout)."""
    landed = proc.poll() is None
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate()
    return landed, out or ""


def open_db(url: str, index_dir: Path) -> Any:
    from index import ShapeDB

    return ShapeDB(url, index_dir=index_dir, core=FAKE)


def torn_files(index_dir: Path) -> list[str]:
    """Spaces whose saved pair of files does not load (a torn write would show here)."""
    from index.errors import IndexCorrupt
    from index.vectors import IndexFiles

    files = IndexFiles(index_dir)
    bad = []
    for sp in files.spaces_on_disk():
        try:
            files.load(sp)
        except IndexCorrupt as exc:
            bad.append(f"{sp}: {exc}")
    return bad


def sql_ids(db: Any, space: str = SPACE) -> np.ndarray:
    from sqlalchemy import select

    from index.db import read_session
    from index.models import Experiment

    with read_session(db.engine) as s:
        return np.array(sorted(s.scalars(select(Experiment.id).where(
            Experiment.signature_space == space))), np.int64)


def verify(url: str, index_dir: Path, *, committed: set[int] | None = None,
           n_probe: int = 20, seed: int = 0, damaged: bool = False) -> dict[str, Any]:
    """Restart on ``url`` and check every invariant; returns the findings.

    ``torn`` lists index files that do not load: before the restart (unless ``damaged``:
    the trial broke them on purpose) and after it (``check`` has written them again).
    """
    committed = committed or set()
    from sqlalchemy import func, select

    from index.codec import signature_array
    from index.db import read_session
    from index.errors import NotFound
    from index.models import Experiment, Scan, Specimen

    out: dict[str, Any] = {"torn": [] if damaged else torn_files(index_dir), "problems": []}
    with open_db(url, index_dir) as db:
        ids = sql_ids(db)
        out["fits"] = len(ids)
        out["lost"] = len(committed - set(ids.tolist()))
        with read_session(db.engine) as s:  # a specimen without scan or a scan without fit
            bare_spec = s.scalar(select(func.count()).select_from(Specimen).where(
                ~select(Scan.id).where(Scan.specimen_id == Specimen.id).exists())) or 0
            bare_scan = s.scalar(select(func.count()).select_from(Scan).where(
                ~select(Experiment.id).where(Experiment.scan_id == Scan.id).exists())) or 0
        out["half_stored"] = bool(bare_spec or bare_scan)
        drift = False
        synced: list[str] = []  # what the first use after the restart repaired
        if len(ids):
            try:
                vi = db.index.get(SPACE, actions=synced)
                drift = not np.array_equal(np.sort(vi.ids()), ids)
                rng = np.random.default_rng(seed)
                for fid in rng.choice(ids, size=min(n_probe, len(ids)), replace=False):
                    with read_session(db.engine) as s:
                        e = s.get(Experiment, int(fid))
                        assert e is not None
                        sig = signature_array(e.signature)
                    hit = db.query_vector(sig, space=SPACE, k=1)
                    if not hit or hit[0]["distance"] != 0.0:
                        drift = True
                        break
            except NotFound:
                drift = True
        out["drift"] = drift
        rep = db.check()
        out["check_ok"] = bool(rep["ok"])
        out["problems"] += rep["problems"]
        out["repaired"] = synced + rep["repaired"]
    out["torn"] += [f"after restart: {t}" for t in torn_files(index_dir)]
    out["ok"] = (not out["torn"] and out["lost"] == 0 and not out["drift"]
                 and out["check_ok"] and not out["half_stored"])
    return out


# -- kill -9 during ingest ----------------------------------------------------------------------
INGEST = r"""
import sys
from index import ShapeDB
db = ShapeDB(sys.argv[1], index_dir=sys.argv[2], core="store_fakecore")
def progress(done, total, item):
    if item["status"] == "stored":
        print("stored", *item["fit_ids"], flush=True)
rep = db.ingest(sys.argv[5:], options={"delay": float(sys.argv[3])}, save_every=int(sys.argv[4]),
                progress=progress)
db.close()
print("done", flush=True)
"""


def kill_ingest_trial(url: str, index_dir: Path, files: list[Path], *,
                      rng: np.random.Generator, trial: int = 0,
                      delay: float = 0.01) -> dict[str, Any]:
    """Kill an ingest after a random number of commits plus a random fraction of a fit.

    ``save_every`` is drawn from {1, 3, 10} so kills also land while index files are written.
    """
    t0 = time.perf_counter()
    save_every = int(rng.choice([1, 3, 10]))
    proc = _spawn(INGEST, url, str(index_dir), str(delay), str(save_every), *map(str, files))
    assert proc.stdout is not None
    want = int(rng.integers(1, 12))
    committed: set[int] = set()
    seen = 0
    while seen < want:
        line = proc.stdout.readline()
        if not line or line.startswith("done"):
            break
        if line.startswith("stored"):
            committed.update(int(x) for x in line.split()[1:])
            seen += 1
    time.sleep(float(rng.uniform(0.0, 2.5 * delay)))
    landed, rest = _kill(proc)
    for line in rest.splitlines():  # committed between the last read and the kill
        if line.startswith("stored"):
            committed.update(int(x) for x in line.split()[1:])
    res = verify(url, index_dir, committed=committed, seed=trial)
    return {"kind": "kill9_ingest", "trial": trial, "landed": landed,
            "committed_seen": len(committed), "save_every": save_every,
            "seconds": time.perf_counter() - t0, **res}


# -- kill -9 during reindex ---------------------------------------------------------------------
REINDEX = r"""
import sys, time
from index import ShapeDB
db = ShapeDB(sys.argv[1], index_dir=sys.argv[2], core="store_fakecore")
kinds = sys.argv[3].split(",")
i = 0
while True:
    t = time.perf_counter()
    db.reindex(index_type=kinds[i % len(kinds)])
    print("done", kinds[i % len(kinds)], time.perf_counter() - t, flush=True)
    i += 1
"""
REINDEX_KINDS = ("hnsw", "flat", "auto", "ivf")


def bulk_fill(db: Any, n: int, *, seed: int = 0, dim: int = 4) -> None:
    """Store ``n`` fits of one scan quickly (direct inserts, one transaction)."""
    import uuid

    from sqlalchemy import insert

    from index.codec import POINTS_CODEC, compress_points, points_sha256, signature_bytes
    from index.db import write_session
    from index.models import Experiment, Scan, Specimen, utcnow
    from index.sync import bump_state

    rng = np.random.default_rng(seed)
    pts = cloud(seed + 10_000)
    vecs = rng.uniform(0, 4, (n, dim)).astype(np.float32)
    now = utcnow()
    with write_session(db.engine) as s:
        spec = Specimen(name=f"bulk{seed}", label=None, meta={})
        s.add(spec)
        s.flush()
        scan = Scan(specimen_id=spec.id, sha256=points_sha256(pts), n_points=len(pts), dim=3,
                    source_name=None, source_format=None, sampling={}, info={},
                    points_codec=POINTS_CODEC, points=compress_points(pts))
        s.add(scan)
        s.flush()
        rows = [{"uid": uuid.uuid4().hex, "scan_id": scan.id, "model": "superquadric",
                 "dedup_key": f"k{i}", "fit_kwargs": {"model": "superquadric", "seed": 0},
                 "config": {}, "seed": 0, "versions": {}, "host": "bulk", "started_at": now,
                 "finished_at": now, "runtime_s": 0.0, "nfev": 0, "status": "ok",
                 "success": True, "message": "", "params": {}, "eof": 0.0, "metrics": {},
                 "signature": signature_bytes(v), "signature_space": SPACE,
                 "signature_version": 1, "signature_dim": dim, "created_at": now}
                for i, v in enumerate(vecs)]
        s.execute(insert(Experiment), rows)
        bump_state(s, space=SPACE, dim=dim, version=1, count=n)
    db.index.touch([SPACE])
    db.index.save()


def kill_reindex_trial(url: str, index_dir: Path, *, rng: np.random.Generator,
                       trial: int = 0) -> dict[str, Any]:
    """Kill a loop of ``reindex --type ...`` at a random phase of a rebuild."""
    t0 = time.perf_counter()
    with open_db(url, index_dir) as db:
        n_before = len(sql_ids(db))
    kinds = list(rng.permutation(REINDEX_KINDS))
    proc = _spawn(REINDEX, url, str(index_dir), ",".join(kinds))
    assert proc.stdout is not None
    line = proc.stdout.readline()  # one full rebuild: learn how long one takes
    period = float(line.split()[-1]) if line.startswith("done") else 0.2
    n_more = int(rng.integers(0, 3))
    for _ in range(n_more):
        proc.stdout.readline()
    time.sleep(float(rng.uniform(0.0, 1.0)) * period)
    landed, _ = _kill(proc)
    res = verify(url, index_dir, seed=trial)
    with open_db(url, index_dir) as db:
        if len(sql_ids(db)) != n_before:
            res["ok"] = False
            res["problems"].append(f"fits changed from {n_before} to {len(sql_ids(db))}")
        configured = {st.space: st.index_type for st in db.index.spaces()}
    return {"kind": "kill9_reindex", "trial": trial, "landed": landed, "period_s": period,
            "configured": configured.get(SPACE), "seconds": time.perf_counter() - t0, **res}


# -- kill -9 during export / import -------------------------------------------------------------
EXCHANGE = r"""
import sys
from index import ShapeDB
src = ShapeDB(sys.argv[1], index_dir=sys.argv[2], core="store_fakecore")
print("start", flush=True)
print("export", src.export(sys.argv[5])["fits"], flush=True)
src.close()
dst = ShapeDB(sys.argv[3], index_dir=sys.argv[4], core="store_fakecore")
print("imported", dst.import_(sys.argv[5])["fits"], flush=True)
dst.close()
print("done", flush=True)
"""


def fill_specimens(db: Any, n: int, *, start: int = 0) -> None:
    for i in range(start, start + n):
        db.ingest_points(cloud(i, n=60), name=f"x{i}", label="x", meta={"i": i})


def kill_exchange_trial(src_url: str, src_index: Path, dst_url: str, dst_index: Path,
                        export_path: Path, *, rng: np.random.Generator, period: float,
                        trial: int = 0) -> dict[str, Any]:
    """Kill ``export`` then ``import`` into a new database at a random moment.

    ``period`` is the duration of an undisturbed run after its imports (:func:`time_exchange`);
    the kill time is uniform in it.
    """
    t0 = time.perf_counter()
    with open_db(src_url, src_index) as src:
        n_fits = len(sql_ids(src))
    proc = _spawn(EXCHANGE, src_url, str(src_index), dst_url, str(dst_index), str(export_path))
    assert proc.stdout is not None
    proc.stdout.readline()  # "start": imports done, the export begins
    time.sleep(float(rng.uniform(0.0, 1.0)) * period)
    landed, out = _kill(proc)
    problems: list[str] = []
    imported_reported = "imported" in out
    export_state = "absent"
    if export_path.exists():
        lines = export_path.read_text().splitlines()
        try:
            got = sum(len(sc["fits"]) for ln in lines for sc in json.loads(ln)["scans"])
        except (ValueError, KeyError) as exc:
            got = -1
            problems.append(f"export file is torn: {exc}")
        export_state = "complete" if got == n_fits else "partial"
        if got != n_fits:
            problems.append(f"export file holds {got} of {n_fits} fits")
    stray = [p.name for p in export_path.parent.glob(f".{export_path.name}.*.tmp")]
    res = verify(dst_url, dst_index, seed=trial)
    if res["fits"] not in (0, n_fits):
        problems.append(f"import is partial: {res['fits']} of {n_fits} fits")
    if imported_reported and res["fits"] != n_fits:
        problems.append("import reported done but fits are missing")
        res["lost"] = n_fits - res["fits"]
    src_res = verify(src_url, src_index, seed=trial)
    if src_res["fits"] != n_fits or not src_res["ok"]:
        problems.append(f"source changed or inconsistent: {src_res}")
    res["problems"] += problems
    res["ok"] = res["ok"] and not problems
    # the next trial starts from no export file and an empty target
    with contextlib.suppress(FileNotFoundError):
        export_path.unlink()
    for name in stray:
        (export_path.parent / name).unlink()
    return {"kind": "kill9_export_import", "trial": trial, "landed": landed,
            "export_file": export_state, "imported_fits": res["fits"],
            "stray_tmp_files": len(stray), "seconds": time.perf_counter() - t0, **res}


def time_exchange(src_url: str, src_index: Path, dst_url: str, dst_index: Path,
                  export_path: Path) -> float:
    """Seconds from "start" to the end of an undisturbed export + import (checks it works)."""
    proc = _spawn(EXCHANGE, src_url, str(src_index), dst_url, str(dst_index), str(export_path))
    assert proc.stdout is not None
    proc.stdout.readline()
    t0 = time.perf_counter()
    out, err = proc.communicate(timeout=600)
    if proc.returncode != 0 or "done" not in out:
        raise RuntimeError(f"export/import failed: {err}")
    return time.perf_counter() - t0


# -- disk full while writing the index ----------------------------------------------------------
@contextlib.contextmanager
def disk_full(fraction: float) -> Iterator[list[int]]:
    """Make index writes fail with ENOSPC after ``fraction`` of each file's bytes.

    Patches :func:`index.vectors.write_all`; yields the list of bytes written before the
    failure of each attempt.
    """
    from index import vectors

    real = vectors.write_all
    sizes: list[int] = []

    def failing(fd: int, data: bytes) -> None:
        cut = int(len(data) * fraction)
        with os.fdopen(fd, "wb") as f:
            f.write(data[:cut])
            f.flush()
            sizes.append(cut)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    vectors.write_all = failing  # type: ignore[assignment]
    try:
        yield sizes
    finally:
        vectors.write_all = real  # type: ignore[assignment]


def disk_full_trial(url: str, index_dir: Path, *, rng: np.random.Generator, trial: int = 0,
                    fill: Callable[[Any, int, int], None] | None = None) -> dict[str, Any]:
    """Store more fits while every index write fails half way; the old index must survive."""
    from index.vectors import IndexFiles

    t0 = time.perf_counter()
    fill = fill or (lambda db, n, start: fill_specimens(db, n, start=start))
    files = IndexFiles(index_dir)
    with open_db(url, index_dir) as db:
        base = 1000 * (trial + 1)
        fill(db, 3, base)
        before = files.read_sidecar(SPACE)
        fraction = float(rng.uniform(0.0, 1.0))
        with disk_full(fraction) as attempts:
            fill(db, int(rng.integers(1, 5)), base + 10)
            rep_errors = list(db.index.errors)
            after_fail = files.read_sidecar(SPACE)
            loadable = files.load(SPACE) is not None
            # queries keep working from memory while the disk is full
            query_ok = bool(db.query(fit_id=int(sql_ids(db)[-1]), k=1)["results"])
            db.index.forget()  # like a crash: drop memory, nothing more written
    stray = list(index_dir.glob(".*.tmp"))
    res = verify(url, index_dir, seed=trial)
    problems = []
    if not attempts or not rep_errors:
        problems.append("the simulated ENOSPC was never hit")
    if after_fail != before:
        problems.append("the sidecar changed although every write failed")
    if not loadable:
        problems.append("the previous index did not load while the disk was full")
    if stray:
        problems.append(f"temporary files left: {[p.name for p in stray]}")
    if not query_ok:
        problems.append("queries failed while the disk was full")
    res["problems"] += problems
    res["ok"] = res["ok"] and not problems
    return {"kind": "disk_full_index_write", "trial": trial, "landed": bool(attempts),
            "cut_fraction": fraction, "seconds": time.perf_counter() - t0, **res}


@contextlib.contextmanager
def tiny_tmpfs(path: Path, size_kb: int) -> Iterator[Path | None]:
    """Mount a ``size_kb`` tmpfs at ``path`` (root only); yields ``None`` when not possible."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        yield None
        return
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        yield None
        return
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def real_disk_full_trial(url: str, index_dir: Path, *, trial: int = 0) -> dict[str, Any]:
    """``index_dir`` on a full tmpfs (a ballast file leaves too little room): real ENOSPC."""
    t0 = time.perf_counter()
    with open_db(url, index_dir) as db:
        bulk_fill(db, 2000, seed=trial)
        free = shutil.disk_usage(index_dir).free
        side = json.loads((index_dir / f"{SPACE}.json").read_text())
        need = (index_dir / side["file"]).stat().st_size
        ballast = index_dir / "ballast"
        with open(ballast, "wb") as f:  # leave half an index file of room
            f.write(b"\0" * max(0, free - need // 2))
        bulk_fill(db, 10, seed=trial + 500)  # a new version of the index that cannot fit
        errors = list(db.index.errors)
        db.index.forget()
    ballast.unlink()
    res = verify(url, index_dir, seed=trial)
    if not errors or "No space left" not in errors[-1]:
        res["problems"].append(f"no ENOSPC was hit: {errors}")
        res["ok"] = False
    return {"kind": "disk_full_tmpfs", "trial": trial, "landed": bool(errors),
            "seconds": time.perf_counter() - t0, **res}


# -- corrupted or truncated index files -----------------------------------------------------------
DAMAGE = ("truncate", "flip_byte", "empty", "garbage_sidecar", "truncate_sidecar",
          "missing_file", "stale_pair", "foreign_file")


def damage_trial(url: str, index_dir: Path, *, rng: np.random.Generator, trial: int = 0,
                 damage: str | None = None) -> dict[str, Any]:
    """Damage the saved index of a populated store; the restart must detect and rebuild."""
    t0 = time.perf_counter()
    damage = damage or str(rng.choice(DAMAGE))
    base = 2000 * (trial + 1)
    with open_db(url, index_dir) as db:
        fill_specimens(db, 3, start=base)
    side_path = index_dir / f"{SPACE}.json"
    stale = {p.name: p.read_bytes() for p in index_dir.iterdir() if p.is_file()}
    with open_db(url, index_dir) as db:
        fill_specimens(db, 2, start=base + 10)
        if rng.random() < 0.5:
            db.delete_specimen(name=f"x{base}")
    side = json.loads(side_path.read_text())
    f = index_dir / side["file"]
    data = f.read_bytes()
    if damage == "truncate":
        f.write_bytes(data[: int(rng.integers(0, len(data)))])
    elif damage == "flip_byte":
        b = bytearray(data)
        i = int(rng.integers(0, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
        f.write_bytes(bytes(b))
    elif damage == "empty":
        f.write_bytes(b"")
    elif damage == "garbage_sidecar":
        side_path.write_bytes(rng.bytes(200))
    elif damage == "truncate_sidecar":
        raw = side_path.read_bytes()
        side_path.write_bytes(raw[: int(rng.integers(1, len(raw)))])
    elif damage == "missing_file":
        f.unlink()
    elif damage == "stale_pair":  # an older, internally consistent pair of files
        for p in list(index_dir.iterdir()):
            if p.is_file() and p.name != ".lock":
                p.unlink()
        for name, raw in stale.items():
            (index_dir / name).write_bytes(raw)
    elif damage == "foreign_file":  # a valid index file of other vectors under this name
        from index.vectors import VectorIndex

        other = VectorIndex.build(space=SPACE, dim=4, ids=np.arange(1, 6, dtype=np.int64),
                                  vectors=np.ones((5, 4), np.float32))
        f.write_bytes(other.to_bytes())
    res = verify(url, index_dir, seed=trial, damaged=True)
    if not res["repaired"]:
        res["problems"].append(f"{damage}: restart did not notice the damage")
        res["ok"] = False
    return {"kind": "corrupt_index_file", "trial": trial, "damage": damage, "landed": True,
            "seconds": time.perf_counter() - t0, **res}
