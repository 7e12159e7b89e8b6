"""Issue 15 item 6: the signature space is chosen from the CLI (ingest, query, reindex,
``shapelib spaces``) and the HTTP API (upload and search), real core."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

import api.cli  # noqa: F401  (registers every command)
import shapelib
from api.cli.common import cli
from shapelib.signature import DEFAULT_SPACES

V2 = "superquadric-3d-v2"


def _cli(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args), prog_name="shapelib")


@pytest.fixture
def scans(tmp_path: Path, h: Any) -> Path:
    d = tmp_path / "scans"
    d.mkdir()
    for i in range(3):
        shapelib.save_points(d / f"s{i}.xyz", h.cloud(i, n=500))
    return d


def test_cli_space_on_ingest_query_reindex_and_spaces(scans: Path, tmp_path: Path) -> None:
    db = str(tmp_path / "s.db")
    res = _cli("ingest", str(scans), "--space", V2, "--db", db, "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["stored"] == 3
    fits = json.loads(_cli("list", "--space", V2, "--db", db, "--json").stdout)["fits"]
    assert len(fits) == 3
    q = json.loads(_cli("query", "--fit", str(fits[0]["fit_id"]), "--space", V2, "--db", db,
                        "--json").stdout)
    assert q["space"] == V2 and len(q["results"]) == 2
    ri = json.loads(_cli("reindex", "--space", V2, "--db", db, "--json").stdout)["spaces"]
    assert [r["space"] for r in ri] == [V2] and ri[0]["count"] == 3
    sp = {r["space"]: r for r in json.loads(_cli("spaces", "--db", db, "--json").stdout)
          ["spaces"]}
    assert set(sp) == set(shapelib.signature_spaces())
    assert sp[V2]["fits"] == 3 and sp["superquadric-3d-v1"]["fits"] == 0
    assert sp[V2]["dim"] == shapelib.signature_spaces()[V2]["dim"] and sp[V2]["use"]
    text = _cli("spaces", "--db", db).stdout
    assert all(name in text for name in sp)


def test_cli_spaces_without_a_database(tmp_path: Path) -> None:
    res = _cli("spaces", "--db", str(tmp_path / "none.db"), "--json")
    assert res.exit_code == 0 and not (tmp_path / "none.db").exists()
    assert {r["fits"] for r in json.loads(res.stdout)["spaces"]} == {0}


def test_cli_unknown_space_is_one_error_line(scans: Path, tmp_path: Path) -> None:
    res = _cli("ingest", str(scans), "--space", "nope", "--db", str(tmp_path / "x.db"))
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 1 and len(lines) == 1 and "space must be one of" in lines[0]
    assert V2 in lines[0] and not (tmp_path / "x.db").exists()


def test_http_upload_and_search_take_a_space(client: Any, h: Any) -> None:
    ids = [h.upload(client, f"s{i}", h.cloud(i, n=500), space=V2)["fit_id"] for i in range(3)]
    assert {client.get(f"/fits/{i}").json()["signature_space"] for i in ids} == {V2}
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(0, n=500)))},
                    data={"k": "2", "space": V2})
    assert r.status_code == 200, r.text
    assert r.json()["space"] == V2 and r.json()["results"][0]["name"] == "s0"


def test_http_upload_rejects_an_unknown_space(client: Any, h: Any) -> None:
    body = h.upload(client, "s0", h.cloud(0, n=500), status=422, space="nope")
    assert "space" in json.dumps(body)
    assert client.get("/fits").json()["fits"] == []


def test_a_library_keeps_the_version_of_its_space(scans: Path, tmp_path: Path) -> None:
    """Fits ingested without ``--space`` into a library built on an older version of the
    default space go to that version, so that queries keep finding every specimen; once the
    library holds fits of the newer version (re-ingested with ``--space``), they go there."""
    default = shapelib.fit(shapelib.load_points(scans / "s0.xyz")).signature_space
    old = "combined-3d-v1"
    assert default == "combined-3d-v2"  # the test is about an older version of the default
    db = str(tmp_path / "lib.db")
    files = sorted(scans.iterdir())
    assert _cli("ingest", str(files[0]), "--space", old, "--db", db).exit_code == 0
    res = _cli("ingest", str(files[1]), "--db", db, "--json")
    assert res.exit_code == 0, res.output
    spaces = {f["name"]: f["signature_space"]
              for f in json.loads(_cli("list", "--db", db, "--json").stdout)["fits"]}
    assert spaces == {"s0": old, "s1": old}
    q = json.loads(_cli("query", "--fit", str(json.loads(res.stdout)["fit_ids"][0]),
                        "--db", db, "--json").stdout)
    assert q["space"] == old and [r["name"] for r in q["results"]] == ["s0"]
    # the library moves on once it has fits of the new version
    assert _cli("ingest", str(files[0]), "--space", default, "--db", db).exit_code == 0
    assert _cli("ingest", str(files[2]), "--db", db).exit_code == 0
    fits = json.loads(_cli("list", "--db", db, "--json", "--all-fits").stdout)["fits"]
    assert [f["signature_space"] for f in fits if f["name"] == "s2"] == [default]


def test_a_new_library_starts_on_the_default_spaces(scans: Path, tmp_path: Path) -> None:
    db = str(tmp_path / "new.db")
    assert _cli("ingest", str(scans), "--db", db).exit_code == 0
    fits = json.loads(_cli("list", "--db", db, "--json").stdout)["fits"]
    assert {f["signature_space"] for f in fits} == {DEFAULT_SPACES[3]}


def test_http_upload_keeps_the_library_space(client: Any, h: Any) -> None:
    first = h.upload(client, "s0", h.cloud(0, n=500), space="combined-3d-v1")["fit_id"]
    second = h.upload(client, "s1", h.cloud(1, n=500))["fit_id"]
    assert {client.get(f"/fits/{i}").json()["signature_space"]
            for i in (first, second)} == {"combined-3d-v1"}
