"""Checks of point arrays before any fitting work.

:func:`check_points` is the single gate every fitter and loader passes its points through.
It either returns a clean ``(N, d)`` float64 copy or raises
:class:`~shapelib.errors.InvalidPointsError` with one line that names the problem, so the CLI
and the HTTP API can show it as is.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .defaults import TOL
from .errors import InvalidParameterError, InvalidPointsError

__all__ = ["MAX_ABS_COORD", "MIN_REL_EXTENT", "check_points"]

#: Largest accepted |coordinate|.  Squares of larger values overflow float64 (max ~1.8e308),
#: and every fitter squares coordinates (moments, the inside-outside function).
MAX_ABS_COORD = 1e150

#: Smallest accepted ``extent / max|coordinate|``.  Below it the cloud's shape lives in the last
#: few of float64's ~16 significant digits, so centring cannot recover it.
MIN_REL_EXTENT = 1e-9

_SUPPORTED_DIMS = (2, 3)


def check_points(
    points: Any,
    *,
    dim: int | None = None,
    n_params: int | None = None,
    name: str = "points",
) -> np.ndarray:
    """Validate a point cloud and return a clean copy of it.

    Checks run in this order and the first failure is raised: array-like and real-valued;
    2-D; not empty; ``d`` in (2, 3) (or ``d == dim``); enough points for ``n_params``;
    finite; coordinates small enough to square; not all identical; enough relative extent
    for float64 precision; not collinear; (3D) not coplanar.

    Large magnitudes with a normal relative extent (e.g. coordinates around 1e12 spread over
    1e11) are accepted: the fitters normalise.  Points are neither reordered nor deduplicated.

    Parameters
    ----------
    points : (N, d) array_like of float
        Point coordinates, any length unit.
    dim : {2, 3}, optional
        Required dimension ``d``.  ``None`` accepts 2 or 3.
    n_params : int, optional
        Number of parameters of the model to be fitted; at least
        ``TOL.min_points_factor * n_params`` points are then required.
    name : str
        What to call the array in messages.

    Returns
    -------
    (N, d) float64 ndarray
        A C-contiguous copy of ``points``, in the original order.

    Raises
    ------
    InvalidPointsError
        When the array cannot be fitted; the message is one line naming the problem.
    InvalidParameterError
        When ``dim`` or ``n_params`` themselves are invalid.
    """
    if dim is not None and dim not in _SUPPORTED_DIMS:
        raise InvalidParameterError(f"dim must be 2, 3 or None, got {dim!r}")
    if n_params is not None and (
        isinstance(n_params, bool) or not isinstance(n_params, int | np.integer) or n_params < 0
    ):
        raise InvalidParameterError(f"n_params must be a non-negative integer, got {n_params!r}")

    arr = _as_float_array(points, name)

    if arr.ndim != 2:
        if arr.size == 0:
            raise InvalidPointsError(f"{name} is empty (shape {arr.shape})")
        raise InvalidPointsError(
            f"{name} must be a 2-D array of shape (N, d), got shape {arr.shape}"
        )
    n, d = arr.shape
    if n == 0:
        raise InvalidPointsError(f"{name} is empty (shape {arr.shape})")
    if dim is not None and d != dim:
        raise InvalidPointsError(f"{name} must have shape (N, {dim}), got {arr.shape}")
    if d not in _SUPPORTED_DIMS:
        raise InvalidPointsError(f"{name} must have shape (N, 2) or (N, 3), got {arr.shape}")

    if n_params is not None:
        check_count(arr, int(n_params), name)

    bad = ~np.isfinite(arr).all(axis=1)
    n_bad = int(bad.sum())
    if n_bad:
        first = int(np.flatnonzero(bad)[0])
        raise InvalidPointsError(
            f"{name} has {n_bad} row{'s' if n_bad != 1 else ''} with NaN or inf "
            f"(first at row {first})"
        )

    max_abs = float(np.abs(arr).max())
    if max_abs > MAX_ABS_COORD:
        raise InvalidPointsError(
            f"{name} has coordinates up to {max_abs:.3g}; |x| > {MAX_ABS_COORD:.0e} overflows "
            "float64 squares: rescale the points"
        )

    extent = float(np.ptp(arr, axis=0).max())
    if extent == 0.0:
        if n == 1:
            raise InvalidPointsError(f"{name} has a single point")
        raise InvalidPointsError(f"all {n} {name} are identical ({_fmt_row(arr[0])})")
    if extent / max_abs < MIN_REL_EXTENT:
        raise InvalidPointsError(
            f"{name} span {extent:.3g} at coordinates of magnitude {max_abs:.3g}: relative "
            f"extent {extent / max_abs:.1e} < {MIN_REL_EXTENT:.0e} loses float64 precision; "
            "subtract a centre before saving them"
        )

    spreads = _principal_spreads(arr)
    ratio_line = spreads[1] / spreads[0]
    if ratio_line < TOL.degenerate_rel:
        raise InvalidPointsError(
            f"{name} are collinear (principal spread ratio {ratio_line:.1e} "
            f"< {TOL.degenerate_rel:g})"
        )
    if d == 3:
        ratio_plane = spreads[2] / spreads[0]
        if ratio_plane < TOL.degenerate_rel:
            raise InvalidPointsError(
                f"{name} are coplanar: use the 2D model (superellipse) on the plane's "
                f"coordinates (principal spread ratio {ratio_plane:.1e} < {TOL.degenerate_rel:g})"
            )
    return arr


def check_count(arr: np.ndarray, n_params: int, name: str = "points") -> np.ndarray:
    """Raise InvalidPointsError unless ``arr`` (N, d) has enough points for ``n_params``.

    At least ``TOL.min_points_factor * n_params`` points are needed; returns ``arr``.
    """
    n = len(arr)
    needed = TOL.min_points_factor * int(n_params)
    if n < needed:
        raise InvalidPointsError(
            f"{name} has {n} points; at least {needed} are needed "
            f"({TOL.min_points_factor} per parameter, {int(n_params)} parameters)"
        )
    return arr


def _as_float_array(points: Any, name: str) -> np.ndarray:
    """Return ``points`` as a new C-contiguous float64 array or raise InvalidPointsError."""
    if isinstance(points, str | bytes | bytearray | memoryview) or points is None:
        raise InvalidPointsError(
            f"{name} must be an array-like of numbers, got {type(points).__name__}"
        )
    try:
        raw = np.asarray(points)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InvalidPointsError(f"{name} is not a rectangular array of numbers: {exc}") from None
    kind = raw.dtype.kind
    if kind == "c":
        raise InvalidPointsError(f"{name} must be real-valued, got dtype {raw.dtype}")
    if kind not in "iuf" and kind != "O":
        raise InvalidPointsError(f"{name} must hold numbers, got dtype {raw.dtype}")
    try:
        return np.array(raw, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError, OverflowError) as exc:  # object arrays of non-numbers
        raise InvalidPointsError(f"{name} must hold numbers: {exc}") from None


def _principal_spreads(arr: np.ndarray) -> np.ndarray:
    """Singular values of the centred cloud, largest first, shape ``(d,)``.

    The centred points are scaled by their largest |value| first so that the SVD neither
    overflows nor underflows whatever the unit.
    """
    centred = arr - arr.mean(axis=0)
    scale = float(np.abs(centred).max())
    if scale == 0.0:
        return np.zeros(arr.shape[1])
    s = np.linalg.svd(centred / scale, full_matrices=False, compute_uv=False)
    # fewer points than dimensions: the missing spreads are zero
    out = np.zeros(arr.shape[1])
    out[: s.size] = s
    return out


def _fmt_row(row: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in row) + "]"


def check_optimizer(optimizer: Any, allowed: tuple[str, ...]) -> str:
    """``optimizer`` lower-cased, one of ``allowed``."""
    opt = str(optimizer).lower()
    if opt not in allowed:
        raise InvalidParameterError(f"optimizer must be one of {', '.join(allowed)}; "
                                    f"got {optimizer!r}")
    return opt


def check_options(options: dict[str, Any], allowed: set[str], model: str) -> None:
    """No keyword option outside ``allowed`` (named in the error with the model)."""
    unknown = set(options) - allowed
    if unknown:
        raise InvalidParameterError(f"unknown option(s) for model {model!r}: "
                                    f"{', '.join(sorted(unknown))}")


def check_budget(max_nfev: Any, default: int) -> int:
    """``max_nfev`` as an int >= 1 (``default`` when None)."""
    budget = int(max_nfev) if max_nfev is not None else default
    if budget < 1:
        raise InvalidParameterError(f"max_nfev must be >= 1, got {max_nfev}")
    return budget
