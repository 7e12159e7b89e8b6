"""Property-based tests of every operation in the app's OpenAPI schema (issue 7), with
schemathesis (v4) run in-process against ``create_app(...)`` through its ASGI integration.

The only check is ``not_a_server_error``: whatever schemathesis generates (valid or not), the
server answers without a 5xx.  A few specimens are stored first so that the id-taking
operations (fits, plots, rerun, search by fit) reach real rows as well as missing ones.
Examples are few per operation and derandomized, so the file stays well under 90 s.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the web extra (fastapi) is not installed")
schemathesis = pytest.importorskip("schemathesis", reason="schemathesis is not installed")

from fastapi.testclient import TestClient  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402

from api.app import close_services, create_app  # noqa: E402
from api.settings import ApiSettings  # noqa: E402

MAX_EXAMPLES = 12  # per operation (about 20 operations)


def _xyz(seed: int) -> bytes:
    import shapelib

    pts = shapelib.generate("superquadric", size=(1.0, 0.7, 0.5), eps=(0.4 + 0.3 * seed, 1.0),
                            n=400, seed=seed)
    buf = io.StringIO()
    np.savetxt(buf, pts, fmt="%.6g")
    return buf.getvalue().encode()


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The schema of an app on a fresh database holding three specimens."""
    with pytest.MonkeyPatch.context() as mp:
        for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_MAX_UPLOAD_MB",
                    "SHAPELIB_DB", "SHAPELIB_INDEX_DIR", "SHAPELIB_CORE",
                    "SHAPELIB_JOBS_PATH"):
            mp.delenv(var, raising=False)
        db = tmp_path_factory.mktemp("schemathesis") / "api.db"
        app = create_app(ApiSettings(db=str(db), max_upload_mb=2))
        try:
            client = TestClient(app)
            for i in range(3):
                r = client.post("/specimens", files={"file": (f"s{i}.xyz", _xyz(i))},
                                data={"label": "even" if i % 2 == 0 else "odd"})
                assert r.status_code == 201, r.text
            loaded = schemathesis.openapi.from_asgi("/openapi.json", app)
            loaded.config.seed = 7  # the same cases on every run (coverage phase included)
            yield loaded
        finally:
            close_services(app.state.services)


schema = schemathesis.pytest.from_fixture("api_schema")


SQLITE_MAX = 2**63 - 1


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case: Any) -> None:
    case.call_and_validate(checks=[not_a_server_error])


B = 2**63


@pytest.mark.parametrize("method,url,data", [
    ("get", f"/specimens?after={B}", None),
    ("get", f"/specimens/{B}", None),
    ("delete", f"/specimens/{B}", None),
    ("get", f"/fits?after={B}", None),
    ("get", f"/fits/{B}", None),
    ("get", f"/fits/{B}/geometry", None),
    ("get", f"/fits/{B}/mesh", None),
    ("get", f"/fits/{B}/plot.png", None),
    ("get", f"/fits/{B}/thumb.svg", None),
    ("post", f"/fits/{B}/rerun", None),
    ("get", f"/search?fit_id={B}", None),
    ("post", "/specimens", {"seed": str(B)}),
])
def test_huge_integer_is_not_a_server_error(make_client: Any, method: str, url: str,
                                            data: dict[str, str] | None) -> None:
    from fastapi.testclient import TestClient

    client = make_client()
    raw = TestClient(client.app, raise_server_exceptions=False)
    kw: dict[str, Any] = {}
    if data is not None:
        kw = {"files": {"file": ("a.xyz", _xyz(0))}, "data": data}
    r = getattr(raw, method)(url, **kw)
    assert r.status_code < 500, (r.status_code, r.text)


def test_largest_sqlite_integer_is_fine(make_client: Any) -> None:
    """2**63 - 1 itself is answered 404 / 200, so the bug is only past SQLite's range."""
    client = make_client()
    assert client.get(f"/fits/{SQLITE_MAX}").status_code == 404
    assert client.get(f"/specimens?after={SQLITE_MAX}").status_code == 200
