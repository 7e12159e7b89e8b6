"""POST/GET/DELETE /specimens: uploads, limits, rejected uploads, keyset pagination, delete."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest


def counts(client) -> tuple[int, int]:
    page = client.get("/specimens", params={"limit": 1000}).json()["specimens"]
    fits = client.get("/fits", params={"limit": 1000}).json()["fits"]
    return len(page), len(fits)


def test_upload_fits_and_stores(client, h):
    pts = h.cloud(1)
    out = h.upload(client, "tooth", pts, label="molar", meta=json.dumps({"site": "A"}))
    assert out["status"] == "stored" and out["name"] == "tooth"
    assert out["specimen_id"] >= 1 and out["fit_id"] >= 1
    spec = client.get(f"/specimens/{out['specimen_id']}").json()
    assert spec["label"] == "molar" and spec["meta"] == {"site": "A"}
    assert [f["fit_id"] for f in spec["fits"]] == [out["fit_id"]]
    assert spec["scans"][0]["n_points"] == len(pts)
    # the same scan again is recognised, not stored twice
    again = h.upload(client, "tooth", pts, status=200)
    assert again["status"] == "exists" and again["fit_id"] == out["fit_id"]
    assert counts(client) == (1, 1)


def test_upload_named_explicitly_and_mesh_upload(client, h):
    import trimesh

    mesh = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    data = mesh.export(file_type="ply")
    r = client.post("/specimens", files={"file": ("box.ply", data)}, data={"name": "brick"})
    assert r.status_code == 201, r.text
    fit = client.get(f"/fits/{r.json()['fit_id']}").json()
    assert fit["name"] == "brick" and fit["scan"]["source_format"] == "ply"
    assert fit["scan"]["n_points"] == 4096  # meshes are sampled


@pytest.mark.parametrize(("filename", "content", "status", "word"), [
    ("a.foo", b"1 2 3\n4 5 6\n", 415, "extension"),
    ("a.xyz", b"   \n", 422, "empty"),
    ("a.xyz", b"", 422, "empty"),
    ("a.xyz", b"1 2 3\n1 2 3\n1 2 3\n", 422, "a.xyz"),
    ("a.xyz", b"1 2 nan\n" * 50, 422, "a.xyz"),
    ("a.npy", b"\x93NUMPY garbage", 415, "a.npy"),
    ("a.ply", b"ply\nformat ascii 1.0\nelement vertex 999999999\nend_header\n", 413, "a.ply"),
    ("noext", b"1 2 3\n", 415, "extension"),
])
def test_bad_uploads_are_4xx_naming_the_problem_and_store_nothing(client, h, filename, content,
                                                                   status, word):
    h.upload(client, "keep", h.cloud(2))
    before = counts(client)
    r = client.post("/specimens", files={"file": (filename, content)})
    h.assert_error(r, status, word)
    assert counts(client) == before


@pytest.mark.parametrize(("field", "value", "word"), [
    ("meta", "{not json", "meta"),
    ("meta", "[1, 2]", "meta"),
    ("model", "cube", "model"),
    ("control_points", "3", "control_points"),
    ("seed", "-1", "seed"),
    ("options", '{"bogus": 1}', "bogus"),
])
def test_bad_form_fields_are_rejected_and_store_nothing(client, h, field, value, word):
    r = client.post("/specimens", files={"file": ("a.xyz", h.xyz_bytes(h.cloud(3)))},
                    data={field: value})
    assert 400 <= r.status_code < 500, r.text
    h.assert_error(r, r.status_code, word)
    assert counts(client) == (0, 0)


def test_label_conflict_is_409_and_stores_nothing(client, h):
    h.upload(client, "s", h.cloud(4), label="a")
    r = client.post("/specimens", files={"file": ("s.xyz", h.xyz_bytes(h.cloud(5)))},
                    data={"label": "b"})
    h.assert_error(r, 409, "label")
    assert counts(client) == (1, 1)


def test_upload_limit_by_content_length(make_client, h):
    c = make_client(max_upload_mb=0.05)
    big = h.xyz_bytes(h.cloud(6, n=5000))
    assert len(big) > 50_000
    h.assert_error(c.post("/specimens", files={"file": ("big.xyz", big)}), 413, "limit")
    assert counts(c) == (0, 0)
    h.upload(c, "small", h.cloud(7, n=300))


def test_upload_limit_enforced_while_streaming(make_client, h):
    """A chunked body without Content-Length is cut off once it passes the limit."""
    c = make_client(max_upload_mb=0.05)
    boundary = "xyzboundary"
    sent = []

    def body():
        yield (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
               f"filename=\"big.xyz\"\r\nContent-Type: text/plain\r\n\r\n").encode()
        line = b"0.123456789 0.123456789 0.123456789\n" * 100
        for _ in range(200):  # 720 kB in total
            sent.append(len(line))
            yield line
        yield f"\r\n--{boundary}--\r\n".encode()

    r = c.post("/specimens", content=body(),
               headers={"content-type": f"multipart/form-data; boundary={boundary}"})
    h.assert_error(r, 413, "limit")
    assert counts(c) == (0, 0)


def test_keyset_pagination(client, h):
    ids = [h.upload(client, f"s{i}", h.cloud(10 + i, n=300),
                    label="even" if i % 2 == 0 else "odd")["specimen_id"] for i in range(5)]
    seen, after, pages = [], None, 0
    while True:
        params = {"limit": 2} | ({"after": after} if after is not None else {})
        page = client.get("/specimens", params=params).json()
        seen += [s["id"] for s in page["specimens"]]
        pages += 1
        after = page["next_after"]
        if after is None:
            assert page["next"] is None
            break
        assert page["next"].startswith("/specimens?after=")
    assert seen == ids and pages == 3
    evens = client.get("/specimens", params={"label": "even"}).json()["specimens"]
    assert [s["name"] for s in evens] == ["s0", "s2", "s4"]
    # a page after a deleted id still continues correctly
    client.delete(f"/specimens/{ids[1]}")
    page = client.get("/specimens", params={"after": ids[0], "limit": 2}).json()
    assert [s["id"] for s in page["specimens"]] == ids[2:4]


def test_get_missing_specimen_is_404(client, h):
    h.assert_error(client.get("/specimens/12345"), 404, "12345")
    h.assert_error(client.delete("/specimens/12345"), 404, "12345")


def test_delete_removes_from_search(client, h):
    a = h.upload(client, "a", h.cloud(20, size=(1, 1, 1), eps=(1, 1)))
    b = h.upload(client, "b", h.cloud(21, size=(1, 1.05, 1), eps=(1, 1)))
    c = h.upload(client, "c", h.cloud(22, size=(2, 0.5, 0.5), eps=(0.3, 0.3)))
    names = [r["name"] for r in client.get("/search", params={"fit_id": a["fit_id"]}).json()
             ["results"]]
    assert names == ["b", "c"]
    r = client.delete(f"/specimens/{b['specimen_id']}")
    assert r.status_code == 200 and r.json()["fit_ids"] == [b["fit_id"]]
    names = [r["name"] for r in client.get("/search", params={"fit_id": a["fit_id"]}).json()
             ["results"]]
    assert names == ["c"]
    h.assert_error(client.get(f"/fits/{b['fit_id']}"), 404)
    h.assert_error(client.get("/search", params={"fit_id": b["fit_id"]}), 404)
    # a file search does not find it either
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(21, size=(1, 1.05,
                                                                                      1),
                                                                     eps=(1, 1))))})
    assert "b" not in [x["name"] for x in r.json()["results"]]
    assert c["specimen_id"] in [x["specimen_id"] for x in r.json()["results"]]


def test_background_upload_returns_a_job(client, h):
    r = client.post("/specimens", files={"file": ("bg.xyz", h.xyz_bytes(h.cloud(30)))},
                    data={"background": "true", "label": "L"})
    assert r.status_code == 202, r.text
    job_id = r.json()["job_id"]
    assert r.headers["location"] == f"/jobs/{job_id}"
    job = h.wait_job(client, job_id)
    assert job["status"] == "done", job
    res = job["result"]
    assert res["status"] == "stored"
    assert client.get(f"/fits/{res['fit_id']}").json()["label"] == "L"


def test_large_uploads_go_to_a_job(make_client, h):
    c = make_client(sync_max_points=100)
    r = c.post("/specimens", files={"file": ("l.xyz", h.xyz_bytes(h.cloud(31, n=400)))})
    assert r.status_code == 202
    assert h.wait_job(c, r.json()["job_id"])["status"] == "done"


def test_npy_and_csv_uploads(client, h):
    pts = h.cloud(40, n=400)
    buf = io.BytesIO()
    np.save(buf, pts)
    r = client.post("/specimens", files={"file": ("n.npy", buf.getvalue())})
    assert r.status_code == 201, r.text
    csv = ("x,y,z\n" + "\n".join(",".join(f"{v:.9g}" for v in p) for p in h.cloud(41, n=400)))
    r = client.post("/specimens", files={"file": ("c.csv", csv.encode())})
    assert r.status_code == 201, r.text
