"""Fixtures of the HTTP API tests: a fresh database (and app) per test, small point files."""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

fastapi = pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")

from fastapi.testclient import TestClient  # noqa: E402

from api.app import create_app  # noqa: E402
from api.settings import ApiSettings  # noqa: E402

MakeClient = Callable[..., TestClient]


@pytest.fixture
def make_client(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[MakeClient]:
    """Factory of TestClients on a fresh database in ``tmp_path`` (settings as keywords)."""
    for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_MAX_UPLOAD_MB",
                "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_CORE", "SHAPELIB_JOBS_PATH"):
        monkeypatch.delenv(var, raising=False)
    opened: list[TestClient] = []

    def make(**kw: Any) -> TestClient:
        kw.setdefault("db", str(tmp_path / "api.db"))
        client = TestClient(create_app(ApiSettings(**kw)))
        client.__enter__()
        opened.append(client)
        return client

    yield make
    for c in reversed(opened):
        c.__exit__(None, None, None)


@pytest.fixture
def client(make_client: MakeClient) -> TestClient:
    """A client of an app with default settings on a fresh database."""
    return make_client()


def cloud(seed: int, n: int = 600, *, size: Any = None, eps: Any = None,
          dim: int = 3) -> np.ndarray:
    """A seeded synthetic superquadric (3D) or superellipse (2D) cloud."""
    import shapelib

    rng = np.random.default_rng(seed)
    if dim == 3:
        size = size if size is not None else tuple(rng.uniform(0.5, 2.0, 3))
        eps = eps if eps is not None else tuple(rng.uniform(0.3, 1.5, 2))
        return shapelib.generate("superquadric", size=size, eps=eps, n=n, seed=seed)
    size = size if size is not None else tuple(rng.uniform(0.5, 2.0, 2))
    eps = eps if eps is not None else (float(rng.uniform(0.3, 1.5)),)
    return shapelib.generate("superellipse", size=size, eps=eps, n=n, seed=seed)


def xyz_bytes(points: np.ndarray) -> bytes:
    """Points as an XYZ text file."""
    buf = io.StringIO()
    np.savetxt(buf, points, fmt="%.10g")
    return buf.getvalue().encode()


def upload(client: TestClient, name: str, points: np.ndarray, *, status: int | None = 201,
           headers: dict[str, str] | None = None, **data: Any) -> dict[str, Any]:
    """POST /specimens with ``points`` as ``<name>.xyz``; checks the status when given."""
    r = client.post("/specimens", files={"file": (f"{name}.xyz", xyz_bytes(points))},
                    data={k: str(v) for k, v in data.items()}, headers=headers or {})
    if status is not None:
        assert r.status_code == status, r.text
    return r.json()


def assert_error(r: Any, status: int, *words: str) -> dict[str, Any]:
    """The response is an error of ``status`` in the common shape, naming ``words``."""
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error"}, body
    err = body["error"]
    assert set(err) == {"code", "message", "status"} and err["status"] == status, err
    for w in words:
        assert w.lower() in err["message"].lower(), (w, err["message"])
    return err


def wait_job(client: TestClient, job_id: str, timeout: float = 60.0) -> dict[str, Any]:
    """Block until the job is finished (no sleeping) and return GET /jobs/{id}."""
    client.app.state.services.jobs.wait(job_id, timeout)  # type: ignore[attr-defined]
    r = client.get(f"/jobs/{job_id}")
    assert r.status_code == 200, r.text
    return r.json()


class Helpers:
    """The helpers above, as a fixture (test modules do not import conftest)."""

    cloud = staticmethod(cloud)
    xyz_bytes = staticmethod(xyz_bytes)
    upload = staticmethod(upload)
    assert_error = staticmethod(assert_error)
    wait_job = staticmethod(wait_job)


@pytest.fixture
def h() -> type[Helpers]:
    return Helpers
