"""The method's case studies as regression tests (issue 14, item 6): the progression of its
Table 1 on the 2D extended curve.

The snowman split and the square/diamond choice have theirs in test_segment.py
(``test_split_plane_finds_the_neck``, ``test_segmentation_beats_single_fit_on_snowman``) and
test_canonical.py (``test_select_min_volume_picks_the_square_over_the_diamond``).
"""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib.defaults import TOL
from shapelib.extended import generate_extended

#: Table 1's final curve: sizes and the five control values of f(theta); the values above the
#: exponent bound are clipped to it.
SIZE = (8.2711, 4.0929)
CONTROLS = np.minimum([0.2645, 0.75, 1.5772, 2.0651, 2.5322], TOL.eps_max)


def _progression(n: int, eof: str | None):
    pts, truth = generate_extended(size=SIZE, controls=CONTROLS, n=n, noise=0.0,
                                   pose="identity", seed=0)
    res = shapelib.fit(pts, model="extended", control_points=(1, 6), eof=eof)
    return res, truth


def _check_reaches_the_curve(res, truth) -> None:
    levels = {h["control_points"]: h["eof"] for h in res.history}
    falling = [levels[p] for p in range(1, 6)]
    assert all(b < a for a, b in zip(falling, falling[1:], strict=False)), falling
    assert res.metrics["control_points"] == 5 and falling[-1] < 1e-12 * falling[0]
    np.testing.assert_allclose(res.params.size, truth.size, rtol=1e-6)
    np.testing.assert_allclose(res.params.controls, CONTROLS, atol=1e-6)
    np.testing.assert_allclose(res.params.rotation, np.eye(2), atol=1e-6)


@pytest.mark.parametrize("eof", [None, "eof2"])
def test_table1_progression_reaches_the_curve_on_20_points(eof) -> None:
    _check_reaches_the_curve(*_progression(20, eof))


@pytest.mark.xfail(strict=True, reason=(
    "issue 14: on 200 clean points both 2D starting frames (the plain fit and its quarter "
    "turn) end half-turned (eof2 levels 3.74, 0.99, 0.47, 0.157, 0.170, 0.033 at p = 6, "
    "sizes 8.231 x 4.023); adding the two half-turned frames reaches the curve at p = 5 but "
    "costs 1.5-1.8x the CPU of 2D extended fits (60 Momocs outlines), so it is not in"))
@pytest.mark.parametrize("eof", [None, "eof2"])
def test_table1_progression_reaches_the_curve_on_200_points(eof) -> None:
    _check_reaches_the_curve(*_progression(200, eof))
