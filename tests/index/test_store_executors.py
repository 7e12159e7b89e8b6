"""The local executor's scheduling (this process fits too) and the ingest writer's checks."""

from __future__ import annotations

import json
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import snapshot, write_clouds

from index.executors import LOCAL_AHEAD, _shared
from index.worker import FileTask, Prepared


def _tasks(n: int) -> tuple[list[FileTask], list[str]]:
    tasks = [FileTask(path=f"f{i}", models=None, seed=i, options={}, n_samples=1)
             for i in range(n)]
    return tasks, [f"n{i}" for i in range(n)]


class _Recorder:
    """Fake ``submit`` / ``local`` that record who prepared which input."""

    def __init__(self, pool: ThreadPoolExecutor, gate: threading.Event | None = None) -> None:
        self.pool, self.gate = pool, gate
        self.by: dict[int, str] = {}
        self.lock = threading.Lock()

    def _prep(self, t: FileTask, who: str) -> Prepared:
        with self.lock:
            assert t.seed not in self.by, f"input {t.seed} prepared twice"
            self.by[t.seed] = who
        return Prepared(task=t)

    def submit(self, t: FileTask) -> Future[Prepared]:
        def run() -> Prepared:
            if self.gate is not None:
                self.gate.wait(10)
            return self._prep(t, "worker")

        return self.pool.submit(run)

    def local(self, t: FileTask) -> Prepared:
        return self._prep(t, "local")


def test_this_process_fits_everything_while_workers_are_not_up() -> None:
    tasks, names = _tasks(7)
    with ThreadPoolExecutor(1) as pool:
        rec = _Recorder(pool)
        out = list(_shared(tasks, names, submit=rec.submit, local=rec.local,
                           started=threading.Event(), failed=[], window=4))
    assert [n for _, n in out] == names
    assert [p.task.seed for p, _ in out] == list(range(7))
    assert set(rec.by.values()) == {"local"}


def test_work_is_shared_in_input_order_and_bounded() -> None:
    n = 3 * LOCAL_AHEAD
    tasks, names = _tasks(n)
    gate = threading.Event()  # the workers' first results are late
    started = threading.Event()
    started.set()
    with ThreadPoolExecutor(2) as pool:
        rec = _Recorder(pool, gate)
        it = _shared(tasks, names, submit=rec.submit, local=rec.local, started=started,
                     failed=[], window=4)
        timer = threading.Timer(0.3, gate.set)
        timer.start()
        first = next(it)  # input 0 is with a worker: this process works ahead meanwhile
        out = [first, *it]
        timer.cancel()
    assert [p.task.seed for p, _ in out] == list(range(n))
    assert [nm for _, nm in out] == names
    assert sorted(rec.by) == list(range(n))  # every input exactly once (asserted in _prep)
    assert rec.by[0] == "worker" and "local" in rec.by.values()
    # while waiting for input 0 this process held at most LOCAL_AHEAD prepared inputs
    assert sum(1 for i in range(4, 4 + LOCAL_AHEAD + 1) if rec.by[i] == "local") <= LOCAL_AHEAD


def test_a_pool_that_cannot_start_is_reported() -> None:
    tasks, names = _tasks(5)
    started = threading.Event()
    started.set()
    with ThreadPoolExecutor(1) as pool:
        rec = _Recorder(pool)
        with pytest.raises(RuntimeError, match="no workers"):
            list(_shared(tasks, names, submit=rec.submit, local=rec.local, started=started,
                         failed=[RuntimeError("no workers")], window=2))


def test_parallel_ingest_fits_in_this_process_and_a_worker(env: Path, backend: Any) -> None:
    write_clouds(env / "warm", 2, start=100, prefix="w")
    write_clouds(env / "in", 12)
    with backend.open("w") as db:
        db.ingest([env / "warm"], jobs=2)  # the forkserver is up from here on
        rep = db.ingest([env / "in"], jobs=2, options={"report_pid": True, "delay": 0.1})
        assert rep["stored"] == 12
        assert [i["name"] for i in rep["items"]] == [f"s{i:03d}" for i in range(12)]
        pids = [db.get_fit(i)["config"]["pid"] for i in rep["fit_ids"]]
    # jobs=2: two fitting processes, this one and one worker
    assert os.getpid() in pids and len(set(pids)) == 2


def test_signature_dimension_conflict_stores_nothing(db: Any, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    import store_fakecore

    files = write_clouds(tmp_path / "in", 2)
    assert db.ingest([files[0]])["stored"] == 1
    before = snapshot(db)
    fit = store_fakecore.fit

    def longer(*args: Any, **kwargs: Any) -> Any:
        res = fit(*args, **kwargs)
        return replace(res, signature=np.append(res.signature, np.float32(1)))

    monkeypatch.setattr(store_fakecore, "fit", longer)
    rep = db.ingest([files[1]])
    assert rep["failed"] == 1 and "dimension 4" in rep["items"][0]["error"]
    db.index.save()
    assert snapshot(db) == before


# -- worker processes, as a script sees them ----------------------------------------------------
SCRIPT = r"""
import os, sys
from index import ShapeDB
print("ran", os.getpid(), flush=True)

def main():
    with ShapeDB(sys.argv[1], core="store_fakecore") as db:
        rep = db.ingest(sys.argv[3:], jobs=2, options={"delay": float(sys.argv[2])},
                        progress=lambda done, total, item: print("stored", os.getpid(), flush=True))
    print("done", rep["stored"], flush=True)

{call}
"""


def _script(tmp_path: Path, guarded: bool) -> Path:
    call = 'if __name__ == "__main__":\n    main()' if guarded else "main()"
    p = tmp_path / ("guarded.py" if guarded else "unguarded.py")
    p.write_text(SCRIPT.replace("{call}", call))
    return p


def _popen(args: list[str], **kw: Any) -> Any:
    import subprocess
    import sys

    from store_helpers import HERE, REPO

    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPELIB_")}
    env["PYTHONPATH"] = f"{HERE}:{REPO}"
    return subprocess.Popen([sys.executable, *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


@pytest.mark.slow
def test_a_guarded_script_ingests_in_parallel(tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 6)
    proc = _popen([str(_script(tmp_path, True)), str(tmp_path / "g.db"), "0.05",
                   *map(str, files)])
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[-1] == "done 6"
    # the script ran once (workers do not import it) and every item was stored here
    assert len([ln for ln in lines if ln.startswith("ran")]) == 1
    assert [ln for ln in lines if ln.startswith("stored")] == [f"stored {proc.pid}"] * 6


# the same work with no main guard, as ``python -c``, from standard input and as a notebook
# runs it (``exec`` of a cell in a module namespace): every line runs in the parent only
UNGUARDED = r"""
import json, os, sys
from index import ShapeDB
print("ran", os.getpid(), flush=True)
db_path, warm, *files = ARGS
with ShapeDB(db_path, core="store_fakecore") as db:
    db.ingest([warm], jobs=2)  # the forkserver is up from here on
    rep = db.ingest(files, jobs=2, options={"report_pid": True, "delay": 0.1})
    pids = [db.get_fit(i)["config"]["pid"] for i in rep["fit_ids"]]
print("done", rep["stored"], json.dumps(pids), flush=True)
"""
NOTEBOOK = r"""
import sys, types
cell = compile(sys.stdin.read(), "<cell>", "exec")
ns = types.ModuleType("__main__").__dict__  # a kernel's user namespace: no file, no spec
exec(cell, ns)
"""


def _unguarded_run(tmp_path: Path, how: str) -> tuple[Any, str]:
    warm = write_clouds(tmp_path / "warm", 2, start=100, prefix="w")[0].parent
    files = write_clouds(tmp_path / "in", 12)
    args = [str(tmp_path / f"{how}.db"), str(warm), *map(str, files)]
    code = UNGUARDED.replace("ARGS", repr(args))
    stdin = None
    if how == "script":
        p = tmp_path / "unguarded.py"
        p.write_text(code)
        cmd = [str(p)]
    elif how == "-c":
        cmd = ["-c", code]
    elif how == "stdin":
        cmd, stdin = ["-"], code
    else:  # notebook
        cmd, stdin = ["-c", NOTEBOOK], code
    proc = _popen(cmd, stdin=__import__("subprocess").PIPE)
    out, err = proc.communicate(stdin, timeout=300)
    return proc, out + err


@pytest.mark.slow
@pytest.mark.parametrize("how", ["script", "-c", "stdin", "notebook"])
def test_an_unguarded_script_ingests_in_parallel(tmp_path: Path, how: str) -> None:
    proc, text = _unguarded_run(tmp_path, how)
    assert proc.returncode == 0, text
    lines = text.splitlines()
    assert lines.count(f"ran {proc.pid}") == 1 and len([ln for ln in lines
                                                        if ln.startswith("ran")]) == 1, text
    done = [ln for ln in lines if ln.startswith("done")]
    assert len(done) == 1 and done[0].startswith("done 12 "), text
    pids = json.loads(done[0].split(" ", 2)[2])
    # two fitting processes, the script's and a worker that never ran the script
    assert proc.pid in pids and len(set(pids)) == 2, pids


REAL_CORE = r"""
import sys
import numpy as np
import shapelib
from index import ShapeDB
print("ran", flush=True)
for i in range(8):
    np.save(f"{sys.argv[1]}/g{i}.npy", shapelib.generate(
        "superquadric", size=(1.0, 0.8 - 0.05 * i, 0.5), eps=(0.4 + 0.1 * i, 1.2), n=1500,
        seed=i))
np.save(f"{sys.argv[3]}/w.npy", shapelib.generate("superquadric", n=300, seed=99))
fits = {}
for jobs in (2, 1):
    with ShapeDB(f"{sys.argv[2]}/j{jobs}.db") as db:
        db.ingest([sys.argv[3]], jobs=jobs)  # with jobs=2 the forkserver is up from here on
        rep = db.ingest([sys.argv[1]], jobs=jobs)
        print("done", jobs, rep["stored"], rep["failed"], flush=True)
        fits[jobs] = [(db.get_fit(i)["params"], db.get_fit(i)["signature"])
                      for i in rep["fit_ids"]]
print("same" if fits[1] == fits[2] else "DIFFERENT", flush=True)
"""


@pytest.mark.slow
def test_an_unguarded_script_ingests_generated_specimens_with_the_core(
        tmp_path: Path) -> None:
    # the real core from a script without the guard; jobs=1 and jobs=2 store the same fits
    # bit for bit (one BLAS thread in workers and here)
    for d in ("in", "db", "warm"):
        (tmp_path / d).mkdir()
    script = tmp_path / "real.py"
    script.write_text(REAL_CORE)
    proc = _popen([str(script), *(str(tmp_path / d) for d in ("in", "db", "warm"))])
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    assert out.splitlines() == ["ran", "done 2 8 0", "done 1 8 0", "same"], out + err
    assert "Traceback" not in err, err


def _descendants(pid: int) -> set[int]:
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        todo += [int(k) for k in kids if int(k) not in out]
        out.update(int(k) for k in kids)
    return out


def _alive(pid: int) -> bool:
    try:  # a zombie has exited; only init can still reap it
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_workers_exit_after_kill9_of_the_ingesting_process(tmp_path: Path) -> None:
    import signal
    import time

    files = write_clouds(tmp_path / "in", 40)
    proc = _popen([str(_script(tmp_path, True)), str(tmp_path / "k.db"), "0.5",
                   *map(str, files)])
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while True:  # a worker is up: a grandchild (script -> forkserver -> worker)
            kids = _descendants(proc.pid)
            direct = set(map(int, Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
                             .read_text().split()))
            if kids - direct:
                break
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "no worker started"
            time.sleep(0.1)
        assert proc.stdout is not None
        while not proc.stdout.readline().startswith("stored"):  # until it is ingesting
            assert proc.poll() is None, proc.communicate()[1]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        deadline = time.monotonic() + 30
        while any(_alive(p) for p in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in kids if _alive(p)], "processes outlived the ingest"
    finally:
        proc.kill()
        for p in kids:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_package_processes_get_no_main_module_and_others_keep_theirs() -> None:
    from multiprocessing import spawn

    from index.processes import MAIN_KEYS, PREFIX, package_context, package_processes

    ctx = package_context("spawn")
    p = ctx.Process(target=print, name="fit")
    assert p.name == f"{PREFIX}fit" and ctx.Process(target=print, name=p.name).name == p.name
    here = spawn.get_preparation_data("someone-else")
    assert set(MAIN_KEYS) & set(here), here  # pytest's own __main__, as multiprocessing has it
    assert not set(MAIN_KEYS) & set(spawn.get_preparation_data(p.name))
    assert here["sys_path"] == spawn.get_preparation_data(p.name)["sys_path"]
    with package_processes("Dask Worker process (from Nanny)"):
        assert not set(MAIN_KEYS) & set(
            spawn.get_preparation_data("Dask Worker process (from Nanny)"))
    assert set(MAIN_KEYS) & set(spawn.get_preparation_data("Dask Worker process (from Nanny)"))
