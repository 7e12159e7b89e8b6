"""Helpers shared by the benchmark scripts: machine description, tables, JSON output."""

from __future__ import annotations

import json
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
REPO = Path(__file__).resolve().parents[2]
HOST = "127.0.0.1"  # benchmarks only ever talk to loopback


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d")}


def pin_one_core() -> bool:
    """Run this process on a single core (Linux); True if it worked."""
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        return True
    except (AttributeError, OSError):
        return False


def table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    """A GitHub-markdown table of ``rows`` restricted to ``cols``."""
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)

    out = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for r in rows:
        out.append("| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |")
    return "\n".join(out)


def write_json(name: str, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus the machine) to results/<name>.json atomically."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"machine": machine(), **payload}, indent=2))
    os.replace(tmp, path)
    return path


def free_port() -> int:
    """A free TCP port on loopback."""
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def start_server(db_path: Path, port: int) -> subprocess.Popen[bytes]:
    """The HTTP API on ``HOST:port`` over ``db_path``, in a subprocess, with a clean env."""
    code = ("import uvicorn; from api.app import create_app; from api.settings import "
            f"ApiSettings; uvicorn.run(create_app(ApiSettings(db={str(db_path)!r})), "
            f"host={HOST!r}, port={port}, log_level='warning', access_log=False)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_MAX_UPLOAD_MB",
                "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_JOBS_PATH"):
        env.pop(var, None)
    return subprocess.Popen([sys.executable, "-c", code], env=env, cwd=str(REPO))


def start_serve(db_path: Path, port: int, workers: int = 1) -> subprocess.Popen[bytes]:
    """``shapelib serve --db db_path --port port --workers N`` in a subprocess, clean env:
    the server exactly as the command line starts it."""
    code = "import sys; from api.cli import main; sys.argv[0] = 'shapelib'; main()"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_MAX_UPLOAD_MB",
                "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_JOBS_PATH", "SHAPELIB_WORKERS"):
        env.pop(var, None)
    return subprocess.Popen([sys.executable, "-c", code, "serve", "--db", str(db_path),
                             "--host", HOST, "--port", str(port), "--workers", str(workers),
                             "--log-level", "warning"], env=env, cwd=str(REPO))


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` and its live children (Linux /proc)."""
    try:
        tick = os.sysconf("SC_CLK_TCK")
        pids = [pid]
        kids = Path(f"/proc/{pid}/task/{pid}/children")
        if kids.exists():
            pids += [int(p) for p in kids.read_text().split()]
        total = 0
        for p in pids:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime, stime
        return total / tick
    except (OSError, ValueError, AttributeError):
        return None


def wait_up(base: str, proc: subprocess.Popen[bytes], timeout: float = 120.0) -> None:
    """Poll ``base``/health until it answers 200 (or the server exits, or time runs out)."""
    import httpx

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"server exited with {proc.returncode}")
        try:
            if httpx.get(base + "/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise SystemExit("server did not start")
