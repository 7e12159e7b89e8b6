"""Crash safety (kill -9 during ingest), concurrent writers, parallel workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import HERE, REPO, write_clouds

from index.db import read_session
from index.models import Experiment, Scan, Specimen

N_FILES = 40

INGEST = """
import sys
from index import ShapeDB
db = ShapeDB(sys.argv[1], index_dir=sys.argv[2], core="store_fakecore")
rep = db.ingest(sys.argv[4:], options={{"delay": float(sys.argv[3])}}, save_every=1,
                jobs={jobs},
                progress=lambda done, total, item: print(item["status"], flush=True))
db.close()
print(rep["stored"], rep["exists"], rep["failed"], flush=True)
sys.exit(1 if rep["failed"] else 0)
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO), env.get("PYTHONPATH", "")])
    return env


def _start(backend: Any, files: list[Path], delay: float,
           jobs: int = 1) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", INGEST.format(jobs=jobs), backend.url("k"),
         str(backend.index_dir("k")), str(delay), *map(str, files)], env=_env(),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _consistent(backend: Any) -> int:
    """Assert the store is consistent; return the number of stored fits."""
    with backend.open("k") as db:
        rep = db.check()
        assert rep["ok"], rep
        with read_session(db.engine) as s:
            n_spec = s.query(Specimen).count()
            n_scan = s.query(Scan).count()
            n_fit = s.query(Experiment).count()
        assert n_spec == n_scan == n_fit  # one transaction per specimen: never half stored
        for f in db.list_fits():
            sig = np.asarray(db.get_fit(f["fit_id"])["signature"], np.float32)
            hit = db.query_vector(sig, space="fake-3d-v1", k=1)[0]
            assert hit["fit_id"] == f["fit_id"] and hit["distance"] == 0
        return n_fit


@pytest.mark.slow
def test_kill9_during_ingest_leaves_consistent_store(backend: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", N_FILES)
    rng = np.random.default_rng(1234)
    counts = []
    for _ in range(4):
        proc = _start(backend, files, delay=0.03)
        # kill after a random number of stored items plus a random fraction of the next one
        # (counting items, not seconds, so a slow machine does not move the kills)
        assert proc.stdout is not None
        want, seen = int(rng.integers(1, 8)), 0
        while seen < want:
            line = proc.stdout.readline()
            assert line, "ingest ended before the kill"
            seen += line.strip() == "stored"
        time.sleep(float(rng.uniform(0.0, 0.04)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        counts.append(_consistent(backend))
    assert counts == sorted(counts)
    print("fits stored when killed:", counts)
    proc = _start(backend, files, delay=0.03)  # same options: same fits
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    stored, exists, failed = map(int, out.split()[-3:])
    assert stored + exists == N_FILES and exists == counts[-1]
    assert _consistent(backend) == N_FILES
    # the kills did land mid-ingest: after the first commit, before the last
    assert 0 < counts[0] < N_FILES


@pytest.mark.slow
def test_two_concurrent_ingests(backend: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 30)
    backend.open("k").close()
    a = _start(backend, files[:20], delay=0.01)
    b = _start(backend, files[10:], delay=0.01)
    outs = [p.communicate(timeout=180) for p in (a, b)]
    for p, (_out, err) in zip((a, b), outs, strict=True):
        assert p.returncode == 0, err
        assert "locked" not in err
    assert _consistent(backend) == 30


def test_parallel_workers(tmp_path: Path, env: Any, backend: Any) -> None:
    files = write_clouds(tmp_path / "in", 8)
    (tmp_path / "in" / "bad.txt").write_text("x y z\n")
    with backend.open("p") as db:
        rep = db.ingest([tmp_path / "in"], jobs=2)
        assert (rep["stored"], rep["failed"]) == (8, 1)
        names = [i["name"] for i in rep["items"] if i["status"] == "stored"]
        assert names == [p.stem for p in files]  # results come back in input order
        assert db.ingest([tmp_path / "in"], jobs=2)["exists"] == 8
        assert db.check()["ok"]
