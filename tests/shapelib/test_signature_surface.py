"""Tests of ``extended-3d-v2`` (:mod:`shapelib.signature.surface`): a function of the fitted
parameters only, pose/scale invariant, deterministic, continuous, and stable across samplings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams, generate_extended
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation
from shapelib.signature import get_space, signature, signature_spaces
from shapelib.signature.surface import surface_quadrature, surface_raw

SPACE = "extended-3d-v2"
FAST = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def random_ext(rng: np.random.Generator, p_eta: int = 5, p_omega: int = 8) -> ExtendedParams:
    return ExtendedParams(size=np.exp(rng.uniform(np.log(0.3), 0.0, 3)),
                          controls_eta=rng.uniform(0.2, 1.8, p_eta),
                          controls_omega=rng.uniform(0.2, 1.8, p_omega),
                          rotation=random_rotation(rng, 3), translation=rng.normal(0, 2, 3))


def test_space_is_registered_with_its_levels():
    s = signature_spaces()[SPACE]
    assert s["model"] == "extended" and s["spatial_dim"] == 3 and s["version"] == 2
    assert list(s["levels"]) == ["coarse", "surface"] and s["levels"]["surface"] == s["dim"]
    k = s["levels"]["coarse"]
    assert s["components"][:k] == signature_spaces()["extended-3d-v1"]["components"][:k]
    # not a default: extended fits keep extended-3d-v1 (it does not win on real data)
    assert shapelib.signature.space_for(random_ext(np.random.default_rng(0))) == "extended-3d-v1"


def test_quadrature_lies_on_the_surface_and_its_weights_are_the_area():
    p = random_ext(np.random.default_rng(1))
    x, w = surface_quadrature(p)
    q = p.replace(rotation=np.eye(3), translation=np.zeros(3))
    np.testing.assert_allclose(q.inside_outside(x), 1.0, atol=1e-9)
    area = float(q.mesh(192).area)  # a finer mesh of the same surface
    assert abs(w.sum() - area) < 0.01 * area
    assert np.all(w > 0)


@FAST
@given(st.integers(0, 2**31 - 1))
def test_pose_and_scale_invariance(seed):
    rng = np.random.default_rng(seed)
    p = random_ext(rng)
    base = signature(p, SPACE)
    moved = p.replace(size=p.size * 10 ** rng.uniform(-1, 1), rotation=random_rotation(rng, 3),
                      translation=rng.normal(0, 100, 3))
    np.testing.assert_allclose(signature(moved, SPACE), base, atol=2e-3)


def test_deterministic_and_points_are_not_read():
    rng = np.random.default_rng(2)
    p = random_ext(rng)
    x = p.sample_surface(300, seed=3)
    a = signature(p, SPACE)
    b = signature(p, SPACE, points=x)
    c = signature(p, SPACE, points=x[rng.permutation(len(x))][:100])
    for v in (b, c):
        np.testing.assert_array_equal(v.view(np.uint32), a.view(np.uint32))
    assert a.dtype == np.float32 and a.shape == (get_space(SPACE).dim,)


@FAST
@given(st.integers(0, 2**31 - 1))
def test_small_parameter_changes_move_the_vector_a_little(seed):
    """Continuity (what makes the level stable): the quadrature has no random draw, so a
    1e-3 change of the exponent controls moves the vector far less than a new shape does."""
    rng = np.random.default_rng(seed)
    p = random_ext(rng)
    base = signature(p, SPACE)
    near = p.replace(controls_eta=p.controls_eta * (1 + 1e-3 * rng.standard_normal(5)),
                     controls_omega=p.controls_omega * (1 + 1e-3 * rng.standard_normal(8)))
    other = signature(random_ext(rng), SPACE)
    step = float(np.linalg.norm(signature(near, SPACE) - base))
    assert step < 0.02 * float(np.linalg.norm(other - base))


def test_plain_models_are_the_constant_exponent_case():
    rng = np.random.default_rng(4)
    q = SuperquadricParams(size=[1.0, 0.6, 0.4], eps=[0.4, 1.3], rotation=random_rotation(rng, 3),
                           translation=[1.0, 2.0, 3.0])
    e = ExtendedParams.from_plain(q, p=4, p_omega=6)
    np.testing.assert_allclose(surface_raw(q), surface_raw(e), atol=1e-9)
    np.testing.assert_allclose(signature(q, SPACE), signature(e, SPACE), atol=1e-5)


def test_halves_of_one_shape_are_nearer_than_other_shapes():
    """Stability across samplings: extended fits of two disjoint, posed halves of one shape
    land nearer each other than any other of four distinct shapes' fits."""
    shapes = [((1.0, 0.7, 0.5), (0.4, 1.0, 1.6), (0.5, 1.2, 0.8, 1.5)),
              ((1.0, 0.4, 0.3), (1.2, 0.3, 1.2), (0.3, 0.3, 0.3, 0.3)),
              ((0.8, 0.8, 0.6), (1.0, 1.0, 1.0), (1.6, 0.4, 1.6, 0.4)),
              ((1.0, 0.9, 0.2), (0.2, 0.8, 0.2), (1.0, 1.0, 1.0, 1.0))]
    rng = np.random.default_rng(5)
    a, b = [], []
    for k, (size, ce, co) in enumerate(shapes):
        pts, _ = generate_extended(size, ce, co, n=2400, noise=0.01, seed=k)
        perm = rng.permutation(len(pts))
        for half, out in ((perm[:1200], a), (perm[1200:], b)):
            y = pts[half] @ random_rotation(rng, 3).T * 10 ** rng.uniform(-1, 1)
            out.append(signature(shapelib.fit(y, model="extended", seed=0), SPACE))
    d = np.linalg.norm(np.array(a)[:, None] - np.array(b)[None], axis=-1)
    assert np.all(np.argmin(d, axis=1) == np.arange(len(shapes)))
    assert np.all(np.argmin(d, axis=0) == np.arange(len(shapes)))


def test_bad_input_one_clear_error():
    p2 = ExtendedParams(size=[1.0, 0.5], controls=[0.5, 1.0, 1.5])
    with pytest.raises(InvalidParameterError, match="3D"):
        signature(p2, SPACE)
    with pytest.raises(InvalidParameterError, match="3D model"):
        surface_raw(p2)
    with pytest.raises(InvalidParameterError, match="expected a FitResult"):
        signature(np.zeros(3), SPACE)
