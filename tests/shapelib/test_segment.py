"""Tests of segmentation and recovery (:func:`shapelib.segment_fit`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.extended import ExtendedParams
from shapelib.metrics import surface_distance
from shapelib.segment import UnionSurface, find_split, hull_depth, segment_fit

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def _sphere(r: float, c) -> ExtendedParams:
    return ExtendedParams(size=[r, r, r], controls_eta=[1.0], controls_omega=[1.0],
                          translation=c)


@pytest.fixture(scope="module")
def snowman():
    truth = UnionSurface([_sphere(1.0, [0, 0, 0]), _sphere(0.7, [0, 0, 1.5])])
    rng = np.random.default_rng(0)
    pts = truth.sample_surface(1200, seed=1) + rng.normal(0, 0.005, (1200, 3))
    return pts, truth


def test_union_surface_samples_only_the_outer_boundary(snowman):
    _, truth = snowman
    s = truth.sample_surface(2000, seed=3)
    assert np.all(truth.inside_outside(s) > 1 - 1e-6)
    # nothing from the part of the big sphere inside the small one
    assert not np.any(np.linalg.norm(s - [0, 0, 1.5], axis=1) < 0.69)


def test_split_plane_finds_the_neck(snowman):
    pts, _ = snowman
    res = shapelib.fit(pts, model="superquadric")
    plane = find_split(pts, res.radial_distance(pts), min_points=100)
    assert plane is not None
    assert abs(plane.normal[2]) > 0.9  # perpendicular to the snowman's axis
    # the neck of two spheres (r=1 at 0, r=0.7 at 1.5) is at z = 0.827
    assert abs(plane.point[2] - 0.83) < 0.25


def test_segmentation_beats_single_fit_on_snowman(snowman):
    pts, truth = snowman
    seg = segment_fit(pts, max_depth=1, control_points=(1, 3), min_points=100)
    single = seg.root.fit
    assert len(seg.parts) == 2
    d_seg = surface_distance(seg, truth, n=2000)
    d_single = surface_distance(single, truth, n=2000)
    assert d_seg < 0.5 * d_single
    assert seg.rms_radial < 0.5 * seg.single_rms_radial
    assert sorted(np.bincount(seg.labels).tolist()) == sorted(len(p.indices) for p in
                                                              seg.root.leaves)
    s = seg.sample_surface(300, seed=0)
    assert s.shape == (300, 3)
    assert seg.mesh(16).vertices.shape[1] == 3
    json.dumps(seg.to_dict())


def test_hull_depth_zero_on_convex_cloud():
    pts = _sphere(1.0, [0, 0, 0]).sample_surface(500, seed=0)
    assert hull_depth(pts).max() < 0.05


def test_convex_shape_is_not_split():
    pts = _sphere(1.0, [0, 0, 0]).sample_surface(600, seed=2)
    seg = segment_fit(pts, model="superquadric", min_points=100)
    assert len(seg.parts) == 1


@pytest.mark.parametrize("bad, match", [({"max_depth": -1}, "max_depth"),
                                        ({"min_points": 2}, "min_points"),
                                        ({"min_gain": 1.5}, "min_gain"),
                                        ({"model": "cube"}, "model")])
def test_argument_checks(snowman, bad, match):
    with pytest.raises(InvalidParameterError, match=match):
        segment_fit(snowman[0], **bad)


@pytest.mark.shared_data
@pytest.mark.slow
def test_footbones_segmented_beats_single():
    path = DATA / "scans" / "footbones.ply"
    if not path.exists():
        pytest.skip(f"shared data not found at {path}")
    pts = shapelib.load_points(path, n_samples=1500, seed=0)
    seg = segment_fit(pts, max_depth=2, control_points=(1, 3), min_points=150, min_gain=0.1)
    assert len(seg.parts) >= 2
    assert seg.rms_radial < 0.8 * seg.single_rms_radial
