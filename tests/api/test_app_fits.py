"""GET /fits/{id} and its mesh, plot, thumbnail and geometry; POST /fits/{id}/rerun."""

from __future__ import annotations

import io

import numpy as np
import pytest


@pytest.fixture
def stored(client, h):
    return h.upload(client, "egg", h.cloud(1, size=(1.0, 0.8, 0.6), eps=(0.8, 1.0)))


def test_get_fit_has_parameters_signature_and_provenance(client, stored):
    fit = client.get(f"/fits/{stored['fit_id']}").json()
    assert fit["fit_id"] == stored["fit_id"] and fit["specimen_id"] == stored["specimen_id"]
    assert set(fit["params"]) >= {"size", "eps", "rotation", "translation"}
    assert len(fit["signature"]) == fit["signature_dim"] > 0
    for key in ("versions", "fit_kwargs", "seed", "host", "started_at", "scan", "specimen"):
        assert key in fit
    assert fit["scan"]["sha256"] and fit["versions"]["shapelib"]
    assert sorted(np.round(fit["params"]["size"], 1)) == [0.6, 0.8, 1.0]


@pytest.mark.parametrize("fmt", ["ply", "obj", "stl", "glb"])
def test_mesh_download_in_every_format(client, stored, fmt):
    import trimesh

    r = client.get(f"/fits/{stored['fit_id']}/mesh", params={"format": fmt, "resolution": 16})
    assert r.status_code == 200
    assert f"fit-{stored['fit_id']}.{fmt}" in r.headers["content-disposition"]
    m = trimesh.load(io.BytesIO(r.content), file_type=fmt, force="mesh")
    assert len(m.faces) > 100 and m.is_watertight
    v = np.asarray(m.vertices)
    radius = np.linalg.norm(v - v.mean(axis=0), axis=1).max()  # the largest semi-axis
    assert abs(radius - 1.0) < 0.05


def test_mesh_bad_format_is_422(client, h, stored):
    h.assert_error(client.get(f"/fits/{stored['fit_id']}/mesh", params={"format": "dwg"}),
                   422, "format")


def test_mesh_of_a_2d_fit_is_a_prism(client, h):
    out = h.upload(client, "outline", h.cloud(2, dim=2, size=(1.0, 0.5), eps=(0.6,)))
    r = client.get(f"/fits/{out['fit_id']}/mesh", params={"format": "stl"})
    assert r.status_code == 200
    geom = client.get(f"/fits/{out['fit_id']}/geometry").json()
    assert geom["geometry"]["dim"] == 2 and len(geom["points"]) == 600


def test_plot_png_and_thumbnail(client, stored):
    for kind in ("fit", "controls"):
        r = client.get(f"/fits/{stored['fit_id']}/plot.png", params={"kind": kind})
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
    r = client.get(f"/fits/{stored['fit_id']}/thumb.svg", params={"size": 64})
    assert r.status_code == 200 and r.text.startswith("<svg") and "<polygon" in r.text


def test_history_plot_of_a_plain_fit_is_a_4xx(client, h, stored):
    r = client.get(f"/fits/{stored['fit_id']}/plot.png", params={"kind": "history"})
    h.assert_error(r, 422, "history")


def test_geometry_json(client, stored):
    g = client.get(f"/fits/{stored['fit_id']}/geometry",
                   params={"resolution": 8, "points": 50}).json()
    assert g["geometry"]["dim"] == 3 and len(g["points"]) == 50
    assert len(g["geometry"]["faces"]) == 2 * 16 * (8 - 1)  # rings x longitude + caps
    assert [len(s["controls"]) for s in g["splines"]] == [1, 1]


def test_rerun_matches_and_is_stored(client, stored):
    r = client.post(f"/fits/{stored['fit_id']}/rerun")
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["match"] is True and out["fit_id"] == stored["fit_id"]
    new = client.get(f"/fits/{out['new_fit_id']}").json()
    assert new["rerun_of"] == stored["fit_id"]


def test_missing_fit_is_404_everywhere(client, h):
    for path in ("/fits/999", "/fits/999/mesh", "/fits/999/plot.png", "/fits/999/thumb.svg",
                 "/fits/999/geometry"):
        h.assert_error(client.get(path), 404, "999")
    h.assert_error(client.post("/fits/999/rerun"), 404, "999")


def test_list_fits_keyset(client, h):
    ids = [h.upload(client, f"f{i}", h.cloud(10 + i, n=300))["fit_id"] for i in range(3)]
    p1 = client.get("/fits", params={"limit": 2}).json()
    assert [f["fit_id"] for f in p1["fits"]] == ids[:2] and p1["next_after"] == ids[1]
    p2 = client.get("/fits", params={"limit": 2, "after": p1["next_after"]}).json()
    assert [f["fit_id"] for f in p2["fits"]] == ids[2:] and p2["next_after"] is None


def test_extended_fit_upload_is_a_job_with_levels(client, h):
    r = client.post("/specimens", files={"file": ("x.xyz", h.xyz_bytes(h.cloud(3, n=800)))},
                    data={"model": "extended", "control_points": "1,3"})
    assert r.status_code == 202, r.text
    job = h.wait_job(client, r.json()["job_id"])
    assert job["status"] == "done", job
    fit_id = job["result"]["fit_id"]
    fit = client.get(f"/fits/{fit_id}").json()
    assert fit["model"] == "extended" and "controls_eta" in fit["params"]
    r = client.get(f"/fits/{fit_id}/plot.png", params={"kind": "history"})
    assert r.status_code == 200
    g = client.get(f"/fits/{fit_id}/geometry", params={"points": 0}).json()
    assert "points" not in g and g["geometry"]["dim"] == 3


def test_rerun_strict_is_409_with_the_report_on_mismatch(client, h, stored):
    """Issue 14: ``match`` is in the report; strict=true fails loudly on a mismatch."""
    from sqlalchemy import update

    from index.models import Experiment

    fit_id = stored["fit_id"]
    ok = client.post(f"/fits/{fit_id}/rerun", params={"strict": "true"})
    assert ok.status_code == 200 and ok.json()["match"] and ok.json()["identical"]
    lib = client.app.state.services.library  # tamper with the stored result
    with lib.writer.engine.begin() as c:
        fit = client.get(f"/fits/{fit_id}").json()
        size = [v * 1.01 for v in fit["params"]["size"]]
        c.execute(update(Experiment).where(Experiment.id == fit_id)
                  .values(params={**fit["params"], "size": size}))
    loose = client.post(f"/fits/{fit_id}/rerun")
    assert loose.status_code == 200 and loose.json()["match"] is False
    r = client.post(f"/fits/{fit_id}/rerun", params={"strict": "true"})
    assert r.status_code == 409, r.text
    body = r.json()  # the common error shape, with the report beside it
    assert set(body) == {"error", "rerun"} and body["error"]["status"] == 409
    assert body["error"]["code"] == "rerun_mismatch"
    assert "does not match" in body["error"]["message"]
    assert body["rerun"]["match"] is False and body["rerun"]["differences"]
    assert body["rerun"]["max_param_diff"] > 1e-3
    hist = client.get(f"/fits/{fit_id}").json()["rerun_history"]
    assert [x["match"] for x in hist] == [True, False, False]
