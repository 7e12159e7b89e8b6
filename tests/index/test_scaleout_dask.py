"""Ingest on a Dask cluster: workers only fit, the coordinator writes (issue 7).

A LocalCluster on 127.0.0.1 (process workers, no dashboard) stands in for a real cluster.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import pytest
from store_helpers import write_clouds

from index import BadRequest
from index.executors import SCHEDULER_KWARGS

distributed = pytest.importorskip(
    "distributed", reason="the dask extra (dask[distributed]) is not installed")


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Address of a module-wide LocalCluster whose workers can import the fake core."""
    from store_helpers import HERE, REPO

    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO), old or ""])
    try:
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR,
            scheduler_kwargs=SCHEDULER_KWARGS)
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
    with cluster:
        yield cluster.scheduler_address


def _signatures(db: Any) -> dict[str, list[float]]:
    return {f["name"]: db.get_fit(f["fit_id"])["signature"] for f in db.list_fits()}


def test_dask_scheduler_matches_local_ingest(backend: Any, env: Path, scheduler: str) -> None:
    files = write_clouds(env / "in", 10)
    (env / "in" / "bad.txt").write_text("x y z\n")
    opts = {"report_pid": True}
    with backend.open("d") as db:
        rep = db.ingest([env / "in"], executor="dask", scheduler=scheduler, options=opts)
        assert (rep["stored"], rep["failed"]) == (10, 1)
        assert [i["name"] for i in rep["items"] if i["status"] == "stored"] == \
            [p.stem for p in files]  # input order, as with local workers
        pids = {db.get_fit(i)["config"]["pid"] for i in rep["fit_ids"]}
        assert os.getpid() not in pids  # fitted on the workers ...
        assert db.check()["ok"]  # ... written here, consistently
        again = db.ingest([env / "in"], executor="dask", scheduler=scheduler, options=opts)
        assert (again["stored"], again["exists"]) == (0, 10)
        dask_sigs = _signatures(db)
    with backend.open("l") as db:
        db.ingest([env / "in"], options=opts)
        assert _signatures(db) == dask_sigs  # same fits as in process


def test_cli_dask_scheduler(cli_runner: Any, env: Path, scheduler: str) -> None:
    write_clouds(env / "in", 4)
    res = cli_runner("ingest", str(env / "in"), "--executor", "dask", "--scheduler", scheduler,
                     "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["stored"] == 4
    bad = cli_runner("ingest", str(env / "in"), "--scheduler", scheduler)
    assert bad.exit_code == 2 and "--executor dask" in bad.output


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_dask_local_cluster(backend: Any, env: Path) -> None:
    # no address: ingest starts (and stops) its own LocalCluster of two worker processes
    write_clouds(env / "in", 6)
    with backend.open("c") as db:
        rep = db.ingest([env / "in"], executor="dask", jobs=2, options={"report_pid": True})
        assert rep["stored"] == 6
        pids = {db.get_fit(i)["config"]["pid"] for i in rep["fit_ids"]}
        assert os.getpid() not in pids
        assert db.check()["ok"]


def test_executor_arguments_checked(db: Any, tmp_path: Path) -> None:
    with pytest.raises(BadRequest, match="executor"):
        db.ingest([tmp_path], executor="spark")
    with pytest.raises(BadRequest, match="scheduler"):
        db.ingest([tmp_path], scheduler="tcp://127.0.0.1:8786")


DASK_UNGUARDED = r"""
import json, os, sys
from index import ShapeDB
print("ran", os.getpid(), flush=True)
with ShapeDB(sys.argv[1], core="store_fakecore") as db:
    rep = db.ingest(sys.argv[2:], jobs=2, executor="dask", options={"report_pid": True})
    pids = [db.get_fit(i)["config"]["pid"] for i in rep["fit_ids"]]
print("done", rep["stored"], json.dumps(pids), flush=True)
"""


@pytest.mark.slow
def test_dask_local_cluster_from_an_unguarded_script(tmp_path: Path) -> None:
    # the LocalCluster's worker processes do not run the script (a Nanny whose worker ran
    # this top-level ingest again failed to start)
    import subprocess
    import sys

    from store_helpers import HERE, REPO

    files = write_clouds(tmp_path / "in", 4)
    script = tmp_path / "unguarded_dask.py"
    script.write_text(DASK_UNGUARDED)
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPELIB_")}
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO)])
    proc = subprocess.run([sys.executable, str(script), str(tmp_path / "d.db"),
                           *map(str, files)], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith("ran "), proc.stdout
    n, pids = lines[1].split(" ", 2)[1:]
    assert n == "4" and int(lines[0].split()[1]) not in json.loads(pids), proc.stdout
