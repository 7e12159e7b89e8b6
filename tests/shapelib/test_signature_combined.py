"""Tests of the ``combined-3d-v1`` space and the distance moments it adds to the profile."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shapelib import fit, generate_with_truth
from shapelib.descriptors import distance_moments, distance_names
from shapelib.errors import InvalidParameterError
from shapelib.rotation import random_rotation
from shapelib.signature import (
    attach_residuals,
    coarse,
    combined_raw,
    get_space,
    signature,
    signature_spaces,
)

C1, V1, V2 = "combined-3d-v1", "superquadric-3d-v1", "superquadric-3d-v2"


def cloud(seed: int, n: int = 1500, size=(1.0, 0.6, 0.4), eps=(0.4, 1.3)) -> np.ndarray:
    pts, _ = generate_with_truth("superquadric", size=size, eps=eps, n=n, noise=0.01,
                                 seed=seed)
    return pts


def sig(points: np.ndarray) -> np.ndarray:
    return signature(attach_residuals(fit(points, seed=0), points), C1)


def test_registry_lists_it_with_the_v1_coarse_level():
    s = signature_spaces()[C1]
    assert s["levels"] == {"coarse": 7, "combined": s["dim"]} and s["dim"] == 57
    assert s["components"][:7] == signature_spaces()[V1]["components"][:7]
    x = cloud(1)
    res = attach_residuals(fit(x, seed=0), x)
    np.testing.assert_array_equal(coarse(signature(res, C1), C1), coarse(signature(res, V1), V1))
    assert combined_raw(res).shape == (78,)


def test_distance_moments_exactly_pose_scale_and_order_invariant():
    rng = np.random.default_rng(3)
    x = cloud(2, n=3000)
    y = (7.5 * x @ random_rotation(rng, 3).T + rng.normal(0, 20, 3))[rng.permutation(len(x))]
    a, b = distance_moments(x), distance_moments(y)
    assert a.shape == (len(distance_names()),)
    np.testing.assert_allclose(b, a, rtol=1e-9)
    other = distance_moments(cloud(2, n=3000, size=(1.0, 0.3, 0.3), eps=(1.0, 1.0)))
    assert np.max(np.abs(other - a) / np.abs(a)) > 0.05  # and they do tell shapes apart


def test_distance_moments_relative_weights_and_large_clouds():
    x = cloud(4, n=600)
    w = np.random.default_rng(5).uniform(0.5, 2.0, len(x))
    np.testing.assert_allclose(distance_moments(x, 3 * w), distance_moments(x, w), rtol=1e-12)
    big = cloud(6, n=20_000)  # row and column subsets, about 4096 x 512 distances
    np.testing.assert_allclose(distance_moments(big), distance_moments(cloud(7, n=20_000)),
                               rtol=0.02)


def test_fit_signature_rigid_motion_scale_order_and_discrimination():
    rng = np.random.default_rng(8)
    x = cloud(9)
    y = (0.2 * x @ random_rotation(rng, 3).T + rng.normal(0, 50, 3))[rng.permutation(len(x))]
    same = float(np.linalg.norm(sig(x) - sig(y)))
    other = float(np.linalg.norm(sig(x) - sig(cloud(9, eps=(0.9, 0.5)))))
    assert same < 0.25 * other, (same, other)


def test_determinism_bit_identical():
    x = cloud(10)
    assert sig(x).tobytes() == sig(x.copy()).tobytes()


def test_profile_stored_before_the_distance_moments_serves_v2_not_combined():
    x = cloud(11)
    res = fit(x, seed=0)
    n_old = len(res.residual_profile()) - len(distance_names())
    old = replace(res, points=None, metrics={
        **res.metrics, "residual_profile": res.residual_profile()[:n_old].tolist()})
    np.testing.assert_array_equal(signature(old, V2), signature(res, V2))
    with pytest.raises(InvalidParameterError, match="residual_profile"):
        signature(old, C1)


def test_bare_parameters_have_a_finite_signature():
    from shapelib.params import SuperquadricParams

    p = SuperquadricParams(size=(1.0, 0.5, 0.3), eps=(0.3, 1.5))
    v = signature(p, C1)
    assert v.shape == (get_space(C1).dim,) and v.dtype == np.float32 and np.isfinite(v).all()
