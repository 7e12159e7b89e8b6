"""PATCH /specimens/{id}: relabelling over HTTP (issue 15 item 5), seen by label-filtered
search at once; bad bodies and unknown ids are 4xx naming the problem."""

from __future__ import annotations


def _search(client, h, label: str) -> set[str]:
    r = client.post("/search", files={"file": ("q.xyz", h.xyz_bytes(h.cloud(0, n=500)))},
                    data={"k": "10", "label": label})
    assert r.status_code == 200, r.text
    return {h["name"] for h in r.json()["results"]}


def test_relabel_over_http(client, h) -> None:
    ids = {f"s{i}": h.upload(client, f"s{i}", h.cloud(i, n=500), label="a")["specimen_id"]
           for i in range(3)}
    assert _search(client, h, "a") == {"s0", "s1", "s2"}
    r = client.patch(f"/specimens/{ids['s1']}", json={"label": "b"})
    assert r.status_code == 200, r.text
    assert r.json() == {"specimen_id": ids["s1"], "name": "s1", "label": "b", "previous": "a"}
    assert client.get(f"/specimens/{ids['s1']}").json()["label"] == "b"
    assert _search(client, h, "a") == {"s0", "s2"} and _search(client, h, "b") == {"s1"}
    r = client.patch(f"/specimens/{ids['s1']}", json={"label": None})
    assert r.status_code == 200 and r.json()["label"] is None
    # the same name uploaded again with a new label is no longer a conflict with "a"
    assert h.upload(client, "s1", h.cloud(1, n=500), status=200)["status"] == "exists"


def test_relabel_errors(client, h) -> None:
    sid = h.upload(client, "s0", h.cloud(0, n=500), label="a")["specimen_id"]
    assert client.patch("/specimens/999", json={"label": "b"}).status_code == 404
    for body in ({"label": ""}, {"label": "x" * 256}, {"labels": "b"}, {}):
        r = client.patch(f"/specimens/{sid}", json=body)
        assert r.status_code == 422, (body, r.text)
    assert client.get(f"/specimens/{sid}").json()["label"] == "a"
