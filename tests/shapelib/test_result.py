"""FitResult: a frozen record that keeps what a signature needs from the points."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

import shapelib
from shapelib.signature import residual_profile


def _fit(n: int = 600, seed: int = 3):
    pts = shapelib.generate(size=(0.8, 0.5, 0.3), eps=(0.4, 0.9), n=n, seed=seed)
    return shapelib.fit(pts), pts


@pytest.mark.parametrize("dim", [2, 3])
def test_residual_profile_is_that_of_the_fitted_points(dim):
    model = "superquadric" if dim == 3 else "superellipse"
    kw = {"size": (0.9, 0.6, 0.4), "eps": (0.6, 1.3)} if dim == 3 else {
        "size": (0.9, 0.5), "eps": (0.7,)}
    pts = shapelib.generate(model, n=800, noise=0.005, seed=4, **kw)
    res = shapelib.fit(pts, model=model)
    keep = pts.copy()
    pts[:] = 0.0  # the caller reuses its buffer: the result kept its own copy
    prof = res.residual_profile()
    np.testing.assert_array_equal(prof, residual_profile(res.params, keep))
    assert "residual_profile" not in res.metrics  # a plain method, not a deferred entry
    assert not res.points.flags.writeable
    d = json.loads(json.dumps(res.to_dict()))  # what storage keeps: the profile included
    assert d["metrics"]["residual_profile"] == prof.tolist()


def test_a_result_without_points_or_profile_says_so():
    from dataclasses import replace

    from shapelib.errors import InvalidParameterError

    res, _ = _fit()
    with pytest.raises(InvalidParameterError, match="no points"):
        replace(res, points=None).residual_profile()


def test_metrics_record_the_stages_the_fit_took():
    res, _ = _fit()
    stages = res.metrics["stages"]
    assert set(stages) == {"robust", "escalated", "robust_fallback", "orthogonal_finish",
                           "rim_prior"}
    assert all(isinstance(v, bool) for v in stages.values())
    assert stages["robust"] is False  # clean samples: the density test finds no strays


def test_pickle_round_trip_keeps_the_metrics():
    res, _ = _fit()
    again = pickle.loads(pickle.dumps(res))
    assert again.metrics == res.metrics


def test_fit_leaves_the_garbage_collector_alone():
    import gc

    before = gc.get_freeze_count()
    _fit(n=300, seed=5)
    assert gc.get_freeze_count() == before


def test_signature_needs_no_points_after_a_fit():
    res, pts = _fit(n=1000, seed=2)
    np.testing.assert_array_equal(res.signature, shapelib.signature_vector(res, points=pts))
