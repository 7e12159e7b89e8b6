"""The ``extended-2d-v2`` levels: descriptors of the fitted outline model's own curve.

Everything here is a function of the fitted parameters only (sizes and the exponent function);
the data points are never read.  The model's curve is drawn in its object frame, so pose is
gone before anything is measured.

``exponent`` level
    What the exponent function does to the curve, where it does anything: the log radius of
    the model minus that of the ellipse through the same axis points (exponent 1, same
    sizes), at fixed angles of the size-sorted object frame.  On the axes every exponent
    gives the same radius (``r(0) = a1``, ``r(pi/2) = a2``), so the exponent function's
    values there are not determined by the curve and move freely between fits of two
    samplings of one outline -- the noise of ``extended-2d-v1``'s model level, which also
    subtracts the function's mean, itself dragged by those values; the log radius against
    the ellipse is zero on the axes by construction, depends on the curve alone, and is
    largest where the curve is most sensitive to the exponent (measured on 244 resampled
    Momocs pairs: within/between variance 0.10-0.13 per entry, against 0.15-0.28 about the
    representative superellipse and 0.19-0.53 for ``extended-2d-v1``'s model level).  The
    frame is known up to a half turn (a rotation by pi, ``theta -> theta + pi``) and, when
    ``a1 < a2``, a quarter turn that sorts the sizes; samples over ``[0, pi)`` are averaged
    over the half turn and the RMS of the antisymmetric part is one more entry.
``curve`` level
    The normalised elliptic Fourier descriptors (Kuhl and Giardina 1982, via :mod:`pyefd`) of
    the model's curve: invariant to rotation, scale and start point by the first harmonic's
    ellipse.  That normalisation leaves two choices: a half turn of the whole (every harmonic
    changes sign; fixed by making the first coefficient positive) and a half turn of the
    start point together with the shape (the even harmonics change sign).  The even
    harmonics are multiplied by ``tanh(f / tau)``, with ``f`` their projection on a fixed
    direction (``EVEN_AXIS`` of :mod:`shapelib._signature_outline`), which the flip leaves
    unchanged and which is continuous everywhere (it fades the even harmonics only of shapes
    whose ``|f|`` is within a few resampling jitters of zero, where the two choices meet).
    The curve level is scaled by one number for all its entries, so its distance stays the
    L2 distance between the two normalised curves (Parseval).

Standardisation (``tests/bench/calibrate_outline.py``, no labels): each level after the
coarse one is centred on its mean over the 968 Momocs outlines' extended fits and scaled by
one number so that its RMS spread over them (square root of the total variance) equals the
coarse level's (the curve level) or a tenth of it (the exponent level: it is part of what the
curve level measures, and at an equal share it cost retrieval on the Momocs files; that
tenth was chosen by looking at them, in sample).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidParameterError

#: Rays (equal angles of the object frame) at which the model's curve is drawn.
CURVE_SAMPLES = 1024
#: Harmonics of the curve's elliptic Fourier descriptors.
EFD_ORDER = 10
#: Angles (object frame, radians) of the exponent level's samples over ``[0, pi)``, the axes
#: left out (the radius change is zero there for every model).
EXPONENT_ANGLES = np.radians([15.0, 30.0, 45.0, 60.0, 75.0, 105.0, 120.0, 135.0, 150.0, 165.0])

_TH = np.linspace(-np.pi, np.pi, CURVE_SAMPLES, endpoint=False)


def exponent_function(params: Any, theta: np.ndarray) -> np.ndarray:
    """Exponent at object-frame angles ``theta`` (a constant for a plain superellipse)."""
    if callable(getattr(params, "eps_theta", None)):
        return np.asarray(params.eps_theta(theta), float)
    if params.dim != 2:
        raise InvalidParameterError(f"an outline space needs a 2D model, got {params.dim}D")
    return np.full(np.shape(theta), float(params.eps[0]))


def log_radius(size: np.ndarray, e: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """log of the model's radius along the object-frame direction ``theta`` (radians).

    ``x(theta) = (a1 cos theta, a2 sin theta) F^(-e/2)``, ``F = |cos|^(2/e) + |sin|^(2/e)``
    (:mod:`shapelib.extended`), so ``log r = log |(a1 c, a2 s)| - (e / 2) log F``.
    """
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
    lc = np.log(np.maximum(c, 1e-300))
    ls = np.log(np.maximum(s, 1e-300))
    lf = np.logaddexp(2 * lc / e, 2 * ls / e)
    return 0.5 * np.log((size[0] * c) ** 2 + (size[1] * s) ** 2) - 0.5 * e * lf


def model_curve(params: Any) -> np.ndarray:
    """The model's closed curve (CURVE_SAMPLES, 2), object frame, world units."""
    size = np.asarray(params.size, float)
    e = exponent_function(params, _TH)
    r = np.exp(log_radius(size, e, _TH))
    return np.stack([r * np.cos(_TH), r * np.sin(_TH)], axis=1)


def _sorted_frame(params: Any) -> tuple[np.ndarray, float]:
    """Sizes sorted ``a1 >= a2`` and the angle offset that maps the sorted frame to the
    model's (a quarter turn when the model's ``a1 < a2``)."""
    size = np.asarray(params.size, float)
    if size[0] >= size[1]:
        return size, 0.0
    return size[::-1].copy(), np.pi / 2


def exponent_level(params: Any) -> np.ndarray:
    """The ``exponent`` level raw entries (11,): the log radius against the ellipse of the
    same sizes at :data:`EXPONENT_ANGLES`, averaged over the half turn, then the RMS of its
    half-turn-antisymmetric part."""
    size, shift = _sorted_frame(params)
    t = np.concatenate([EXPONENT_ANGLES, EXPONENT_ANGLES + np.pi])
    e = exponent_function(params, np.mod(t + shift + np.pi, 2 * np.pi) - np.pi)
    d = log_radius(size, e, t) - log_radius(size, np.ones_like(t), t)
    k = len(EXPONENT_ANGLES)
    sym, anti = (d[:k] + d[k:]) / 2, (d[:k] - d[k:]) / 2
    return np.concatenate([sym, [np.sqrt(np.mean(anti**2))]])


def curve_efd(params: Any, order: int = EFD_ORDER) -> np.ndarray:
    """Normalised elliptic Fourier coefficients (order, 4) of the model's curve, with the
    whole-half-turn sign fixed (first coefficient +1); the even harmonics are left as
    :mod:`pyefd` gives them (see :func:`curve_level`)."""
    import pyefd

    c = pyefd.elliptic_fourier_descriptors(model_curve(params), order=order, normalize=True)
    return c * np.sign(c[0, 0])


def even_projection(c: np.ndarray, even_axis: np.ndarray) -> float:
    """``f``: the even harmonics of coefficients ``c`` (order, 4) along ``even_axis``."""
    return float(c[1::2].ravel() @ even_axis)


def curve_level(params: Any, even_axis: np.ndarray, tau: float,
                order: int = EFD_ORDER) -> np.ndarray:
    """The ``curve`` level raw entries (4 order - 3,): the normalised coefficients less the
    three fixed ones (``a1 = 1, b1 = c1 = 0``), even harmonics times ``tanh(f / tau)``."""
    c = curve_efd(params, order)
    c[1::2] *= np.tanh(even_projection(c, even_axis) / tau)
    return c.ravel()[3:]


def outline_raw(params: Any) -> np.ndarray:
    """The raw ``exponent`` and ``curve`` levels of a 2D model (11 + 37,), unstandardised."""
    from .. import _signature_outline as c

    return np.concatenate([exponent_level(params), curve_level(params, c.EVEN_AXIS, c.TAU)])


def names() -> tuple[list[str], list[str]]:
    """Component names of the exponent and curve levels."""
    ex = [f"dlogr_{int(round(np.degrees(t)))}" for t in EXPONENT_ANGLES] + ["dlogr_antisym"]
    cv = [f"efd{k}_{x}" for k in range(1, EFD_ORDER + 1) for x in "abcd"][3:]
    return ex, cv


def build_space(space_cls: Any, coarse_names: list[str], coarse_offset: np.ndarray,
                coarse_spread: np.ndarray) -> Any:
    """The ``extended-2d-v2`` :class:`~shapelib.signature.spaces.SignatureSpace`."""
    from .. import _signature_outline as c

    ex, cv = names()
    k0, ke, kc = len(coarse_names), len(ex), len(cv)
    return space_cls(
        name="extended-2d-v2", version=2, model="extended", spatial_dim=2,
        components=tuple(coarse_names + ex + cv),
        description=(
            "Extended superellipse (2D), from the fitted parameters only (no data points). "
            "coarse: as superellipse-2d-v1, of the representative superellipse; exponent: "
            "the log radius against the ellipse of the same sizes (what the exponent "
            f"function does to the curve) at {ke - 1} fixed angles off the axes of the "
            "size-sorted object frame, averaged over the frame's half turn, and the RMS of "
            "its half-turn-antisymmetric part; curve: the normalised "
            f"{EFD_ORDER}-harmonic elliptic Fourier descriptors of the model's own curve "
            "(even harmonics' sign fixed smoothly).  Levels scaled to the coarse level's RMS "
            "spread over the Momocs outlines (exponent a tenth; "
            "tests/bench/calibrate_outline.py)."),
        levels={"coarse": k0, "exponent": k0 + ke, "curve": k0 + ke + kc},
        offset=np.concatenate([coarse_offset, c.OFFSET]),
        spread=np.concatenate([coarse_spread, c.SPREAD]),
        weight=np.ones(k0 + ke + kc))
