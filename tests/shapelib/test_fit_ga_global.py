"""The GA escapes a local minimum that traps single-start Levenberg-Marquardt (issue #2)."""

from __future__ import annotations

import numpy as np

import shapelib
from shapelib.eof import eof_value
from shapelib.metrics import surface_distance


def _square_case():
    # A square-ish superellipse (a1 ~ a2, eps ~ 0.2): its covariance is isotropic, so the
    # moment frame is arbitrary and LM from it can settle on the pi/4-turned "diamond" basin.
    rng = np.random.default_rng(8)
    a = rng.uniform(0.5, 1.0)
    size = [a, a * rng.uniform(0.95, 1.05)]
    eps = [rng.uniform(0.15, 0.3)]
    pts, truth = shapelib.generate_with_truth("superellipse", size=size, eps=eps, n=500,
                                              noise=0.005, seed=8)
    return pts, truth, max(size)


def test_ga_finds_global_optimum_where_single_start_lm_is_trapped():
    pts, truth, scale = _square_case()
    best = eof_value(truth, pts, "eof2")  # the truth bounds the global optimum from above
    lm = shapelib.fit(pts, multistart=False, robust=False)
    ga = shapelib.fit(pts, optimizer="ga", seed=0)
    hybrid = shapelib.fit(pts, optimizer="hybrid", seed=0)
    # single-start LM: a local minimum, several times worse than the truth, visibly wrong
    assert lm.eof > 3 * best
    assert surface_distance(lm.params, truth, n=2000) / scale > 0.01
    # the GA alone lands in the global basin; LM polish from there reaches the optimum
    assert ga.eof < 1.5 * best
    assert hybrid.eof <= 1.01 * best
    assert surface_distance(hybrid.params, truth, n=2000) / scale < 0.002


def test_ga_is_deterministic_for_a_seed():
    pts, _, _ = _square_case()
    a = shapelib.fit(pts, optimizer="ga", seed=3, population=32, generations=20)
    b = shapelib.fit(pts, optimizer="ga", seed=3, population=32, generations=20)
    assert np.array_equal(a.params.size, b.params.size)
    assert np.array_equal(a.params.rotation, b.params.rotation)
    assert a.config["seed"] == 3 and a.config["optimizer"] == "ga"
