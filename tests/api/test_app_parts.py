"""Multi-part fits (``model=parts``) over HTTP and on the CLI: stored, drawn per part,
searched in their own space, rerun."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "shapelib"))
from _unions import UNIONS_3D, union_cloud  # noqa: E402


@pytest.fixture(scope="module")
def snowman() -> np.ndarray:
    return union_cloud(UNIONS_3D["snowman"], 700, seed=5, noise=0.01)[0]


@pytest.fixture
def stored(client, h, snowman):
    return h.upload(client, "snowman", snowman, model="parts",
                    options=json.dumps({"max_parts": 3}))


def test_get_fit_returns_the_parts(client, stored):
    fit = client.get(f"/fits/{stored['fit_id']}").json()
    assert fit["model"] == "parts"
    parts = fit["params"]["parts"]
    assert len(parts) >= 2
    for p in parts:
        assert set(p["params"]) >= {"size", "eps", "rotation", "translation"}
        assert 0 < p["point_share"] <= 1 and 0 < p["volume_share"] <= 1
    assert abs(sum(p["volume_share"] for p in parts) - 1) < 1e-9
    assert fit["signature_space"] == "superquadric-parts-3d-v1"


def test_geometry_has_one_mesh_per_part(client, stored):
    g = client.get(f"/fits/{stored['fit_id']}/geometry", params={"resolution": 8}).json()
    n = len(client.get(f"/fits/{stored['fit_id']}").json()["params"]["parts"])
    assert g["geometry"]["dim"] == 3 and len(g["geometry"]["parts"]) == n
    for part in g["geometry"]["parts"]:
        assert len(part["vertices"]) > 0 and len(part["faces"]) == 2 * 16 * (8 - 1)
    assert all(s["name"].startswith("part ") for s in g["splines"])


@pytest.mark.parametrize("fmt", ["ply", "stl"])
def test_mesh_download_joins_the_parts(client, stored, fmt):
    import io

    import trimesh

    r = client.get(f"/fits/{stored['fit_id']}/mesh", params={"format": fmt, "resolution": 8})
    assert r.status_code == 200
    m = trimesh.load(io.BytesIO(r.content), file_type=fmt)
    n = len(client.get(f"/fits/{stored['fit_id']}").json()["params"]["parts"])
    assert len(m.split(only_watertight=False)) == n


def test_thumbnail_and_plot(client, stored):
    r = client.get(f"/fits/{stored['fit_id']}/thumb.svg")
    assert r.status_code == 200 and "<polygon" in r.text
    pytest.importorskip("matplotlib")
    r = client.get(f"/fits/{stored['fit_id']}/plot.png")
    assert r.status_code == 200 and r.content[:4] == b"\x89PNG"


def test_controls_plot_of_parts_is_a_4xx(client, h, stored):
    pytest.importorskip("matplotlib")
    r = client.get(f"/fits/{stored['fit_id']}/plot.png", params={"kind": "controls"})
    h.assert_error(r, 422, "multi-part")


def test_search_finds_the_same_shape_in_the_parts_space(client, h, stored, snowman):
    other = union_cloud(UNIONS_3D["hammer"], 700, seed=5, noise=0.01)[0]
    h.upload(client, "hammer", other, model="parts", options=json.dumps({"max_parts": 3}))
    rng = np.random.default_rng(0)
    moved = 3.0 * snowman[rng.permutation(len(snowman))] + 1.0
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(moved))},
                    data={"space": "superquadric-parts-3d-v1", "k": "2"})
    assert r.status_code == 200, r.text
    hits = r.json()["results"]
    assert hits[0]["name"] == "snowman", hits


def test_rerun_of_a_parts_fit_matches(client, stored):
    r = client.post(f"/fits/{stored['fit_id']}/rerun")
    assert r.status_code == 200, r.text
    assert r.json()["match"] is True


def test_cli_fit_model_parts(tmp_path, snowman):
    from click.testing import CliRunner

    from api.cli import cli

    f = tmp_path / "snowman.xyz"
    np.savetxt(f, snowman)
    runner = CliRunner()
    out = runner.invoke(cli, ["fit", str(f), "--model", "parts", "--max-parts", "3", "--json"])
    assert out.exit_code == 0, out.output
    d = json.loads(out.output)
    assert d["model"] == "parts" and 2 <= d["n_parts"] <= 3
    table = runner.invoke(cli, ["fit", str(f), "--model", "parts", "--max-parts", "3"])
    assert table.exit_code == 0 and "part fit of snowman.xyz" in table.output
    bad = runner.invoke(cli, ["fit", str(f), "--max-parts", "3"])
    assert bad.exit_code != 0 and "--max-parts needs --model parts" in bad.output


def test_bad_parts_option_is_a_4xx_and_stores_nothing(client, h, snowman):
    r = client.post("/specimens", files={"file": ("s.xyz", h.xyz_bytes(snowman))},
                    data={"model": "parts", "options": json.dumps({"max_parts": 0})})
    assert 400 <= r.status_code < 500, r.text
    assert "max_parts" in r.json()["error"]["message"]
    assert client.get("/specimens").json()["specimens"] == []
