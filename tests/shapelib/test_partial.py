"""Partial views and open surfaces: the rim (shapelib.rim) and the unseen extent it bounds."""

from __future__ import annotations

import numpy as np
import pytest

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.metrics import surface_distance
from shapelib.orthogonal import orthogonal_polish
from shapelib.params import SuperquadricParams
from shapelib.rim import find_rim
from shapelib.superquadric import sample_surface

BOX = SuperquadricParams(size=[0.5, 0.6, 0.8], eps=[0.1, 0.1], rotation=np.eye(3),
                         translation=[0.0, 0.0, 0.0])


def _half(params: SuperquadricParams, n: int, seed: int, noise: float = 0.01) -> np.ndarray:
    """``n`` noisy samples of the part of ``params`` above its centre's xy plane."""
    rng = np.random.default_rng(seed)
    pts = sample_surface(params, 3 * n, seed=seed)
    pts = pts[pts[:, 2] > params.translation[2]][:n]
    return pts + rng.normal(0.0, noise * float(params.size.max()), pts.shape)


def test_a_whole_sampled_surface_has_no_rim() -> None:
    for seed in range(3):
        pts, _ = shapelib.generate_with_truth(size=(0.5, 0.6, 0.8), eps=(0.1, 0.1), n=2000,
                                              noise=0.01, seed=seed)
        assert find_rim(pts) is None


def test_a_half_views_rim_is_centred_on_the_shape() -> None:
    pts = _half(BOX, 2000, seed=1)
    rim = find_rim(pts)
    assert rim is not None and rim.n_points >= 30
    assert abs(rim.normal[2]) > np.cos(np.radians(5.0))  # the cut plane's normal
    assert rim.normal[2] > 0  # towards the sampled side
    # the boundary samples lie inside the rim; moved out onto it, their centroid is the centre
    assert abs(rim.centroid[2]) < 0.01 * 0.8
    assert 0 < rim.offset_se < 0.01


def test_the_rim_prior_sets_the_unseen_extent_the_data_leave_open() -> None:
    # a half box cut across z: the top face and the walls' upper halves fix t_z + a_z only
    pts = _half(BOX, 2000, seed=2)
    wrong = BOX.replace(size=[0.5, 0.6, 1.0], translation=[0.0, 0.0, -0.2])  # same top face
    lo, hi = np.full(11, -1e6), np.full(11, 1e6)
    lo[3:5], hi[3:5] = 0.1, 1.9
    free, _ = orthogonal_polish(pts, wrong, lo, hi, iters=60)
    rim = find_rim(pts)
    assert rim is not None
    prior = (rim.normal, float(rim.normal @ rim.centroid), max(rim.offset_se, 1e-3))
    held, _ = orthogonal_polish(pts, wrong, lo, hi, iters=60, centre_prior=prior)
    assert surface_distance(free, BOX, n=2000) > 0.02 * 0.8  # the data alone leave it deep
    assert held.size[2] == pytest.approx(0.8, abs=0.02)
    assert surface_distance(held, BOX, n=2000) < 0.01 * 0.8


# bench_fit's half views that the fit before the rim prior missed (error 1.7-11% of the
# largest semi-axis): its shapes() sizes with the case's exponents, same seeds
HALF_VIEWS = [((0.2, 1.0), 1), ((0.2, 1.0), 4), ((0.2, 1.0), 19),
              ((0.1, 0.1), 0), ((0.1, 0.1), 8), ((0.1, 0.1), 10)]


@pytest.mark.parametrize(("eps", "index"), HALF_VIEWS)
def test_noisy_half_views_of_cylinders_and_near_cubes_are_recovered(eps, index) -> None:
    rng = np.random.default_rng(2026)  # bench_fit.shapes(): (size, exponents) in turn
    for _ in range(index + 1):
        size = rng.uniform(0.3, 1.0, 3)
        rng.uniform(0.2, 1.8, 2)
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=2000, seed=1000 + index,
                                              noise=0.01, partial=True)
    res = shapelib.fit(pts, seed=0)
    assert res.metrics["stages"]["rim_prior"], res.message
    assert "rim prior" in res.message
    assert surface_distance(res.params, truth, n=3000) < 0.01 * float(np.max(size))
    assert 0.35 < res.to_dict()["metrics"]["visible_fraction"] < 0.75


def test_whole_shapes_do_not_take_the_partial_view_finish() -> None:
    for seed in range(3):
        pts, _ = shapelib.generate_with_truth(size=(0.5, 0.7, 0.9), eps=(0.3, 0.8), n=2000,
                                              noise=0.01, seed=seed)
        auto, off = shapelib.fit(pts, seed=0), shapelib.fit(pts, seed=0, finish="eof")
        assert not auto.metrics["stages"]["orthogonal_finish"]
        for field in ("size", "eps", "rotation", "translation"):
            np.testing.assert_array_equal(getattr(auto.params, field),
                                          getattr(off.params, field))
        assert auto.to_dict()["metrics"]["visible_fraction"] > 0.95


def test_finish_is_checked() -> None:
    pts = shapelib.generate(n=500, seed=0)
    with pytest.raises(InvalidParameterError, match="finish"):
        shapelib.fit(pts, finish="yes")
    with pytest.raises(InvalidParameterError, match="finish='orthogonal' needs"):
        shapelib.fit(pts[:, :2], finish="orthogonal")
    with pytest.raises(InvalidParameterError, match="finish"):
        shapelib.fit(pts, model="extended", finish="orthogonal")


def _extent_beyond(params: SuperquadricParams, normal: np.ndarray) -> float:
    """How far the model reaches along ``-normal`` from its centre (its support function)."""
    pts = sample_surface(params, 20000, seed=0)
    return float(np.max((params.translation - pts) @ normal))


@pytest.mark.shared_data
def test_an_open_crown_scans_unseen_extent_is_bounded_by_its_rim(shared_data) -> None:
    path = shared_data / "scans" / "AMNH-M-67102_M1099.ply"
    pts, _ = shapelib.load_points_info(path, n_samples=4096, seed=0)  # as `ingest` does
    res = shapelib.fit(pts, seed=0, finish="orthogonal")
    assert res.success and res.metrics["stages"]["rim_prior"], res.message
    rim = find_rim(pts)
    assert rim is not None
    seen = float(np.max((pts - rim.centroid) @ rim.normal))  # the crown's height above its rim
    span = float(np.ptp(pts @ rim.normal))
    # the centre on the rim's plane, and the model no deeper below it than the crown is high
    assert abs(rim.offset(res.params.translation)) < 0.05 * span
    assert _extent_beyond(res.params, rim.normal) + rim.offset(res.params.translation) \
        < 1.1 * seen
    assert 0.4 < res.to_dict()["metrics"]["visible_fraction"] < 0.9
    # the default fit leaves it open (a whole real shape looks alike) but reports how little
    # of its model the data see
    default = shapelib.fit(pts, seed=0)
    assert default.to_dict()["metrics"]["visible_fraction"] < 0.6


def test_the_rim_kernel_matches_the_numpy_reference() -> None:
    from scipy.spatial import cKDTree

    from shapelib import _kernels
    from shapelib.rim import _gaps_numpy

    if not _kernels.enabled():
        pytest.skip("compiled kernels are switched off")
    pts = _half(BOX, 800, seed=5)
    nb = np.ascontiguousarray(cKDTree(pts).query(pts, 33)[1][:, 1:], dtype=np.intp)
    gap, out = np.empty(len(pts)), np.empty((len(pts), 3))
    _kernels.rim_gaps(pts, nb, gap, out)
    ref_gap, ref_out = _gaps_numpy(pts, nb)
    np.testing.assert_allclose(gap, ref_gap, atol=1e-9)
    np.testing.assert_allclose(out, ref_out, atol=1e-9)
