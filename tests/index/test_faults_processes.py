"""Issue 17: no process outlives a killed ingest or server, and SIGTERM stops a server that
is fitting within seconds (counted with psutil, see process_trials.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("psutil", reason="psutil counts the processes")
from process_trials import kill_ingest_orphans_trial, server_fault_trial  # noqa: E402


def test_kill9_ingest_with_workers_leaves_no_process(tmp_path: Path) -> None:
    res = kill_ingest_orphans_trial(tmp_path, jobs=2)
    assert res["landed"] and res["children"] >= 2, res  # the forkserver and a worker
    assert res["orphans"] == 0, res


@pytest.mark.parametrize("how", ["kill9", "sigterm"])
def test_server_mid_fit(tmp_path: Path, how: str) -> None:
    pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")
    res = server_fault_trial(tmp_path, how=how)
    assert res["landed"], res
    assert res["orphans"] == 0, res
    if how == "sigterm":
        assert res["exit_s"] < 10.0, res
