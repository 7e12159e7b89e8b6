"""The two-sided surface distance (shapelib.fit_criterion) and the choices made on it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shapelib
from shapelib.defaults import TOL
from shapelib.fit_criterion import SurfaceDistance, surface_sample
from shapelib.fit_select import choose
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation

_sizes = st.tuples(*[st.floats(0.2, 1.5)] * 3)
_eps = st.tuples(st.floats(0.1, 1.9), st.floats(0.1, 1.9))


@pytest.fixture
def criterion():
    """Set ``TOL.choose_criterion`` for one test (the shared instance), restored after."""
    old = TOL.choose_criterion

    def use(mode: str) -> None:
        object.__setattr__(TOL, "choose_criterion", mode)

    yield use
    object.__setattr__(TOL, "choose_criterion", old)


def _model(size, eps, seed: int) -> SuperquadricParams:
    rng = np.random.default_rng(seed)
    return SuperquadricParams(size=np.asarray(size), eps=np.asarray(eps),
                              rotation=random_rotation(rng, 3), translation=rng.normal(0, 1, 3))


def test_sample_of_a_sphere_has_its_area_and_lies_on_it() -> None:
    r = 0.7
    s, w = surface_sample(SuperquadricParams(size=[r, r, r], eps=[1.0, 1.0],
                                             translation=[1.0, -2.0, 0.5]), 16)
    assert len(s) == 8 * 2 * 16 ** 2
    assert abs(w.sum() / (4 * np.pi * r * r) - 1) < 0.01  # flat triangles: slightly less
    rad = np.linalg.norm(s - [1.0, -2.0, 0.5], axis=1)
    assert np.all(rad <= r) and np.all(rad > 0.98 * r)  # centroids of inscribed triangles


@settings(max_examples=25, deadline=None)
@given(_sizes, _eps, st.integers(0, 10_000))
def test_sample_moves_with_the_model(size, eps, seed) -> None:
    """The sample is pose-covariant: turning and shifting the model turns and shifts it."""
    p = _model(size, eps, seed)
    s0, w0 = surface_sample(SuperquadricParams(size=p.size, eps=p.eps))
    s1, w1 = surface_sample(p)
    np.testing.assert_allclose(s1, s0 @ p.rotation.T + p.translation, atol=1e-12)
    np.testing.assert_array_equal(w0, w1)


@settings(max_examples=20, deadline=None)
@given(_sizes, _eps, st.integers(0, 10_000))
def test_distance_is_rigid_invariant_and_small_on_own_samples(size, eps, seed) -> None:
    p = _model(size, eps, seed)
    x = shapelib.generate_with_truth(size=p.size, eps=p.eps, n=1500, pose="identity",
                                     seed=seed)[0]
    world = x @ p.rotation.T + p.translation
    a0, b0 = SurfaceDistance(x).terms(SuperquadricParams(size=p.size, eps=p.eps))
    a1, b1 = SurfaceDistance(world).terms(p)
    assert a1 == pytest.approx(a0, rel=1e-6, abs=1e-12)
    assert b1 == pytest.approx(b0, rel=1e-6, abs=1e-12)
    # noiseless samples: the data side is the foot-point iteration's error, the model side
    # the sampling's spacing; both far below the size of the shape
    assert a1 < 1e-3 * float(np.max(p.size)) ** 2
    assert b1 < 0.01 * float(np.max(p.size)) ** 2


@settings(max_examples=20, deadline=None)
@given(_sizes, _eps, st.integers(0, 10_000), st.floats(1.3, 2.0))
def test_a_surface_hanging_in_empty_space_loses(size, eps, seed, stretch) -> None:
    """A model stretched past the data keeps the data near its surface but not the other way
    round: its model-to-data term, hence the distance, grows; ``choose`` on the distance
    keeps the truth."""
    old = TOL.choose_criterion
    object.__setattr__(TOL, "choose_criterion", "surface")  # hypothesis: no function fixture
    try:
        _hanging(size, eps, seed, stretch)
    finally:
        object.__setattr__(TOL, "choose_criterion", old)


def _hanging(size, eps, seed, stretch) -> None:
    p = _model(size, eps, seed)
    x = shapelib.generate_with_truth(size=p.size, eps=p.eps, n=1500, pose="identity",
                                     seed=seed)[0] @ p.rotation.T + p.translation
    long = SuperquadricParams(size=p.size * [1.0, 1.0, stretch], eps=p.eps,
                              rotation=p.rotation, translation=p.translation)
    crit = SurfaceDistance(x)
    assert crit.terms(long)[1] > crit.terms(p)[1]
    assert crit(long) > crit(p)
    assert choose([long, p], x, "eof3") == 1
    assert choose([p, long], x, "eof3") == 0


def test_choose_uses_the_whole_cloud_for_the_distance(criterion) -> None:
    """``data`` (the whole cloud) decides, not the subsample the candidates converged on."""
    criterion("surface")
    rng = np.random.default_rng(3)
    p = _model((1.0, 0.6, 0.4), (0.5, 1.2), 3)
    x = shapelib.generate_with_truth(size=p.size, eps=p.eps, n=2000, pose="identity",
                                     seed=3)[0] @ p.rotation.T + p.translation
    sub = x[rng.choice(len(x), 60, replace=False)]
    other = SuperquadricParams(size=p.size * 1.02, eps=p.eps, rotation=p.rotation,
                               translation=p.translation)
    crit_all, crit_sub = SurfaceDistance(x), SurfaceDistance(sub)
    want = int(np.argmin([crit_all(p), crit_all(other)]))
    assert choose([p, other], sub, "eof3", data=x) == want
    assert choose([p, other], sub, "eof3") == int(np.argmin([crit_sub(p), crit_sub(other)]))


def test_ties_are_settled_by_the_distance(criterion) -> None:
    """Under ``"ties"`` the EOF test still decides a significant difference (the stretched
    model loses on the EOF too) and the distance only orders tied candidates: two copies of
    one model tie exactly, and the first wins whatever the incumbent."""
    criterion("ties")
    p = _model((1.0, 0.6, 0.4), (0.5, 1.2), 4)
    x = shapelib.generate_with_truth(size=p.size, eps=p.eps, n=1500, pose="identity",
                                     seed=4)[0] @ p.rotation.T + p.translation
    long = SuperquadricParams(size=p.size * [1.0, 1.0, 1.5], eps=p.eps, rotation=p.rotation,
                              translation=p.translation)
    assert choose([long, p], x, "eof3", incumbent=0) == 1
    assert choose([p, p], x, "eof3", incumbent=1) == 0
    criterion("eof")
    assert choose([p, p], x, "eof3", incumbent=1) == 1  # the former rule keeps the incumbent


@pytest.mark.parametrize("mode", ["ties", "surface"])
@pytest.mark.parametrize("seed", [0, 1])
def test_robust_or_plain_replays_bit_for_bit(criterion, mode, seed) -> None:
    """With strays the 'auto' fit compares its robust and unweighted fits; the one kept is in
    ``config["robust"]`` and replaying the config gives the same model bit for bit."""
    criterion(mode)
    pts = shapelib.generate_with_truth(size=(1.0, 0.7, 0.5), eps=(0.6, 1.2), n=1500,
                                       noise=0.01, outliers=0.2, seed=seed)[0]
    res = shapelib.fit(pts, seed=seed)
    assert "robust and unweighted fits compared" in res.message
    kept = "robust" if res.config["robust"] else "unweighted"
    assert f"the {kept} one kept" in res.message
    again = shapelib.fit(pts, **res.config)
    np.testing.assert_array_equal(again.params.size, res.params.size)
    np.testing.assert_array_equal(again.params.eps, res.params.eps)
    np.testing.assert_array_equal(again.params.rotation, res.params.rotation)
    np.testing.assert_array_equal(again.params.translation, res.params.translation)


def test_default_fit_does_not_compare_paths() -> None:
    """The default (``"eof"``) keeps the density test's path: no second fit."""
    assert TOL.choose_criterion == "eof"
    pts = shapelib.generate_with_truth(size=(1.0, 0.7, 0.5), eps=(0.6, 1.2), n=1500,
                                       noise=0.01, outliers=0.2, seed=0)[0]
    res = shapelib.fit(pts, seed=0)
    assert res.config["robust"] is True
    assert "compared" not in res.message


def test_an_unknown_choose_criterion_is_refused() -> None:
    from shapelib.defaults import Tolerances

    with pytest.raises(ValueError, match="choose_criterion"):
        Tolerances(choose_criterion="nearest")
    assert Tolerances(choose_criterion="ties").choose_criterion == "ties"
