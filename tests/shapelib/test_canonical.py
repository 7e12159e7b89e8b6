"""Tests of :mod:`shapelib.canonical`: rules, idempotence, same surface, min-volume choice."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shapelib import fit, generate_with_truth, surface_distance
from shapelib.canonical import (
    _SCORE,
    CANON,
    canonical,
    pi4_alternative,
    select_min_volume,
)
from shapelib.errors import InvalidParameterError
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation, rot2d
from shapelib.superquadric import sample_surface, volume

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def params_3d(draw) -> SuperquadricParams:
    """Random 3D params, often on the ambiguous sets (equal sizes / exponents / e = 1)."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    a = np.exp(rng.uniform(np.log(0.2), 0.0, 3))
    e = rng.uniform(0.1, 1.9, 2)
    kind = draw(st.sampled_from(["generic", "a1=a2", "e1=e2", "e2=1", "sphere", "all"]))
    if kind in ("a1=a2", "e2=1", "all"):
        a[1] = a[0]
    if kind in ("e1=e2", "all"):
        e[1] = e[0]
    if kind == "e2=1":
        e[1] = 1.0
    if kind == "sphere":
        a[:] = a[0]
        e[:] = 1.0
    return SuperquadricParams(size=a, eps=e, rotation=random_rotation(rng, 3),
                              translation=rng.normal(0, 3, 3))


@st.composite
def params_2d(draw) -> SuperquadricParams:
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    a = np.exp(rng.uniform(np.log(0.2), 0.0, 2))
    e = rng.uniform(0.1, 1.9, 1)
    kind = draw(st.sampled_from(["generic", "square", "circle"]))
    if kind in ("square", "circle"):
        a[1] = a[0]
    if kind == "circle":
        e[0] = 1.0
    return SuperquadricParams(size=a, eps=e, rotation=random_rotation(rng, 2),
                              translation=rng.normal(0, 3, 2))


def family_member(p: SuperquadricParams, rng: np.random.Generator) -> SuperquadricParams:
    """Another parameter set drawing exactly the same surface (random exact symmetry)."""
    a, rot = p.size.copy(), p.rotation.copy()
    if p.dim == 2:
        if rng.random() < 0.5:  # quarter turn with swapped axes
            a, rot = a[::-1].copy(), rot @ rot2d(np.pi / 2)
        if rng.random() < 0.5:
            rot = -rot
        return SuperquadricParams(size=a, eps=p.eps, rotation=rot, translation=p.translation)
    perm = [0, 1, 2]
    if p.eps[0] == p.eps[1]:
        perm = list(rng.permutation(3))
    elif rng.random() < 0.5:
        perm = [1, 0, 2]
    rot, a = rot[:, perm], a[perm]
    signs = rng.choice([-1.0, 1.0], 3)
    rot = rot * signs
    if np.linalg.det(rot) < 0:
        rot[:, 2] = -rot[:, 2]
    return SuperquadricParams(size=a, eps=p.eps, rotation=rot, translation=p.translation)


def assert_params_close(p: SuperquadricParams, q: SuperquadricParams, tol: float = 1e-9):
    np.testing.assert_allclose(p.size, q.size, rtol=tol, atol=0)
    np.testing.assert_allclose(p.eps, q.eps, rtol=tol, atol=0)
    np.testing.assert_allclose(p.rotation, q.rotation, atol=1e-7)
    np.testing.assert_allclose(p.translation, q.translation, atol=1e-12)


# ---------------------------------------------------------------------------- idempotence
@SETTINGS
@given(params_3d())
def test_canonical_idempotent_3d(p):
    c = canonical(p)
    assert_params_close(canonical(c), c)
    assert np.isclose(np.linalg.det(c.rotation), 1.0)


@SETTINGS
@given(params_2d())
def test_canonical_idempotent_2d(p):
    c = canonical(p)
    assert_params_close(canonical(c), c)


# ---------------------------------------------------------------------------- one per family
@SETTINGS
@given(params_3d(), st.integers(0, 2**31 - 1))
def test_family_members_share_the_canonical_form_3d(p, seed):
    q = family_member(p, np.random.default_rng(seed))
    assert_params_close(canonical(q), canonical(p), tol=1e-6)


@SETTINGS
@given(params_2d(), st.integers(0, 2**31 - 1))
def test_family_members_share_the_canonical_form_2d(p, seed):
    q = family_member(p, np.random.default_rng(seed))
    assert_params_close(canonical(q), canonical(p), tol=1e-6)


# ---------------------------------------------------------------------------- same surface
@settings(max_examples=6, deadline=None, derandomize=True, database=None)
@given(params_3d())
def test_canonical_draws_the_same_surface_3d(p):
    c = canonical(p)
    assert surface_distance(p, c, n=1500) < 2e-3 * p.size.max()


@settings(max_examples=6, deadline=None, derandomize=True, database=None)
@given(params_2d())
def test_canonical_draws_the_same_surface_2d(p):
    c = canonical(p)
    assert surface_distance(p, c, n=1500) < 2e-3 * p.size.max()


def test_surface_check_can_fail():
    """The same-surface check above detects a wrong rule (an x-y swap without the turn)."""
    p = SuperquadricParams(size=[1.0, 0.5, 0.3], eps=[0.5, 1.2])
    wrong = p.replace(size=[0.5, 1.0, 0.3])
    assert surface_distance(p, wrong, n=1500) > 0.05


# ---------------------------------------------------------------------------- the rules
def test_rules_3d():
    rng = np.random.default_rng(1)
    r = random_rotation(rng, 3)
    c = canonical(SuperquadricParams(size=[0.4, 0.9, 0.6], eps=[0.3, 1.4], rotation=r))
    assert c.size.tolist() == [0.9, 0.4, 0.6]  # a1 >= a2, z kept (e1 != e2)
    c = canonical(SuperquadricParams(size=[0.4, 0.9, 0.6], eps=[0.7, 0.7], rotation=r))
    assert c.size.tolist() == [0.9, 0.6, 0.4]  # e1 == e2: fully sorted
    score = np.sum(_SCORE * c.rotation)
    for signs in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1]):  # the sign rule picked the best
        assert np.sum(_SCORE * (c.rotation * signs)) < score
    s = canonical(SuperquadricParams(size=[0.5, 0.5, 0.5], eps=[1, 1], rotation=r))
    np.testing.assert_allclose(s.rotation, np.eye(3))


def test_rules_2d():
    c = canonical(SuperquadricParams(size=[0.4, 0.9], eps=[0.5], rotation=rot2d(2.9)))
    assert c.size.tolist() == [0.9, 0.4]
    phi = np.arctan2(c.rotation[1, 0], c.rotation[0, 0])
    assert -np.pi / 2 < phi <= np.pi / 2
    sq = canonical(SuperquadricParams(size=[0.7, 0.7], eps=[0.3], rotation=rot2d(1.3)))
    phi = np.arctan2(sq.rotation[1, 0], sq.rotation[0, 0])
    assert -np.pi / 4 < phi <= np.pi / 4
    circ = canonical(SuperquadricParams(size=[0.7, 0.7], eps=[1.0], rotation=rot2d(1.3)))
    np.testing.assert_allclose(circ.rotation, np.eye(2))


def test_bad_input():
    with pytest.raises(InvalidParameterError, match="params"):
        canonical("not params")
    with pytest.raises(InvalidParameterError, match="candidates"):
        select_min_volume([], [])
    p = SuperquadricParams(size=[1, 1, 1], eps=[1, 1])
    with pytest.raises(InvalidParameterError, match="rel_tol"):
        select_min_volume([p], [1.0], rel_tol=-1)


# ---------------------------------------------------------------------------- pi/4 and volume
@pytest.mark.parametrize("e", [0.1, 0.3, 0.6, 1.5, 1.9])
def test_pi4_alternative_is_close_but_not_exact(e):
    p = SuperquadricParams(size=[1.0, 1.0], eps=[e], rotation=rot2d(0.3))
    q = pi4_alternative(p)
    assert q is not None
    gap = surface_distance(p, q, n=2000)
    assert gap < 0.02  # within 2 % of the size everywhere in [0.1, 1.9] ...
    assert volume(q) == pytest.approx(volume(p), rel=1e-9)  # area-matched
    assert pi4_alternative(p.replace(size=[1.0, 0.6])) is None


def test_pi4_alternative_3d_method_example():
    p = SuperquadricParams(size=[1.0, 1.0, 0.5], eps=[0.5, 0.1])
    q = pi4_alternative(p)
    assert q is not None
    np.testing.assert_allclose(q.size[:2], 2 ** 0.45, rtol=0.03)  # ~sqrt(2): the diamond
    assert q.eps[1] == pytest.approx(1.9)
    assert surface_distance(p, q, n=2000) < 0.02


def test_select_min_volume():
    small = SuperquadricParams(size=[1.0, 0.5, 0.5], eps=[1, 1])
    big = SuperquadricParams(size=[1.0, 0.6, 0.5], eps=[1, 1])
    assert select_min_volume([big, small], [1.0, 1.0 + CANON.eof_rel / 2]) == 1
    assert select_min_volume([big, small], [1.0, 1.5]) == 0  # not equally good
    assert select_min_volume([small, small], [2.0, 1.0]) == 1  # volume tie: lower eof


# ---------------------------------------------------------------------------- via a fit
def test_fit_result_canonical():
    pts, truth = generate_with_truth(size=(0.5, 1.0, 0.7), eps=(0.4, 1.3), n=1500, seed=3)
    res = fit(pts, seed=0)
    c = res.canonical()
    assert c.size[0] >= c.size[1]
    assert c.eps.tolist() == res.params.eps.tolist()  # exponents never change
    assert surface_distance(res.params, c, n=1500) < 1e-3
    pts_c = sample_surface(c, 500, seed=1)
    assert np.allclose(res.inside_outside(pts_c), 1.0, atol=0.02)


# ---------------------------------------------------------------------------- extended models
@settings(max_examples=10, deadline=None, derandomize=True, database=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([1, 3, 4, 5, 8]), st.sampled_from([2, 3]))
def test_extended_canonical_same_surface_and_idempotent(seed, p_omega, dim):
    ext = pytest.importorskip("shapelib.extended")
    rng = np.random.default_rng(seed)
    size = np.exp(rng.uniform(np.log(0.3), 0.0, dim))
    ctrl = rng.uniform(0.2, 1.8, p_omega)
    if dim == 3:
        p = ext.ExtendedParams(size=size, controls_eta=rng.uniform(0.2, 1.8, 3),
                               controls_omega=ctrl, rotation=random_rotation(rng, 3),
                               translation=rng.normal(0, 2, 3))
    else:
        p = ext.ExtendedParams(size=size, controls=ctrl, rotation=random_rotation(rng, 2),
                               translation=rng.normal(0, 2, 2))
    c = canonical(p)
    x = p.sample_surface(300, seed=1)
    np.testing.assert_allclose(c.inside_outside(x), 1.0, atol=1e-9)  # exactly the same surface
    cc = canonical(c)
    np.testing.assert_allclose(cc.rotation, c.rotation, atol=1e-12)
    np.testing.assert_allclose(cc.size, c.size)
    if p_omega % 4 == 0 or p_omega == 1:
        assert c.size[0] >= c.size[1]  # the swap is representable: axis order enforced
