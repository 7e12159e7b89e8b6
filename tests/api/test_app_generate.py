"""GET /generate (slider geometry) and POST /outline (image outlines)."""

from __future__ import annotations

import io

import numpy as np
import pytest


def test_generate_plain_3d(client):
    g = client.get("/generate", params={"size": "1,0.7,0.5", "eps": "0.5,1.5",
                                        "resolution": 8}).json()
    assert g["dim"] == 3 and len(g["geometry"]["faces"]) == 2 * 16 * (8 - 1)
    v = np.array(g["geometry"]["vertices"])
    assert np.allclose(np.abs(v).max(axis=0), [1, 0.7, 0.5], atol=1e-6)


def test_generate_2d_with_points(client):
    g = client.get("/generate", params={"size": "1,0.5", "eps": "1", "points": 100,
                                        "noise": 0.01}).json()
    assert g["dim"] == 2 and len(g["points"]) == 100 and len(g["points"][0]) == 2
    assert len(g["splines"]) == 1


def test_generate_extended(client):
    g = client.get("/generate", params={"size": "1,0.7,0.5", "controls_eta": "0.4,1,1.6",
                                        "controls_omega": "0.5,1.2,0.8,1.5"}).json()
    assert [len(s["controls"]) for s in g["splines"]] == [3, 4]
    assert g["params"]["controls_eta"] == [0.4, 1.0, 1.6]
    g2 = client.get("/generate", params={"size": "1,0.5", "controls": "0.5,1.5,0.8"}).json()
    assert g2["dim"] == 2 and len(g2["geometry"]["polyline"]) > 10


@pytest.mark.parametrize(("params", "word"), [
    ({"size": "1,2,3,4", "eps": "1,1"}, "size"),
    ({"size": "1,x,1", "eps": "1,1"}, "size"),
    ({"size": "1,1,1", "eps": "1"}, "eps"),
    ({"size": "1,1,1", "eps": "9,1"}, "eps"),
    ({"size": "1,1,1", "controls_eta": "1,1"}, "controls_omega"),
    ({"size": "1,1,1", "eps": "1,1", "resolution": 1000}, "resolution"),
])
def test_generate_bad_parameters_are_422(client, h, params, word):
    h.assert_error(client.get("/generate", params=params), 422, word)


def test_outline_from_image(client, h):
    pytest.importorskip("skimage", reason="the image extra (scikit-image) is not installed")
    pytest.importorskip("matplotlib", reason="the plot extra (matplotlib) is not installed")
    from matplotlib.image import imsave

    img = np.full((80, 120), 255, np.uint8)
    yy, xx = np.mgrid[:80, :120]
    img[((xx - 60) / 40.0) ** 2 + ((yy - 40) / 20.0) ** 2 <= 1] = 0
    buf = io.BytesIO()
    imsave(buf, img, format="png", cmap="gray")
    r = client.post("/outline", files={"file": ("blob.png", buf.getvalue())})
    assert r.status_code == 200, r.text
    pts = np.array(r.json()["points"])
    assert pts.shape[1] == 2 and len(pts) > 50
    assert np.allclose(np.ptp(pts, axis=0), [80, 40], atol=2)
    h.assert_error(client.post("/outline", files={"file": ("x.xyz", b"1 2\n")}), 422, "image")
