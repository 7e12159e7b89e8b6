"""shapelib.coverage: the visible fraction of a fitted surface."""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib.coverage import visible_fraction
from shapelib.errors import InvalidParameterError


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_whole_surface_is_seen_and_a_half_view_is_half(seed):
    whole, truth = shapelib.generate_with_truth(size=(1.0, 0.7, 0.5), eps=(0.6, 1.2), n=2000,
                                                noise=0.005, seed=seed)
    half, truth_h = shapelib.generate_with_truth(size=(1.0, 0.7, 0.5), eps=(0.6, 1.2), n=2000,
                                                 noise=0.005, partial=True, seed=seed)
    assert visible_fraction(truth, whole) > 0.97
    assert 0.35 < visible_fraction(truth_h, half) < 0.7


def test_one_octant_sees_about_an_eighth():
    pts, truth = shapelib.generate_with_truth(size=(1.0, 1.0, 1.0), eps=(1.0, 1.0), n=4000,
                                              pose="identity", seed=3)
    octant = pts[np.all(pts - truth.translation > 0, axis=1)]
    assert 0.08 < visible_fraction(truth, octant) < 0.2


def test_2d_and_fit_results():
    pts = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.7,), n=400, seed=1)
    res = shapelib.fit(pts)
    assert res.visible_fraction() > 0.97
    half = pts[(pts - pts.mean(axis=0)) @ res.params.rotation[:, 0] > 0]
    assert 0.3 < visible_fraction(res.params, half) < 0.7


def test_bad_input_is_one_clear_error():
    res = shapelib.fit(shapelib.generate(n=300, seed=2))
    with pytest.raises(InvalidParameterError, match="points must be"):
        visible_fraction(res.params, np.zeros((5, 2)))
    with pytest.raises(InvalidParameterError, match="tol"):
        visible_fraction(res.params, res.points, tol=-1.0)
