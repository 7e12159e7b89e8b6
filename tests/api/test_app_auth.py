"""API keys: writes need X-API-Key when a key is set; reads only with api_key_reads."""

from __future__ import annotations

import pytest

KEY = {"X-API-Key": "s3cret"}


@pytest.fixture
def keyed(make_client):
    return make_client(api_key="s3cret")


def test_writes_need_the_key(keyed, h):
    pts = h.cloud(1)
    r = keyed.post("/specimens", files={"file": ("a.xyz", h.xyz_bytes(pts))})
    h.assert_error(r, 401, "api key")
    assert r.headers["www-authenticate"] == "X-API-Key"
    r = keyed.post("/specimens", files={"file": ("a.xyz", h.xyz_bytes(pts))},
                   headers={"X-API-Key": "wrong"})
    h.assert_error(r, 401)
    assert keyed.get("/specimens").json()["specimens"] == []
    out = h.upload(keyed, "a", pts, headers=KEY)
    for method, path in (("delete", f"/specimens/{out['specimen_id']}"),
                         ("post", f"/fits/{out['fit_id']}/rerun")):
        h.assert_error(getattr(keyed, method)(path), 401)
    r = keyed.post("/fit", files={"file": ("a.xyz", h.xyz_bytes(pts))})
    h.assert_error(r, 401)
    assert keyed.post(f"/fits/{out['fit_id']}/rerun", headers=KEY).status_code == 200
    assert keyed.delete(f"/specimens/{out['specimen_id']}", headers=KEY).status_code == 200


def test_reads_stay_open_by_default(keyed, h):
    out = h.upload(keyed, "a", h.cloud(2), headers=KEY)
    assert keyed.get(f"/fits/{out['fit_id']}").status_code == 200
    assert keyed.get("/specimens").status_code == 200
    assert keyed.get("/search", params={"fit_id": out["fit_id"]}).status_code == 200
    r = keyed.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(3)))})
    assert r.status_code == 200


def test_reads_need_the_key_when_configured(make_client, h):
    c = make_client(api_key="s3cret", api_key_reads=True)
    out = h.upload(c, "a", h.cloud(4), headers=KEY)
    for path in ("/specimens", f"/specimens/{out['specimen_id']}", f"/fits/{out['fit_id']}",
                 f"/fits/{out['fit_id']}/mesh", "/spaces",
                 f"/search?fit_id={out['fit_id']}"):
        h.assert_error(c.get(path), 401)
        assert c.get(path, headers=KEY).status_code == 200, path
    # the service, UI shell, assets and docs stay open
    for path in ("/health", "/ui", "/static/app.js", "/docs", "/openapi.json", "/generate"):
        assert c.get(path).status_code == 200, path


def test_no_key_configured_means_open(client, h):
    h.upload(client, "a", h.cloud(5), headers={"X-API-Key": "anything"})
