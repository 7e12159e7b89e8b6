"""The local executor's scheduling (this process fits too) and the ingest writer's checks."""

from __future__ import annotations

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
    import os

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
