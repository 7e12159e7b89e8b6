"""GET /search (by stored fit) and POST /search (by file)."""

from __future__ import annotations

import pytest

from shapelib.signature import DEFAULT_SPACES

SHAPES = {"ball": ((1, 1, 1), (1, 1)), "ball2": ((1.05, 1, 0.98), (1, 1)),
          "box": ((1, 1, 1), (0.2, 0.2)), "cigar": ((0.4, 0.4, 2.0), (1, 1)),
          "disc": ((1.5, 1.5, 0.3), (1, 1))}


@pytest.fixture
def library(client, h):
    out = {}
    for i, (name, (size, eps)) in enumerate(SHAPES.items()):
        label = "round" if name.startswith("ball") else "other"
        out[name] = h.upload(client, name, h.cloud(100 + i, size=size, eps=eps), label=label)
    return out


def test_search_by_fit(client, library):
    r = client.get("/search", params={"fit_id": library["ball"]["fit_id"], "k": 3})
    assert r.status_code == 200
    body = r.json()
    res = body["results"]
    assert len(res) == 3 and res[0]["name"] == "ball2"
    assert all(r["fit_id"] != library["ball"]["fit_id"] for r in res)
    for key in ("fit_id", "specimen_id", "name", "label", "distance", "rank", "thumb_url"):
        assert key in res[0]
    assert [r["rank"] for r in res] == [1, 2, 3]
    d = [r["distance"] for r in res]
    assert d == sorted(d)


def test_search_label_filter(client, library):
    res = client.get("/search", params={"fit_id": library["box"]["fit_id"],
                                        "label": "round"}).json()["results"]
    assert {r["name"] for r in res} == {"ball", "ball2"}
    res = client.get("/search", params={"fit_id": library["box"]["fit_id"],
                                        "label": "none"}).json()["results"]
    assert res == []


def test_search_by_file_finds_the_same_shape_first(client, h, library):
    import shapelib

    pts = shapelib.generate("superquadric", size=(0.4, 0.4, 2.0), eps=(1, 1), n=700, seed=55)
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(pts))}, data={"k": 2})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["results"][0]["name"] == "cigar"
    assert body["query"]["n_points"] == 700 and body["space"] == DEFAULT_SPACES[3]
    # nothing was stored by the query
    assert len(client.get("/fits").json()["fits"]) == len(SHAPES)


def test_search_errors(client, h, library):
    h.assert_error(client.get("/search"), 422, "fit_id")
    h.assert_error(client.get("/search", params={"fit_id": 1, "k": 0}), 422, "k")
    h.assert_error(client.get("/search", params={"fit_id": 4242}), 404, "4242")
    r = client.post("/search", files={"file": ("q.bin", b"xx")})
    h.assert_error(r, 415, "extension")


def test_search_on_an_empty_library_is_404(client, h):
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(1)))})
    h.assert_error(r, 404, "no fits")


def test_2d_query_in_a_3d_library_uses_2d_fits(client, h, library):
    h.upload(client, "ell", h.cloud(7, dim=2, size=(1, 0.5), eps=(1,)))
    q = h.cloud(8, dim=2, size=(1, 0.5), eps=(1,))
    res = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(q))}).json()
    assert res["space"].startswith("superellipse") and res["results"][0]["name"] == "ell"


def test_search_on_the_event_loop_matches_the_thread_path(client, h, library):
    """GET /search answers on the event loop only when the index is current; the answer is
    the same as the thread path's, and a write made meanwhile is seen, not a stale index."""
    lib = client.app.state.services.library
    fid = library["ball"]["fit_id"]
    client.get("/search", params={"fit_id": fid})  # loads the index
    now = lib.search_by_fit_now(fid, k=3)
    assert now is not None and now == lib.search_by_fit(fid, k=3)
    assert lib.search_by_fit_now(fid, k=3, label="round") is None  # label ids not cached
    lib.search_by_fit(fid, k=3, label="round")
    assert lib.search_by_fit_now(fid, k=3, label="round") == lib.search_by_fit(
        fid, k=3, label="round")
    assert lib.search_by_fit_now(fid, k=500) is None  # large k: in a thread
    # a new fit stored by the writer: the reader's index is behind, so not on the loop
    twin = h.upload(client, "ball3", h.cloud(107, size=(1, 1, 1), eps=(1, 1)), label="round")
    assert lib.search_by_fit_now(fid, k=3) is None
    res = client.get("/search", params={"fit_id": fid, "k": 3}).json()["results"]
    assert twin["fit_id"] in [r["fit_id"] for r in res]
    assert lib.search_by_fit_now(fid, k=3) is not None  # caught up
    with pytest.raises(Exception, match="no fit with id 4242"):
        lib.search_by_fit_now(4242)
    with lib._rw.exclusive():  # a sync in progress: never wait on the loop
        assert lib.search_by_fit_now(fid, k=3) is None


def test_reruns_stay_out_of_search_and_listing(client, library):
    """Issue 14: after every fit is rerun, GET /search and POST /search still give one
    result per specimen (never the query's own experiment); all_fits=true the history."""
    ids = [v["fit_id"] for v in library.values()]
    reruns = {i: client.post(f"/fits/{i}/rerun").json()["new_fit_id"] for i in ids}
    ball, ball2 = library["ball"]["fit_id"], library["ball2"]["fit_id"]
    for query in (ball, reruns[ball]):
        for k in (1, 4):
            res = client.get("/search", params={"fit_id": query, "k": k}).json()["results"]
            assert len(res) == k and len({r["specimen_id"] for r in res}) == k
            assert not {ball, reruns[ball]} & {r["fit_id"] for r in res}
        top = client.get("/search", params={"fit_id": query, "k": 1}).json()["results"][0]
        assert top["name"] == "ball2" and top["fit_id"] == reruns[ball2]  # the current fit
        every = client.get("/search", params={"fit_id": query, "k": 20,
                                              "all_fits": "true"}).json()["results"]
        assert len(every) == 8 and not {ball, reruns[ball]} & {r["fit_id"] for r in every}
    current = client.get("/fits").json()["fits"]
    assert sorted(f["fit_id"] for f in current) == sorted(reruns.values())
    assert len(client.get("/fits", params={"all_fits": "true"}).json()["fits"]) == 10


def test_post_search_one_result_per_specimen(client, h, library):
    for v in library.values():
        client.post(f"/fits/{v['fit_id']}/rerun")
    data = h.xyz_bytes(h.cloud(100, size=(1, 1, 1), eps=(1, 1)))  # the "ball" points
    r = client.post("/search", files={"file": ("q.xyz", data)}, data={"k": "5"})
    res = r.json()["results"]
    assert r.status_code == 200 and len({x["specimen_id"] for x in res}) == len(res) == 5
    r = client.post("/search", files={"file": ("q.xyz", data)},
                    data={"k": "10", "all_fits": "true"})
    res = r.json()["results"]
    assert len(res) == 10 and res[0]["distance"] == res[1]["distance"] < 1e-6
