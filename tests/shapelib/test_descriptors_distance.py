"""The distance moments (:func:`shapelib.descriptors.distance_moments`) against the formula
they replaced: one pass of power sums over the pairs (compiled, or numpy blocks) instead of a
distance matrix normalised first and ``d**k`` per power.  Same quantity, rounding only."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from shapelib import _kernels
from shapelib.descriptors import (
    DISTANCE_COLS,
    DISTANCE_POWERS,
    DISTANCE_ROWS,
    DISTANCE_SOFTENING,
    distance_moments,
)

KERNELS = ["numpy"] + (["numba"] if _kernels.HAVE_NUMBA else [])


def reference(points: np.ndarray, weights: np.ndarray | None = None, *,
              all_pairs: bool = False) -> np.ndarray:
    """The formula of distance_moments before the power sums (main at b5ac66a), verbatim."""
    x = np.asarray(points, dtype=float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    x = x - (w / w.sum()) @ x
    r = np.linalg.norm(x, axis=1)
    order = np.argsort(r, kind="stable")
    rows = order if all_pairs else order[:: -(-len(x) // DISTANCE_ROWS)]
    cols = order if all_pairs else order[:: max(1, len(x) // DISTANCE_COLS)]
    a, b = x[rows], x[cols]
    d2 = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :] - 2.0 * a @ b.T
    d = np.sqrt(np.maximum(d2, 0.0))
    pw = w[rows][:, None] * w[cols][None, :]
    keep = (rows[:, None] != cols[None, :]) & (d > 1e-6 * float(r.max()))
    pw = np.where(keep, pw, 0.0)
    pw = pw / pw.sum()
    d = d / float(np.sum(pw * d))
    out = [float(np.sum(pw * d**k)) for k in DISTANCE_POWERS]
    return np.array(out + [float(np.sum(pw / (d + DISTANCE_SOFTENING)))])


@st.composite
def clouds(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray | None, bool]:
    """Anisotropic, offset, any-scale clouds; some with weights (zeros included), some with
    exact duplicates, some using every pair."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(4, 1500))
    x = rng.normal(size=(n, 3)) * rng.uniform(0.05, 3.0, size=3)
    if draw(st.booleans()):
        x = np.abs(x) ** draw(st.floats(0.3, 3.0))       # skewed radii
    if draw(st.booleans()) and n > 8:
        k = draw(st.integers(1, n // 4))
        x[rng.integers(0, n, k)] = x[rng.integers(0, n, k)]   # exact duplicates
    offset = rng.normal(size=3) * 10.0 ** draw(st.floats(-3.0, 2.0))   # relative to the size
    x = (x + offset) * 10.0 ** draw(st.integers(-30, 30))
    w = None
    if draw(st.booleans()):
        w = rng.uniform(0.0, 2.0, n)
        w[rng.random(n) < 0.1] = 0.0
        w[:2] = 1.0
    return x, w, draw(st.booleans()) and n <= 600


@pytest.mark.parametrize("kernels", KERNELS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=clouds())
def test_equals_the_old_formula_to_1e_12_relative(kernels: str,
                                                  case: tuple[np.ndarray, np.ndarray | None,
                                                              bool]) -> None:
    x, w, all_pairs = case
    want = reference(x, w, all_pairs=all_pairs)
    assume(np.all(np.isfinite(want)))     # (fewer than two distinct points)
    with _kernels.use(kernels):
        got = distance_moments(x, w, all_pairs=all_pairs)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("kernels", KERNELS)
def test_subsets_of_a_large_cloud_and_extreme_scales(kernels: str) -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(9000, 3)) * [1.0, 0.5, 0.2]       # strided rows and columns
    with _kernels.use(kernels):
        got = distance_moments(x)
        np.testing.assert_allclose(got, reference(x), rtol=1e-12, atol=0)
        # d^4 of raw coordinates would overflow at 1e80 and underflow at 1e-80: the exact
        # power-of-two rescale keeps the same bits at every power-of-two scale
        for s in (2.0**270, 2.0**-270):
            np.testing.assert_array_equal(distance_moments(x * s), got)
        for s in (1e80, 1e-80):
            np.testing.assert_allclose(distance_moments(x * s), got, rtol=1e-12, atol=0)


def test_compiled_and_numpy_paths_agree_on_a_fit_sized_cloud() -> None:
    if not _kernels.HAVE_NUMBA:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(5)
    x = rng.normal(size=(2048, 3)) ** 3
    w = rng.uniform(0.5, 1.5, 2048)
    with _kernels.use("numpy"):
        a = distance_moments(x, w)
    with _kernels.use("numba"):
        b = distance_moments(x, w)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=0)
    assert not np.array_equal(a, reference(x))   # the weights count


@pytest.mark.parametrize("points", [np.empty((0, 3)), np.ones((1, 3)), np.zeros((5, 2)),
                                    np.ones((4, 3)),
                                    np.array([[0.0, 0, 0], [1, 0, 0], [np.nan, 0, 0]]),
                                    np.array([[0.0, 0, 0], [np.inf, 0, 0], [1, 1, 1]])])
def test_bad_points_are_one_clear_error(points: np.ndarray) -> None:
    from shapelib.errors import InvalidPointsError

    with pytest.raises(InvalidPointsError, match="distance moments need"):
        distance_moments(points)


def test_bad_weights_are_one_clear_error() -> None:
    from shapelib.errors import InvalidPointsError

    x = np.random.default_rng(3).normal(size=(20, 3))
    for w in (np.full(20, np.nan), -np.ones(20), np.zeros(20), np.ones(19)):
        with pytest.raises(InvalidPointsError, match="weights"):
            distance_moments(x, weights=w)


@pytest.mark.parametrize("scale", [2.0 ** -990, 2.0 ** 990])
def test_extreme_scales_give_the_unit_scale_moments(scale: float) -> None:
    # radii of ~1e-298 / 1e298: their squares would underflow / overflow
    x = np.random.default_rng(4).normal(size=(300, 3))
    np.testing.assert_array_equal(distance_moments(x * scale), distance_moments(x))
