"""2D outlines from images: threshold, largest contour, pixel-to-world calibration.

Reads PNG, JPEG, TIFF and BMP through scikit-image (imported on first use).  The outline is
the longest iso-contour of the thresholded foreground (:func:`skimage.measure.find_contours`,
sub-pixel), optionally inside a region of interest, mapped to world coordinates::

    world = R(rotation) @ (scale * [col - origin_col, -(row - origin_row)])

so the world y axis points up (image rows point down).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .errors import FileTooLargeError, InvalidParameterError, UnsupportedFormatError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
#: Largest image decoded (width x height): a grey float copy of 25 megapixels is 200 MB, and
#: a few hundred kB of PNG can claim far more (a decompression bomb).
MAX_IMAGE_PIXELS = 25_000_000


def _calibration(cal: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """``origin`` (col, row) pixels, ``scale`` (sx, sy) world units per pixel, ``rotation``
    (radians) from a calibration mapping (keys ``origin``, ``scale``, ``rotation`` degrees)."""
    if cal is None:
        return np.zeros(2), np.ones(2), 0.0
    if not isinstance(cal, dict):
        raise InvalidParameterError("calibration must be a dict with keys origin, scale, "
                                    f"rotation; got {type(cal).__name__}")
    unknown = set(cal) - {"origin", "scale", "rotation"}
    if unknown:
        raise InvalidParameterError(f"unknown calibration key(s): {', '.join(sorted(unknown))}")
    origin = np.asarray(cal.get("origin", (0.0, 0.0)), dtype=float).ravel()
    scale = np.asarray(cal.get("scale", 1.0), dtype=float).ravel()
    if scale.size == 1:
        scale = np.repeat(scale, 2)
    rot = float(cal.get("rotation", 0.0))
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise InvalidParameterError(f"calibration origin must be (col, row), got {origin}")
    if scale.shape != (2,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise InvalidParameterError(f"calibration scale must be > 0, got {scale}")
    if not np.isfinite(rot):
        raise InvalidParameterError(f"calibration rotation must be finite, got {rot}")
    return origin, scale, np.deg2rad(rot)


def pixels_to_world(rc: np.ndarray, calibration: Any = None) -> np.ndarray:
    """Map (row, col) pixel coordinates (N, 2) to world (N, 2); see module docstring."""
    origin, scale, rot = _calibration(calibration)
    rc = np.asarray(rc, dtype=float)
    xy = np.stack([rc[:, 1] - origin[0], -(rc[:, 0] - origin[1])], axis=1) * scale
    c, s = np.cos(rot), np.sin(rot)
    return xy @ np.array([[c, -s], [s, c]]).T


def _roi(roi: Any, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """``(row0, col0, row1, col1)`` half-open box clipped to the image."""
    if roi is None:
        return 0, 0, shape[0], shape[1]
    try:
        r0, c0, r1, c1 = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"roi must be (row0, col0, row1, col1), got {roi!r}") from None
    r0, r1 = max(r0, 0), min(r1, shape[0])
    c0, c1 = max(c0, 0), min(c1, shape[1])
    if r1 - r0 < 3 or c1 - c0 < 3:
        raise InvalidParameterError(f"roi {roi!r} leaves less than 3x3 pixels of a "
                                    f"{shape[0]}x{shape[1]} image")
    return r0, c0, r1, c1


def outline_from_image(path: str | os.PathLike[str], *, roi: Any = None,
                       threshold: float | None = None, foreground: str = "auto",
                       calibration: dict[str, Any] | None = None,
                       min_points: int = 16) -> np.ndarray:
    """The outline (N, 2) of the main object in an image, in world coordinates.

    Parameters
    ----------
    path : str or path-like
        PNG, JPEG, TIFF or BMP file (colour images are converted to grey).
    roi : (row0, col0, row1, col1), optional
        Region of interest in pixels (half-open); the outline keeps full-image pixel
        coordinates before calibration.
    threshold : float, optional
        Grey level separating object from background, in the image's own range; default Otsu.
    foreground : {"auto", "dark", "bright"}
        Which side of the threshold is the object; ``"auto"``: the side that covers less of the
        region's border.
    calibration : dict, optional
        ``{"origin": (col, row), "scale": s or (sx, sy), "rotation": degrees}``: pixel
        position of the world origin, world units per pixel, counter-clockwise rotation.
    min_points : int
        Fewest contour points accepted.

    Returns
    -------
    (N, 2) float
        Closed outline (last point not repeated), world units.
    """
    from skimage import color, filters, io, measure

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise InvalidParameterError(f"no such image file: {p}")
    if os.path.splitext(p)[1].lower() not in IMAGE_EXTENSIONS:
        raise UnsupportedFormatError(f"{os.path.basename(p)}: unsupported image type; use one "
                                     f"of {', '.join(IMAGE_EXTENSIONS)}")
    if foreground not in ("auto", "dark", "bright"):
        raise InvalidParameterError(f"foreground must be 'auto', 'dark' or 'bright', got "
                                    f"{foreground!r}")
    _calibration(calibration)  # check before any work
    _check_pixels(p)
    try:
        img = io.imread(p)
    except (OSError, ValueError) as exc:
        raise UnsupportedFormatError(f"{os.path.basename(p)}: cannot read image ({exc})") from None
    img = np.asarray(img)
    if img.ndim == 3:
        if img.shape[-1] == 4:
            img = img[..., :3]
        img = color.rgb2gray(img) if img.shape[-1] == 3 else img[..., 0]
    if img.ndim != 2:
        raise UnsupportedFormatError(f"{os.path.basename(p)}: expected a 2D image, got shape "
                                     f"{img.shape}")
    img = img.astype(float)
    r0, c0, r1, c1 = _roi(roi, img.shape)
    sub = img[r0:r1, c0:c1]
    if np.ptp(sub) == 0:
        raise InvalidParameterError("the image region is uniform: no outline to find")
    thr = float(filters.threshold_otsu(sub)) if threshold is None else float(threshold)
    mask = sub > thr
    if foreground == "dark" or (foreground == "auto" and _border_fraction(mask) > 0.5):
        mask = ~mask
    if not mask.any() or mask.all():
        raise InvalidParameterError(f"threshold {thr:g} leaves no object in the region")
    padded = np.pad(mask.astype(float), 1)  # closes contours that touch the region's edge
    contours = measure.find_contours(padded, 0.5)
    if not contours:
        raise InvalidParameterError("no outline found")
    best = max(contours, key=len)
    if np.allclose(best[0], best[-1]):
        best = best[:-1]
    if len(best) < min_points:
        raise InvalidParameterError(f"outline has {len(best)} points, fewer than min_points="
                                    f"{min_points}")
    rc = best - 1.0 + np.array([r0, c0])
    return pixels_to_world(rc, calibration)


def _border_fraction(mask: np.ndarray) -> float:
    border = np.concatenate([mask[0], mask[-1], mask[:, 0], mask[:, -1]])
    return float(border.mean())


def _check_pixels(path: str) -> None:
    """Refuse an image over :data:`MAX_IMAGE_PIXELS` from its header, before decoding it."""
    import PIL.Image

    name = os.path.basename(path)
    try:
        with PIL.Image.open(path) as im:  # lazy: reads the header only
            width, height = im.size
    except (OSError, ValueError, PIL.Image.DecompressionBombError) as exc:
        raise UnsupportedFormatError(f"{name}: cannot read image ({exc})") from None
    if width * height > MAX_IMAGE_PIXELS:
        raise FileTooLargeError(f"{name} is {width:,} x {height:,} pixels, more than the limit "
                                f"of {MAX_IMAGE_PIXELS:,} pixels")


__all__ = ["IMAGE_EXTENSIONS", "MAX_IMAGE_PIXELS", "outline_from_image", "pixels_to_world"]
