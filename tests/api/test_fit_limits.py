"""Issue 17: every fit the server runs goes through the same time-limited children as uploads,
outside the write lock: reruns (``POST /fits/{id}/rerun``), fit previews (``POST /fit``
jobs) and query fits (``POST /search``)."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest

pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")

# a GA fit of ~5 s of one core, inside the option budgets
SLOW_GA = json.dumps({"optimizer": "ga", "population": 2000, "generations": 100})


def _wait_for_child(lib: Any, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not any(p.pid for p in lib.fits._live) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert lib.fits._live, "no fit child started"


def _slow_stored(h: Any, client: Any) -> int:
    r = client.post("/specimens", data={"options": SLOW_GA},
                    files={"file": ("slow.xyz", h.xyz_bytes(h.cloud(8, n=600)))})
    assert r.status_code == 201, r.text
    return int(r.json()["fit_id"])


def test_a_rerun_fits_outside_the_write_lock(h: Any, make_client: Any) -> None:
    """While a slow rerun fits (in a child), a delete is answered at once; the rerun is then
    stored and matches."""
    client = make_client()
    other = h.upload(client, "other", h.cloud(7, n=300))
    fit_id = _slow_stored(h, client)
    lib = client.app.state.services.library
    out: dict[str, Any] = {}
    t = threading.Thread(target=lambda: out.update(r=client.post(f"/fits/{fit_id}/rerun")))
    t.start()
    _wait_for_child(lib)
    t0 = time.perf_counter()
    r = client.delete(f"/specimens/{other['specimen_id']}")
    dt = time.perf_counter() - t0
    still = bool(lib.fits._live)
    t.join(60)
    assert r.status_code == 200, r.text
    assert still, "the rerun ended before the delete: the test proves nothing"
    assert dt < 1.0, f"the delete waited {dt:.1f} s for the rerun"
    assert out["r"].status_code == 200, out["r"].text
    assert out["r"].json()["match"] is True


def test_a_rerun_over_the_time_limit_is_422_and_stores_nothing(h: Any,
                                                                make_client: Any) -> None:
    client = make_client()
    fit_id = _slow_stored(h, client)
    lib = client.app.state.services.library
    lib.fits.timeout_s = 1.0  # the stored fit took ~5 s; so does its rerun
    n_before = len(client.get("/fits", params={"all_fits": "true"}).json()["fits"])
    t0 = time.perf_counter()
    r = client.post(f"/fits/{fit_id}/rerun")
    assert time.perf_counter() - t0 < 3.0
    h.assert_error(r, 422, "time limit of 1 s")
    assert len(client.get("/fits", params={"all_fits": "true"}).json()["fits"]) == n_before
    assert lib.fits._live == set()


def test_a_preview_over_the_time_limit_fails_its_job_with_422(h: Any,
                                                               make_client: Any) -> None:
    client = make_client(fit_timeout_s=1.5)
    r = client.post("/fit", data={"options": SLOW_GA},
                    files={"file": ("slow.xyz", h.xyz_bytes(h.cloud(9, n=600)))})
    assert r.status_code == 202, r.text
    url = r.json()["url"]
    deadline = time.monotonic() + 60
    while (job := client.get(url).json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline, job
        time.sleep(0.1)
    assert job["status"] == "failed", job
    err = job["error"]
    assert err["status"] == 422 and "time limit of 1.5 s" in err["message"], err


def test_a_preview_fits_in_a_child(h: Any, make_client: Any) -> None:
    client = make_client()
    lib = client.app.state.services.library
    seen: list[Any] = []
    real = lib.fits.run

    def spy(fn: Any, *args: Any, **kw: Any) -> Any:
        seen.append(fn.__name__)
        return real(fn, *args, **kw)

    lib.fits.run = spy  # type: ignore[method-assign]
    r = client.post("/fit", data={"model": "extended", "control_points": "1,3"},
                    files={"file": ("e.xyz", h.xyz_bytes(h.cloud(3, n=500)))})
    assert r.status_code == 202, r.text
    url = r.json()["url"]
    deadline = time.monotonic() + 120
    while (job := client.get(url).json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline, job
        time.sleep(0.1)
    assert job["status"] == "done", job
    assert seen == ["fit_points"]
    assert job["result"]["levels"] and job["result"]["model"] == "extended"


def test_a_search_by_file_over_the_time_limit_is_422(h: Any, make_client: Any) -> None:
    client = make_client()
    _slow_stored(h, client)  # the space's reference config is now the slow GA
    client.app.state.services.library.fits.timeout_s = 1.0
    t0 = time.perf_counter()
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(10, n=600)))})
    assert time.perf_counter() - t0 < 3.0
    h.assert_error(r, 422, "time limit of 1 s")


def test_a_search_by_file_fits_in_a_child(h: Any, client: Any) -> None:
    h.upload(client, "a", h.cloud(11, n=400))
    lib = client.app.state.services.library
    seen: list[str] = []
    real = lib.fits.run

    def spy(fn: Any, *args: Any, **kw: Any) -> Any:
        seen.append(fn.__name__)
        return real(fn, *args, **kw)

    lib.fits.run = spy  # type: ignore[method-assign]
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(11, n=400)))},
                    data={"k": "1"})
    assert r.status_code == 200, r.text
    assert seen == ["query_signature"]
    assert r.json()["results"][0]["distance"] < 1e-6  # the same cloud: the same signature
