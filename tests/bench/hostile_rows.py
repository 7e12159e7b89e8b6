"""The rows of issue 17's table, run against a live ``shapelib serve`` (API key set) and the
CLI; used by ``bench_faults.py --only hostile``.

Each row records the answer (status or exit code), the wall time, the peak resident memory
of the server and its fit children above their level before the request (sampled every
20 ms), and whether anything was stored.  The server runs with a 3 s fit time limit and a
2 s body timeout so that those rows finish quickly.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path[:0] = [str(REPO / "tests" / "index"), str(REPO)]

import process_trials as pt  # noqa: E402

KEY = "bench-key"


def _rss(pid: int) -> float:
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0.0
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total / 2**20


class Sampler:
    """Peak RSS (MB) of a process tree while a block runs."""

    def __init__(self, pid: int) -> None:
        self.pid, self.peak, self._stop = pid, 0.0, threading.Event()

    def __enter__(self) -> Sampler:
        self.base = _rss(self.pid)
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, _rss(self.pid))

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, _rss(self.pid))


# -- files ----------------------------------------------------------------------------------

def _glb(g: dict[str, Any], binary: bytes) -> bytes:
    js = json.dumps(g).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack(
        "<I4s", len(binary), b"BIN\0") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _sphere() -> tuple[dict[str, Any], bytes]:
    import trimesh

    data = bytes(trimesh.creation.icosphere(subdivisions=3).export(file_type="glb"))
    (n,) = struct.unpack_from("<I", data, 12)
    rest = data[20 + n:]
    (m,) = struct.unpack_from("<I", rest, 0)
    return json.loads(data[20:20 + n]), rest[8:8 + m]


def glb_instances(n: int) -> bytes:
    g, b = _sphere()
    g["nodes"] = [{"mesh": 0, "translation": [i, 0, 0]} for i in range(n)]
    g["scenes"] = [{"nodes": list(range(n))}]
    return _glb(g, b)


def glb_texture(side: int = 12000) -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    comp = zlib.compressobj(9)
    idat = b"".join(comp.compress(b"\0" * (side + 1) * 500) for _ in range(side // 500))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0,
                                                              0, 0))
           + chunk(b"IDAT", idat + comp.flush()) + chunk(b"IEND", b""))
    g, b = _sphere()
    b += b"\0" * (-len(b) % 4)
    g["bufferViews"].append({"buffer": 0, "byteOffset": len(b), "byteLength": len(png)})
    g["buffers"][0]["byteLength"] = len(b) + len(png)
    g["images"] = [{"bufferView": len(g["bufferViews"]) - 1, "mimeType": "image/png"}]
    g["textures"] = [{"source": 0}]
    g["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    g["meshes"][0]["primitives"][0]["material"] = 0
    return _glb(g, b + png)


JUNK_PLY = (b"ply\nformat binary_little_endian 1.0\nelement junk 1\nelement vertex 4\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 48)


def xyz(seed: int, n: int = 400) -> bytes:
    pts = np.random.default_rng(seed).normal(size=(n, 3)) * [3, 2, 1]
    return "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pts).encode()


# -- rows -----------------------------------------------------------------------------------

def _count(url: str) -> int:
    import httpx

    return len(httpx.get(url + "/specimens", params={"limit": 1000}, timeout=30)
               .json()["specimens"])


def _row(what: str, pid: int, url: str, fn: Any) -> dict[str, Any]:
    before = _count(url)
    t0 = time.perf_counter()
    with Sampler(pid) as s:
        answer = fn()
    dt = time.perf_counter() - t0
    return {"what": what, "answer": answer, "seconds": round(dt, 2),
            "peak_rss_mb": round(max(s.peak - s.base, 0.0)), "stored": _count(url) - before}


def _raw(url: str, head: bytes, body: bytes, wait: float) -> str:
    """Send ``head`` and part of a body on a raw socket; the status line, or what happened."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=wait + 5) as s:
        s.sendall(head + body)
        try:
            line = s.recv(200).split(b"\r\n")[0].decode()
        except TimeoutError:
            return f"no answer in {wait + 5:g} s"
    return line.split(" ", 2)[1] if line.startswith("HTTP/") else line or "closed"


def server_rows(tmp: Path) -> list[dict[str, Any]]:
    import httpx

    tmp.mkdir(parents=True, exist_ok=True)
    proc, url = pt._serve(tmp, SHAPELIB_API_KEY=KEY, SHAPELIB_FIT_TIMEOUT_S="3",
                          SHAPELIB_BODY_TIMEOUT_S="2")
    pid = proc.pid
    auth = {"X-API-Key": KEY}
    rows: list[dict[str, Any]] = []
    try:
        for i in range(3):  # something to search, and a warm forkserver
            r = httpx.post(url + "/specimens", files={"file": (f"ref{i}.xyz", xyz(i))},
                           headers=auth, timeout=120)
            assert r.status_code == 201, r.text

        def post(route: str, name: str, data: bytes, key: bool = False,
                 form: dict[str, Any] | None = None) -> Any:
            return httpx.post(url + route, files={"file": (name, data)}, data=form or {},
                              headers=auth if key else {}, timeout=120).status_code

        g5k, g200k, tex = glb_instances(5000), glb_instances(200_000), glb_texture()
        rows.append(_row("GLB instancing bomb, 5,000 nodes, POST /search (no key)", pid, url,
                         lambda: post("/search", "b.glb", g5k)))

        def four() -> str:
            out: list[Any] = []
            ts = [threading.Thread(target=lambda: out.append(post("/search", "b.glb", g5k)))
                  for _ in range(4)]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            return ",".join(map(str, sorted(out)))

        rows.append(_row("the same, four at once", pid, url, four))
        rows.append(_row("GLB, 200,000 nodes (10 MB), POST /specimens", pid, url,
                         lambda: post("/specimens", "b.glb", g200k, key=True)))
        rows.append(_row("12000 x 12000 PNG texture in a GLB, POST /search", pid, url,
                         lambda: post("/search", "t.glb", tex)))
        rows.append(_row("binary PLY, property-less element, POST /search", pid, url,
                         lambda: post("/search", "j.ply", JUNK_PLY)))
        rows.append(_row("options GA 1e6 x 1e6, POST /specimens", pid, url,
                         lambda: post("/specimens", "g.xyz", xyz(10), key=True, form={
                             "options": '{"optimizer": "ga", "generations": 1000000, '
                                        '"population": 1000000}'})))

        blocked: dict[str, Any] = {}

        def long_fit_and_delete() -> str:
            th = threading.Thread(target=lambda: blocked.update(
                slow=post("/specimens", "slow.xyz", xyz(11, 600), key=True,
                          form={"options": pt.SLOW_GA})))
            th.start()
            time.sleep(1.0)  # the slow fit is running in its child
            sid = httpx.get(url + "/specimens").json()["specimens"][0]["id"]
            t0 = time.perf_counter()
            d = httpx.delete(f"{url}/specimens/{sid}", headers=auth, timeout=60).status_code
            blocked["delete_s"] = round(time.perf_counter() - t0, 3)
            th.join()
            return f"fit {blocked['slow']}, DELETE {d} in {blocked['delete_s']} s"

        rows.append(_row("GA fit over the 3 s limit, and a DELETE meanwhile", pid, url,
                         long_fit_and_delete))
        rows[-1]["stored"] += 1  # the DELETE removed one specimen on purpose
        rows.append(_row("GET /fits?specimen_id=2^63", pid, url, lambda: httpx.get(
            url + "/fits", params={"specimen_id": 2**63}).status_code))
        deep = '{"a": ' + "[" * 5000 + "]" * 5000 + "}"
        rows.append(_row("5,000-deep meta", pid, url, lambda: post(
            "/specimens", "d.xyz", xyz(12), key=True, form={"meta": deep})))
        rows.append(_row("5,000-deep options", pid, url, lambda: post(
            "/specimens", "d.xyz", xyz(12), key=True, form={"options": deep})))
        rows.append(_row('meta {"a": NaN}', pid, url, lambda: post(
            "/specimens", "n.xyz", xyz(13), key=True, form={"meta": '{"a": NaN}'})))
        rows.append(_row("2,000-character name from the file name", pid, url, lambda: post(
            "/specimens", "x" * 2000 + ".xyz", xyz(14), key=True)))
        rows.append(_row("U+202E in the label", pid, url, lambda: post(
            "/specimens", "l.xyz", xyz(15), key=True, form={"label": "evil\u202egpj"})))
        rows.append(_row("two files in one field", pid, url, lambda: httpx.post(
            url + "/specimens", headers=auth, timeout=30,
            files=[("file", ("a.xyz", xyz(16))), ("file", ("b.xyz", xyz(17)))]).status_code))
        head = (b"POST /specimens HTTP/1.1\r\nHost: x\r\nContent-Length: 4000000\r\n"
                b"Content-Type: multipart/form-data; boundary=x\r\n\r\n")
        rows.append(_row("no key, 100 kB into a declared 4 MB body", pid, url,
                         lambda: _raw(url, head, b"\0" * 100_000, 3)))
        keyed = head.replace(b"Host: x\r\n", f"Host: x\r\nX-API-Key: {KEY}\r\n".encode())
        rows.append(_row("key, body stalls after 100 kB (body timeout 2 s)", pid, url,
                         lambda: _raw(url, keyed, b"\0" * 100_000, 4)))

        def reuse() -> str:
            with httpx.Client(base_url=url, timeout=30) as c:
                a = c.get("/fits", params={"specimen_id": 2**63}).status_code
                b = c.get("/specimens").status_code
            return f"{a} then {b}"

        rows.append(_row("next request on a keep-alive connection after an error", pid, url,
                         reuse))
    finally:
        proc.terminate()
        proc.wait(30)
    return rows


def cli_rows(tmp: Path) -> list[dict[str, Any]]:
    rows = []
    (tmp / "zero.ply").symlink_to("/dev/zero")
    os.mkfifo(tmp / "scan.ply")
    for what, name in (("shapelib fit zero.ply (-> /dev/zero)", "zero.ply"),
                       ("shapelib fit scan.ply (a FIFO)", "scan.ply"),
                       ("shapelib fit junk.ply (property-less element)", "junk.ply")):
        if name == "junk.ply":
            (tmp / name).write_bytes(JUNK_PLY)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", pt.CLI, "fit", str(tmp / name)],
                           env=pt._env(), capture_output=True, text=True, timeout=60)
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        rows.append({"what": what, "answer": f"exit {r.returncode}, {len(err)} line(s)"
                     + (", traceback" if "Traceback" in r.stderr else ""),
                     "seconds": round(time.perf_counter() - t0, 2), "peak_rss_mb": None,
                     "stored": 0})
    return rows


def storage_rows(tmp: Path) -> list[dict[str, Any]]:
    """A 0-byte database file, and a database whose file, index folder and folder are
    read-only (for the commands: see ``process_trials.drop_write_override``)."""
    import stat

    from store_helpers import FAKE, cloud

    from index import ShapeDB

    def cli(*args: str) -> tuple[subprocess.CompletedProcess[str], float]:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", pt.CLI, *args],
                           env=pt._env(SHAPELIB_CORE=FAKE), capture_output=True, text=True,
                           timeout=120, preexec_fn=pt.drop_write_override)
        return r, round(time.perf_counter() - t0, 2)

    def answer(r: subprocess.CompletedProcess[str]) -> str:
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        return (f"exit {r.returncode}, {len(err)} error line(s)"
                + (", traceback" if "Traceback" in r.stderr else ""))

    def files(d: Path) -> dict[str, bytes]:
        return {str(p): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}

    rows = []
    zero = tmp / "zero"
    zero.mkdir()
    (zero / "lib.db").write_bytes(b"")
    for cmd in (["list"], ["ingest", str(tmp / "new.npy")]):
        np.save(tmp / "new.npy", cloud(1))
        r, sec = cli(*cmd, "--db", str(zero / "lib.db"))
        rows.append({"what": f"shapelib {cmd[0]} on a 0-byte database file",
                     "answer": answer(r), "seconds": sec, "peak_rss_mb": None,
                     "stored": int(sorted(p.name for p in zero.iterdir()) != ["lib.db"]
                                   or (zero / "lib.db").stat().st_size != 0)})
    ro = tmp / "ro"
    ro.mkdir()
    with ShapeDB(ro / "lib.db", core=FAKE) as db:
        for i in range(5):
            db.ingest_points(cloud(i), name=f"s{i}")
    paths = [*ro.rglob("*"), ro]
    for p in paths:
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    try:
        before = files(ro)
        reads = [cli(*cmd, "--db", str(ro / "lib.db"))
                 for cmd in (["list"], ["query", "--fit", "1"], ["show", "s1"], ["check"])]
        rows.append({"what": "shapelib list, query, show, check on a read-only folder",
                     "answer": "exit " + ",".join(str(r.returncode) for r, _ in reads),
                     "seconds": max(s for _, s in reads), "peak_rss_mb": None,
                     "stored": int(files(ro) != before)})
        r, sec = cli("ingest", str(tmp / "new.npy"), "--db", str(ro / "lib.db"))
        rows.append({"what": "shapelib ingest into a read-only folder", "answer": answer(r),
                     "seconds": sec, "peak_rss_mb": None, "stored": int(files(ro) != before)})
    finally:
        for p in paths:
            p.chmod(p.stat().st_mode | stat.S_IWUSR)
    return rows


def process_rows(tmp: Path, trials: int) -> list[dict[str, Any]]:
    rows = []
    for what, fn in (
            ("kill -9 of shapelib ingest --jobs 2", lambda t: pt.kill_ingest_orphans_trial(
                tmp, jobs=2, trial=t)),
            ("kill -9 of shapelib serve mid-fit", lambda t: pt.server_fault_trial(
                tmp, how="kill9", trial=t)),
            ("SIGTERM of shapelib serve mid-fit", lambda t: pt.server_fault_trial(
                tmp, how="sigterm", trial=t))):
        rs = [fn(t) for t in range(trials)]
        exit_s = [r["exit_s"] for r in rs if "exit_s" in r]
        answer = f"{sum(r['orphans'] for r in rs)} orphans in {trials} trials"
        if what.startswith("SIGTERM"):
            answer += f", exit in <= {max(exit_s):.1f} s"
        rows.append({"what": what, "answer": answer, "seconds": None, "peak_rss_mb": None,
                     "stored": None, "trials": rs,
                     "ok": all(r["ok"] for r in rs)})
    return rows


def run(trials: int) -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="bench-hostile-") as t:
        tmp = Path(t)
        rows = server_rows(tmp / "srv")
        rows += cli_rows(tmp)
        rows += storage_rows(tmp)
        rows += process_rows(tmp, trials)
    return rows


DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- hostile:begin (bench_faults.py --only hostile) -->", "<!-- hostile:end -->"


def render(payload: dict[str, Any]) -> str:
    """The markdown table of ``results/hostile.json``."""
    m = payload.get("machine", {})
    out = [f"`{payload['command']}` ({m.get('cores', m.get('cpus', '?'))} cores shared with "
           f"other work, {m.get('date', '?')}); peak RSS is the server and its fit children "
           "above their level before the request.", "",
           "| input or fault | answer | seconds | peak RSS (MB) | stored |",
           "| --- | --- | --- | --- | --- |"]
    for r in payload["rows"]:
        cells = [r["what"], r["answer"], r["seconds"], r["peak_rss_mb"], r["stored"]]
        out.append("| " + " | ".join("-" if c is None else str(c) for c in cells) + " |")
    return "\n".join(out)


def update_doc(payload: dict[str, Any]) -> None:
    """Replace the generated section of docs/reliability.md."""
    text = DOC.read_text()
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n{render(payload)}\n{END}{tail}")
