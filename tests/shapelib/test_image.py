"""Tests of :func:`shapelib.outline_from_image` on images drawn with scikit-image."""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib.errors import InvalidParameterError, UnsupportedFormatError

skimage = pytest.importorskip("skimage")
from skimage import draw, io  # noqa: E402


def _ellipse_image(path, dark=True, ext="png"):
    img = np.full((200, 300), 230 if dark else 20, np.uint8)
    rr, cc = draw.ellipse(100, 150, 60, 90, shape=img.shape)
    img[rr, cc] = 20 if dark else 230
    rr, cc = draw.disk((20, 20), 8, shape=img.shape)  # a small distractor
    img[rr, cc] = 20 if dark else 230
    p = path / f"ell.{ext}"
    io.imsave(p, img, check_contrast=False)
    return p


@pytest.mark.parametrize("ext", ["png", "tif", "bmp", "jpg"])
def test_outline_with_calibration(tmp_path, ext):
    p = _ellipse_image(tmp_path, ext=ext)
    cal = {"origin": (150, 100), "scale": 0.5, "rotation": 30.0}
    xy = shapelib.outline_from_image(p, calibration=cal)
    assert xy.shape[1] == 2 and len(xy) > 200
    np.testing.assert_allclose(xy.mean(axis=0), 0.0, atol=0.5)
    res = shapelib.fit(xy)
    np.testing.assert_allclose(sorted(res.params.size), [30.0, 45.0], rtol=0.02)
    ang = np.degrees(np.arctan2(res.params.rotation[1, 0], res.params.rotation[0, 0])) % 180
    big = int(np.argmax(res.params.size))
    ang = (ang + (0 if big == 0 else 90)) % 180
    assert abs(ang - 30.0) < 2.0


def test_roi_and_bright_object(tmp_path):
    p = _ellipse_image(tmp_path, dark=False)
    xy = shapelib.outline_from_image(p, roi=(0, 0, 40, 40))  # only the small disc
    r = np.linalg.norm(xy - xy.mean(axis=0), axis=1)
    np.testing.assert_allclose(r.mean(), 8.0, rtol=0.1)
    # y axis points up: the disc (row 20) is above the ellipse centre (row 100) in world y
    full = shapelib.outline_from_image(p, foreground="bright")
    assert xy[:, 1].mean() > full[:, 1].mean()


def test_errors(tmp_path):
    with pytest.raises(InvalidParameterError, match="no such image"):
        shapelib.outline_from_image(tmp_path / "missing.png")
    bad = tmp_path / "a.gif"
    bad.write_bytes(b"GIF89a")
    with pytest.raises(UnsupportedFormatError):
        shapelib.outline_from_image(bad)
    p = _ellipse_image(tmp_path)
    with pytest.raises(InvalidParameterError, match="calibration"):
        shapelib.outline_from_image(p, calibration={"scale": -1})
    with pytest.raises(InvalidParameterError, match="roi"):
        shapelib.outline_from_image(p, roi=(0, 0, 1, 1))
