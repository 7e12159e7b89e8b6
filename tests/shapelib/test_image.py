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


def test_image_bomb_is_refused_from_its_header(tmp_path):
    """A small PNG claiming 144 megapixels is refused before it is decoded (issue 17)."""
    import struct
    import time
    import zlib

    from shapelib.errors import FileTooLargeError
    from shapelib.image import MAX_IMAGE_PIXELS

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    w = h = 12000
    comp = zlib.compressobj(9)
    idat = b"".join(comp.compress(b"\0" * (w + 1) * 500) for _ in range(h // 500)) + comp.flush()
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
           + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
    p = tmp_path / "bomb.png"
    p.write_bytes(png)
    assert w * h > MAX_IMAGE_PIXELS and len(png) < 600_000
    t0 = time.process_time()
    with pytest.raises(FileTooLargeError, match="12,000 x 12,000 pixels"):
        shapelib.outline_from_image(p)
    assert time.process_time() - t0 < 0.5
