"""The ``superquadric-parts`` signature spaces of multi-part fits (shapelib.decompose)."""

from __future__ import annotations

import numpy as np
import pytest
from _unions import UNIONS_2D, UNIONS_3D, union_cloud

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.rotation import random_rotation
from shapelib.signature import get_space, signature, signature_spaces


@pytest.fixture(scope="module")
def snowman():
    pts, _ = union_cloud(UNIONS_3D["snowman"], 800, seed=3, noise=0.01)
    return pts


@pytest.fixture(scope="module")
def snowman_fit(snowman):
    return shapelib.fit(snowman, model="parts", max_parts=4)


def test_fit_model_parts_is_decompose(snowman, snowman_fit):
    direct = shapelib.decompose(snowman, max_parts=4)
    assert snowman_fit.model == "parts" and snowman_fit.n_parts == direct.n_parts
    assert snowman_fit.eof == direct.eof
    np.testing.assert_array_equal(snowman_fit.signature, direct.signature)


def test_registry_lists_the_parts_spaces():
    spaces = signature_spaces()
    for dim in (3, 2):
        info = spaces[f"superquadric-parts-{dim}d-v1"]
        assert info["model"] == "parts" and info["spatial_dim"] == dim
        assert info["dim"] == len(info["components"]) == max(info["levels"].values())


def test_signature_is_in_the_parts_space(snowman_fit):
    sig = snowman_fit.signature
    assert snowman_fit.signature_space == "superquadric-parts-3d-v1"
    assert sig.dtype == np.float32 and sig.shape == (get_space("superquadric-parts-3d-v1").dim,)
    assert np.all(np.isfinite(sig))


def test_a_parts_fit_has_no_single_model_signature(snowman_fit):
    with pytest.raises(InvalidParameterError, match="superquadric-parts-3d-v1"):
        signature(snowman_fit, space="superquadric-3d-v1")


def test_deterministic(snowman, snowman_fit):
    again = shapelib.fit(snowman, model="parts", max_parts=4)
    np.testing.assert_array_equal(again.signature, snowman_fit.signature)


def test_pose_scale_and_order_invariant(snowman, snowman_fit):
    """A rotated, rescaled, shifted, shuffled copy of the cloud lands far nearer its original
    than a different shape does."""
    rng = np.random.default_rng(11)
    moved = 7.5 * snowman[rng.permutation(len(snowman))] @ random_rotation(rng, 3).T + 3.0
    copy = shapelib.fit(moved, model="parts", max_parts=4).signature
    other_pts, _ = union_cloud(UNIONS_3D["hammer"], 800, seed=3, noise=0.01)
    other = shapelib.fit(other_pts, model="parts", max_parts=4).signature
    same = float(np.linalg.norm(copy - snowman_fit.signature))
    apart = float(np.linalg.norm(other - snowman_fit.signature))
    assert same < 0.1 * apart, (same, apart)


def test_2d_parts_signature():
    pts, _ = union_cloud(UNIONS_2D["ell2"], 500, seed=1, noise=0.01)
    res = shapelib.fit(pts, model="parts", max_parts=3)
    assert res.signature_space == "superquadric-parts-2d-v1"
    rng = np.random.default_rng(2)
    moved = 0.2 * pts[rng.permutation(len(pts))] @ random_rotation(rng, 2).T - 1.0
    copy = shapelib.fit(moved, model="parts", max_parts=3).signature
    other_pts, _ = union_cloud(UNIONS_2D["tee3"], 500, seed=1, noise=0.01)
    other = shapelib.fit(other_pts, model="parts", max_parts=3).signature
    assert np.linalg.norm(copy - res.signature) < 0.2 * np.linalg.norm(other - res.signature)


def test_config_replays_the_fit(snowman, snowman_fit):
    assert snowman_fit.config["model"] == "parts"
    again = shapelib.fit(snowman, **snowman_fit.config)
    assert again.config == snowman_fit.config and again.eof == snowman_fit.eof
    np.testing.assert_array_equal(again.signature, snowman_fit.signature)


def test_a_single_model_has_no_parts_signature():
    params = shapelib.SuperquadricParams(size=(1.0, 0.5, 0.3), eps=(0.5, 1.0))
    with pytest.raises(InvalidParameterError, match="multi-part fits"):
        signature(params, space="superquadric-parts-3d-v1")


def test_bad_parts_options_are_one_clear_error(snowman):
    with pytest.raises(InvalidParameterError, match="part_model must be"):
        shapelib.fit(snowman, model="parts", part_model="cube")
    with pytest.raises(InvalidParameterError, match="max_parts must be"):
        shapelib.fit(snowman, model="parts", max_parts=0)
