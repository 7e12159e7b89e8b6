"""Process-level fault trials (issue 17), shared by the tests and ``bench_faults.py``:

* ``kill -9`` of ``shapelib ingest --jobs N`` (fake core, slow fits): every process it
  started (workers, the forkserver) must be gone within a few seconds;
* ``kill -9`` of ``shapelib serve`` while it fits an upload in a child: the same;
* SIGTERM of ``shapelib serve`` while a long fit runs: the server exits within seconds.

Processes are found as descendants of the killed one (psutil), recorded *before* the kill.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CLI = "from api.cli import main; main()"


PR_CAPBSET_DROP, CAP_DAC_OVERRIDE = 24, 1


def drop_write_override() -> None:
    """``preexec_fn`` of a child that file permissions must bind: as root (which ignores
    them) drop ``CAP_DAC_OVERRIDE`` from the bounding set before the ``exec``, so that
    ``chmod a-w`` means read-only for the child, as for any other user."""
    if os.geteuid() == 0:
        import ctypes

        if ctypes.CDLL(None, use_errno=True).prctl(PR_CAPBSET_DROP, CAP_DAC_OVERRIDE,
                                                   0, 0, 0) != 0:
            os._exit(97)


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO), env.get("PYTHONPATH", "")])
    for var in ("SHAPELIB_API_KEY", "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_JOBS_PATH"):
        env.pop(var, None)
    env.update(extra)
    return env


def _descendants(pid: int) -> list[Any]:
    import psutil

    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _survivors(procs: list[Any], wait_s: float) -> list[int]:
    """Pids among ``procs`` still alive after ``wait_s`` seconds (zombies count as gone)."""
    import psutil

    deadline = time.monotonic() + wait_s
    alive = list(procs)
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if _running(p, psutil)]
        if alive:
            time.sleep(0.1)
    return [p.pid for p in alive if _running(p, psutil)]


def _running(p: Any, psutil: Any) -> bool:
    try:
        return bool(p.is_running() and p.status() != psutil.STATUS_ZOMBIE)
    except psutil.NoSuchProcess:
        return False


def _reap(pids: list[int]) -> None:
    for pid in pids:  # leave nothing behind, whatever the trial found
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


def kill_ingest_orphans_trial(tmp: Path, *, jobs: int = 2, trial: int = 0,
                              wait_s: float = 10.0) -> dict[str, Any]:
    """``kill -9`` an ingest with ``jobs`` fits at a time once its workers run; count the
    processes it started that are still alive ``wait_s`` seconds later."""
    d = tmp / f"orph{trial}"
    (d / "in").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(trial)
    for i in range(40):
        np.save(d / "in" / f"s{i:02d}.npy", rng.normal(size=(120, 3)) * [3, 2, 1])
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI, "ingest", str(d / "in"), "--jobs", str(jobs),
         "--db", str(d / "lib.db"), "--option", "delay=0.2"],
        env=_env(SHAPELIB_CORE="store_fakecore"), stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    # wait until a few fits are stored: the workers are running then
    seen = 0
    while seen < 3:
        line = proc.stdout.readline()
        if not line:
            break
        seen += line.startswith("stored")
    kids = _descendants(proc.pid)
    landed = proc.poll() is None
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGKILL)
    proc.communicate()
    left = _survivors(kids, wait_s)
    _reap(left)
    return {"kind": "kill9_ingest_jobs", "trial": trial, "landed": landed,
            "children": len(kids), "orphans": len(left), "ok": landed and not left}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(d: Path, **env: str) -> tuple[subprocess.Popen[str], str]:
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI, "serve", "--port", str(port), "--db", str(d / "lib.db"),
         "--log-level", "warning"], env=_env(**env), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, text=True)
    url = f"http://127.0.0.1:{port}"
    import httpx

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/health", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the server did not start")


SLOW_GA = '{"optimizer": "ga", "population": 2000, "generations": 100}'


def _slow_upload(url: str, out: dict[str, Any]) -> None:
    import httpx

    pts = np.random.default_rng(0).normal(size=(600, 3)) * [3, 2, 1]
    body = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pts).encode()
    try:
        out["status"] = httpx.post(url + "/specimens", files={"file": ("slow.xyz", body)},
                                   data={"options": SLOW_GA}, timeout=120).status_code
    except httpx.HTTPError as exc:
        out["status"] = type(exc).__name__


def _wait_fit_child(server_pid: int, timeout: float = 60.0) -> list[Any]:
    """The server's descendants once a fit child (named ``shapelib-fit``... or any
    grandchild of the forkserver) is running."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = _descendants(server_pid)
        if any(k.ppid() != server_pid for k in kids):  # forkserver -> fit child
            return kids
        time.sleep(0.05)
    return _descendants(server_pid)


def server_fault_trial(tmp: Path, *, how: str, trial: int = 0,
                       wait_s: float = 10.0) -> dict[str, Any]:
    """``how="kill9"``: kill -9 the server mid-fit, count orphans; ``how="sigterm"``: SIGTERM
    it mid-fit and measure how long it takes to exit (and count what is left)."""
    d = tmp / f"srv-{how}{trial}"
    d.mkdir(parents=True, exist_ok=True)
    proc, url = _serve(d)
    out: dict[str, Any] = {}
    th = threading.Thread(target=_slow_upload, args=(url, out), daemon=True)
    th.start()
    kids = _wait_fit_child(proc.pid)
    landed = proc.poll() is None and len(kids) >= 2
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGKILL if how == "kill9" else signal.SIGTERM)
    try:
        proc.wait(30)
        exit_s = time.perf_counter() - t0
    except subprocess.TimeoutExpired:
        exit_s = float("inf")
        proc.kill()
        proc.wait()
    left = _survivors(kids, wait_s)
    _reap(left)
    th.join(5)
    row = {"kind": f"{how}_serve_mid_fit", "trial": trial, "landed": landed,
           "children": len(kids), "orphans": len(left), "exit_s": round(exit_s, 2),
           "upload_answer": out.get("status")}
    row["ok"] = landed and not left and (how == "kill9" or exit_s < 10.0)
    return row
