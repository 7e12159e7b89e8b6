"""Tests of shapelib.validate.check_points."""

from __future__ import annotations

import numpy as np
import pytest

from shapelib.defaults import TOL
from shapelib.errors import InvalidParameterError, InvalidPointsError
from shapelib.validate import check_points


def _ball(n: int = 200, d: int = 3, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, d))


@pytest.mark.parametrize("d", [2, 3])
def test_valid_cloud_is_returned_as_contiguous_float64_copy(d: int) -> None:
    pts = np.asfortranarray(_ball(d=d).astype(np.float32))
    out = check_points(pts)
    assert out.dtype == np.float64
    assert out.flags["C_CONTIGUOUS"]
    assert out.shape == pts.shape
    assert not np.shares_memory(out, pts)
    np.testing.assert_array_equal(out, pts.astype(np.float64))


def test_order_and_duplicates_are_kept() -> None:
    pts = _ball(50)
    pts[10] = pts[3]
    out = check_points(pts)
    np.testing.assert_array_equal(out, pts)


def test_lists_and_integers_are_accepted() -> None:
    out = check_points([[0, 0], [1, 0], [0, 1], [1, 1]])
    assert out.dtype == np.float64 and out.shape == (4, 2)


def test_copy_even_when_already_float64() -> None:
    pts = _ball()
    out = check_points(pts)
    out[0, 0] = 99.0
    assert pts[0, 0] != 99.0


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("abc", "array-like of numbers"),
        (None, "array-like of numbers"),
        ([[1, 2], [3]], "rectangular"),
        (np.array([[1 + 1j, 2, 3]] * 5), "real-valued"),
        (np.array([["a", "b", "c"]] * 5), "must hold numbers"),
        (np.ones(5, dtype=bool).reshape(5, 1), "must hold numbers"),
        (np.ones(6), r"2-D array of shape \(N, d\), got shape \(6,\)"),
        (np.ones((2, 3, 3)), "2-D array"),
        (np.empty((0, 3)), "empty"),
        ([], "empty"),
        (np.ones((10, 4)), r"shape \(N, 2\) or \(N, 3\), got \(10, 4\)"),
        (np.ones((10, 1)), r"shape \(N, 2\) or \(N, 3\), got \(10, 1\)"),
    ],
)
def test_bad_arrays_raise_one_clear_line(bad: object, match: str) -> None:
    with pytest.raises(InvalidPointsError, match=match) as info:
        check_points(bad)
    assert "\n" not in str(info.value)


def test_wrong_dim_message() -> None:
    with pytest.raises(InvalidPointsError, match=r"must have shape \(N, 2\), got \(50, 3\)"):
        check_points(_ball(50, 3), dim=2)
    assert check_points(_ball(50, 2), dim=2).shape == (50, 2)


def test_name_is_used_in_messages() -> None:
    with pytest.raises(InvalidPointsError, match=r"^outline is empty"):
        check_points(np.empty((0, 2)), name="outline")


def test_bad_arguments_are_parameter_errors() -> None:
    with pytest.raises(InvalidParameterError, match="dim"):
        check_points(_ball(), dim=4)
    with pytest.raises(InvalidParameterError, match="n_params"):
        check_points(_ball(), n_params=-1)


def test_too_few_points_says_how_many_are_needed() -> None:
    n_params = 11
    needed = TOL.min_points_factor * n_params
    with pytest.raises(InvalidPointsError, match=f"has {needed - 1} points; at least {needed}"):
        check_points(_ball(needed - 1), n_params=n_params)
    assert check_points(_ball(needed), n_params=n_params).shape == (needed, 3)


def test_nan_and_inf_rows_are_counted() -> None:
    pts = _ball(100)
    pts[5, 0] = np.nan
    pts[7, :] = np.nan  # one row, several NaNs
    pts[40, 2] = -np.inf
    with pytest.raises(InvalidPointsError, match=r"3 rows with NaN or inf \(first at row 5\)"):
        check_points(pts)


def test_identical_points() -> None:
    with pytest.raises(InvalidPointsError, match="all 30 points are identical"):
        check_points(np.tile([1.0, 2.0, 3.0], (30, 1)))
    with pytest.raises(InvalidPointsError, match="single point"):
        check_points([[1.0, 2.0]])


def test_collinear_2d() -> None:
    t = np.linspace(-1, 1, 50)
    with pytest.raises(InvalidPointsError, match="collinear"):
        check_points(np.c_[t, 2 * t + 1])


def test_collinear_3d() -> None:
    t = np.linspace(-1, 1, 50)
    noise = np.random.default_rng(1).normal(scale=1e-7, size=(50, 3))
    with pytest.raises(InvalidPointsError, match="collinear"):
        check_points(np.c_[t, -t, 3 * t] + noise)


def test_coplanar_3d_suggests_the_2d_model() -> None:
    rng = np.random.default_rng(2)
    uv = rng.normal(size=(100, 2))
    basis = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, -1.0]])  # a tilted plane
    pts = uv @ basis + [5.0, -2.0, 1.0]
    with pytest.raises(
        InvalidPointsError,
        match=r"points are coplanar: use the 2D model \(superellipse\) on the plane's coordinates",
    ):
        check_points(pts)
    # the same outline in 2D is fine
    assert check_points(uv).shape == (100, 2)


def test_slightly_thick_plane_is_accepted() -> None:
    pts = _ball(500) * [1.0, 1.0, 10 * TOL.degenerate_rel]
    assert check_points(pts).shape == (500, 3)


def test_huge_coordinates_overflow() -> None:
    pts = _ball() * 1e160
    with pytest.raises(InvalidPointsError, match="overflows float64 squares"):
        check_points(pts)


def test_precision_loss() -> None:
    pts = _ball() * 1e-3 + 1e8  # extent ~ 1e-2 at magnitude 1e8: relative 1e-10
    with pytest.raises(InvalidPointsError, match="loses float64 precision"):
        check_points(pts)


def test_large_magnitude_with_normal_extent_is_valid() -> None:
    pts = _ball() * 1e11 + 1e12
    out = check_points(pts)
    np.testing.assert_array_equal(out, pts)
    assert check_points(_ball() * 1e-12).shape == (200, 3)  # tiny units are fine too


def test_fewer_points_than_dimensions_is_degenerate_not_a_crash() -> None:
    with pytest.raises(InvalidPointsError, match="collinear"):
        check_points([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
