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
    pi4_gap,
    relative_noise,
    select_min_volume,
)
from shapelib.errors import InvalidParameterError
from shapelib.params import SuperquadricParams
from shapelib.rotation import angle2d, random_rotation, rot2d
from shapelib.superquadric import radial_distance, sample_surface, volume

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
    from shapelib import extended as ext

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


# ---------------------------------------------------------------------------- under noise
NOISES = st.sampled_from([None, 0.0, 1e-3, 0.01, 0.05])


def near_equal(p: SuperquadricParams, rng: np.random.Generator, rel: float
               ) -> SuperquadricParams:
    """``p`` with every size and exponent moved by up to ``rel`` (relative / absolute)."""
    return p.replace(size=p.size * (1 + rng.uniform(-rel, rel, p.dim)),
                     eps=np.clip(p.eps + rng.uniform(-rel, rel, len(p.eps)), 0.1, 1.9))


@SETTINGS
@given(params_3d(), NOISES, st.integers(0, 2**31 - 1))
def test_canonical_idempotent_under_noise_3d(p, noise, seed):
    p = near_equal(p, np.random.default_rng(seed), 0.004)
    c = canonical(p, noise=noise)
    assert_params_close(canonical(c, noise=noise), c)
    assert np.isclose(np.linalg.det(c.rotation), 1.0)


@SETTINGS
@given(params_2d(), NOISES, st.integers(0, 2**31 - 1))
def test_canonical_idempotent_under_noise_2d(p, noise, seed):
    p = near_equal(p, np.random.default_rng(seed), 0.004)
    c = canonical(p, noise=noise)
    assert_params_close(canonical(c, noise=noise), c)


@SETTINGS
@given(params_3d(), NOISES, st.integers(0, 2**31 - 1))
def test_family_members_share_the_canonical_form_under_noise_3d(p, noise, seed):
    rng = np.random.default_rng(seed)
    p = near_equal(p, rng, 0.004)
    q = family_member(p, rng)
    assert_params_close(canonical(q, noise=noise), canonical(p, noise=noise), tol=1e-6)


@SETTINGS
@given(params_2d(), NOISES, st.integers(0, 2**31 - 1))
def test_family_members_share_the_canonical_form_under_noise_2d(p, noise, seed):
    rng = np.random.default_rng(seed)
    p = near_equal(p, rng, 0.004)
    q = family_member(p, rng)
    assert_params_close(canonical(q, noise=noise), canonical(p, noise=noise), tol=1e-6)


@settings(max_examples=8, deadline=None, derandomize=True, database=None)
@given(st.one_of(params_3d(), params_2d()), st.sampled_from([0.003, 0.01, 0.03]))
def test_canonical_under_noise_stays_within_the_noise(p, noise):
    """Rules 1-4 never change the surface; S5 changes it by less than the noise."""
    c = canonical(p, noise=noise)
    assert surface_distance(p, c, n=1500) < 2e-3 * p.size.max() + 2 * noise * p.size.max()


def _sweep_jumps(outs: list[SuperquadricParams]) -> np.ndarray:
    """Largest change of sizes (relative) and of the rotation (Frobenius) between neighbours."""
    return np.array([max(float(np.max(np.abs(b.size - a.size) / a.size)),
                         float(np.linalg.norm(b.rotation - a.rotation)))
                     for a, b in zip(outs, outs[1:], strict=False)])


@pytest.mark.parametrize("phi", [0.3, 1.2, -0.7, 2.8])
def test_sweep_of_2d_sizes_through_equality_is_continuous(phi):
    step = 1e-4
    ts = np.arange(-40, 41) * step
    outs = [canonical(SuperquadricParams(size=[1.0, 1.0 + t], eps=[0.3], rotation=rot2d(phi)),
                      noise=0.01) for t in ts]
    assert _sweep_jumps(outs).max() < 3 * step
    assert {tuple(np.sort(c.size)) for c in outs[:1]} == {(1.0 - 0.004, 1.0)}


def test_sweep_of_2d_sizes_without_noise_jumps():
    """The continuity check above can fail: at the 1e-6 floor the axis order flips."""
    ts = np.arange(-40, 41) * 1e-4
    outs = [canonical(SuperquadricParams(size=[1.0, 1.0 + t], eps=[0.3], rotation=rot2d(0.3)))
            for t in ts]
    assert _sweep_jumps(outs).max() > 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("eps", [(0.4, 0.2), (0.7, 0.7), (1.0, 1.0)])
def test_sweep_of_3d_sizes_through_equality_is_continuous(seed, eps):
    rot = random_rotation(np.random.default_rng(seed), 3)
    step = 1e-4
    outs = [canonical(SuperquadricParams(size=[0.8, 0.8 * (1.0 + t), 0.4], eps=eps,
                                         rotation=rot), noise=0.01)
            for t in np.arange(-40, 41) * step]
    assert _sweep_jumps(outs).max() < 3 * step


def _quarter_turns_2d(c: SuperquadricParams) -> list[tuple[np.ndarray, float]]:
    """The exact re-expressions (sizes, angle) of a 2D model: quarter turns with a swap."""
    phi = angle2d(c.rotation)
    return [(c.size if k % 2 == 0 else c.size[::-1], phi + k * np.pi / 2) for k in range(4)]


def _distance_mod_symmetry_2d(a: SuperquadricParams, b: SuperquadricParams) -> float:
    phi_a = angle2d(a.rotation)
    return min(max(float(np.max(np.abs(sz - a.size) / a.size)),
                   abs(float(np.angle(np.exp(1j * (ph - phi_a))))))
               for sz, ph in _quarter_turns_2d(b))


@pytest.mark.parametrize("size, e", [((1.0, 1.0), 0.2), ((1.0, 0.997), 0.4),
                                     ((1.0, 1.0), 1.8), ((1.0, 0.6), 0.5)])
def test_sweep_of_2d_angle_through_pi4_is_continuous(size, e):
    """Through pi/4 the angle may only jump by an exact quarter turn (sizes swapped); the
    pi/4 pair (e = 1.8) stays on the square-ish member all along."""
    step = 1e-3
    noise = 0.015  # above the pair's gap at e = 1.8 (1.0 %)
    outs = [canonical(SuperquadricParams(size=size, eps=[e], rotation=rot2d(phi)), noise=noise)
            for phi in np.pi / 4 + np.arange(-60, 61) * step]
    gaps = [_distance_mod_symmetry_2d(a, b) for a, b in zip(outs, outs[1:], strict=False)]
    assert max(gaps) < 3 * step
    assert all(o.eps[0] == pytest.approx(min(e, 2 - e)) for o in outs)
    if size[0] == size[1] or size == (1.0, 0.997):  # one class: angles in (-pi/4, pi/4]
        assert all(-np.pi / 4 < angle2d(o.rotation) <= np.pi / 4 + 1e-12 for o in outs)


@pytest.mark.parametrize("e", [0.1, 0.3, 0.6, 0.9])
@pytest.mark.parametrize("dim", [2, 3])
def test_pi4_pair_has_one_representative_under_noise(e, dim):
    rng = np.random.default_rng(5)
    size = [0.9, 0.9, 0.5][:dim]
    eps = [0.6, e][-dim + 1:] if dim == 3 else [e]
    sq = SuperquadricParams(size=size, eps=eps, rotation=random_rotation(rng, dim),
                            translation=rng.normal(0, 1, dim))
    dia = pi4_alternative(sq)
    assert dia is not None and dia.eps[-1] > 1
    noise = 1.01 * pi4_gap(e)
    assert_params_close(canonical(dia, noise=noise), canonical(sq, noise=noise), tol=1e-9)
    assert canonical(dia, noise=noise).eps[-1] == pytest.approx(e)
    # below the pair's gap (and without noise) the diamond is a different surface: kept
    assert canonical(dia, noise=0.9 * pi4_gap(e)).eps[-1] == pytest.approx(2 - e)
    assert canonical(dia).eps[-1] == pytest.approx(2 - e)


def test_pi4_gap():
    assert pi4_gap(1.0) < 1e-12
    assert pi4_gap(0.3) == pytest.approx(pi4_gap(1.7))
    assert 0.006 < pi4_gap(0.1) < 0.007
    assert max(pi4_gap(e) for e in np.linspace(0.1, 1.9, 37)) < 0.0115


def test_near_equal_sizes_one_representative_under_noise():
    """Two fits of one shape whose near-equal sizes (0.1 % apart) came out in either order
    get one rotation under noise (and two, a quarter turn apart, at the 1e-6 floor)."""
    rng = np.random.default_rng(3)
    r = random_rotation(rng, 3)
    p = SuperquadricParams(size=[0.8, 0.8008, 0.4], eps=[0.4, 0.2], rotation=r)
    q = p.replace(size=[0.8008, 0.8, 0.4])
    a, b = canonical(p, noise=0.01), canonical(q, noise=0.01)
    np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
    np.testing.assert_allclose(a.size, b.size[[1, 0, 2]], rtol=1e-12)
    assert np.linalg.norm(canonical(p).rotation - canonical(q).rotation) > 1  # at the floor


def test_noise_bad_input():
    p = SuperquadricParams(size=[1, 1], eps=[1])
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(InvalidParameterError, match="noise"):
            canonical(p, noise=bad)
        with pytest.raises(InvalidParameterError, match="noise"):
            select_min_volume([p], [1.0], noise=bad)


# ---------------------------------------------------------------------------- noisy squares
@pytest.fixture(scope="module")
def noisy_square_fits():
    """20 poses x 5 seeds of a square outline (e = 0.1) at 1 % noise: (truth, fits)."""
    out = []
    for pose in range(20):
        pts, truth = generate_with_truth("superellipse", size=(1.0, 1.0), eps=(0.1,), n=1000,
                                         noise=0.01, seed=pose)
        out.append((pts, truth, [fit(pts, model="superellipse", seed=s) for s in range(5)]))
    return out


def test_noisy_squares_canonical_is_the_square(noisy_square_fits):
    worst = 0.0
    for _, truth, fits in noisy_square_fits:
        ref = angle2d(canonical(truth, noise=0.01).rotation)
        for res in fits:
            c = res.canonical()
            assert c.eps[0] < 0.5, (res.params, c)
            np.testing.assert_allclose(c.size, 1.0, rtol=0.01)
            d = np.degrees(angle2d(c.rotation) - ref)
            worst = max(worst, abs((d + 45.0) % 90.0 - 45.0))  # mod the square's quarter turn
            assert -np.pi / 4 < angle2d(c.rotation) <= np.pi / 4 + 1e-12
    assert worst < 1.0


def test_select_min_volume_picks_the_square_over_the_diamond(noisy_square_fits):
    """Given the noisy square's square fit and its best-fitting diamond, the square wins in
    either order, by EOF and, when both count as equally good, by the volume rule."""
    from scipy.optimize import least_squares

    from shapelib.eof import eof_value

    pts, truth, fits = noisy_square_fits[8]
    square = min((r.params for r in fits if r.params.eps[0] < 1),
                 key=lambda p: eof_value(p, pts, "eof2"))

    def unpack(v: np.ndarray) -> SuperquadricParams:
        return SuperquadricParams(size=np.exp(v[:2]), eps=[v[2]], rotation=rot2d(v[3]),
                                  translation=v[4:6])

    d0 = pi4_alternative(square)
    v0 = np.r_[np.log(d0.size), min(d0.eps[0], 1.899), angle2d(d0.rotation), d0.translation]
    lo = [-np.inf, -np.inf, 0.1, -np.inf, -np.inf, -np.inf]
    hi = [np.inf, np.inf, 1.9, np.inf, np.inf, np.inf]
    diamond = unpack(least_squares(lambda v: radial_distance(unpack(v), pts), v0,
                                   bounds=(lo, hi)).x)
    assert diamond.eps[0] > 1.5
    assert surface_distance(diamond, square, n=2000) < 0.02
    eofs = [eof_value(square, pts, "eof2"), eof_value(diamond, pts, "eof2")]
    noise = relative_noise(square, pts)
    for order in ([0, 1], [1, 0]):
        cands = [[square, diamond][i] for i in order]
        e = [eofs[i] for i in order]
        for kw in ({}, {"noise": noise}, {"rel_tol": 10.0}, {"rel_tol": 10.0, "noise": noise}):
            assert order[select_min_volume(cands, e, **kw)] == 0, kw
    # the volume rule alone: equal EOFs
    for order in ([0, 1], [1, 0]):
        cands = [[square, diamond][i] for i in order]
        assert order[select_min_volume(cands, [1.0, 1.0], noise=noise)] == 0
        assert order[select_min_volume(cands, [1.0, 1.0])] == 0


def test_select_min_volume_volume_tolerance():
    """Volumes within the noise are equal (then the smaller box wins); beyond, the smaller
    volume wins whatever the box."""
    boxy = SuperquadricParams(size=[1.0, 1.0], eps=[0.1])
    dia = SuperquadricParams(size=[1.35, 1.35], eps=[1.9])
    assert volume(boxy) * 0.95 < volume(dia) < volume(boxy) * 0.97  # 3.9 % smaller
    assert select_min_volume([boxy, dia], [1.0, 1.0]) == 1
    assert select_min_volume([boxy, dia], [1.0, 1.0], noise=0.025) == 0  # 5 % volume tolerance
    assert select_min_volume([dia, boxy], [1.0, 1.0], noise=0.025) == 1
