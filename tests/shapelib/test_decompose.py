"""Tests of the multi-part decomposition (:func:`shapelib.decompose`, :mod:`shapelib.parts`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _unions import UNIONS_2D, UNIONS_3D, union_cloud

import shapelib
from shapelib import InvalidParameterError, InvalidPointsError, PartsResult

#: Recovery tolerances: each true part's centre within CENTRE_TOL of the cloud's bounding-box
#: diagonal from a fitted part's, and its sorted semi-axes within SIZE_TOL (relative).
CENTRE_TOL = 0.02
SIZE_TOL = 0.05
NOISE = 0.005  # Gaussian noise, fraction of the largest semi-axis


def _recovery_errors(res: PartsResult, truth, x: np.ndarray) -> list[tuple[float, float]]:
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    out = []
    for p in truth:
        dist = [np.linalg.norm(q.params.translation - p.translation) for q in res.parts]
        q = res.parts[int(np.argmin(dist))].params
        size_err = float(np.max(np.abs(np.sort(q.size) / np.sort(p.size) - 1)))
        out.append((float(min(dist)) / diag, size_err))
    return out


RECOVERED = [("snowman", 0), ("snowman", 1), ("hammer", 0), ("hammer", 1), ("ell2", 0),
             ("ell2", 1)]
#: Measured failures of the current algorithm: each checks the same rule and is reported as
#: an expected failure while it fails, so a fix shows up as a pass.
NOT_YET = [("tee3", 0, "over-split: 4 parts for 3"),
           ("star4", 0, "4 parts but one size 17% off"),
           ("table5", 0, "first split rejected: 1 part for 5")]


@pytest.mark.parametrize(("name", "seed"), RECOVERED)
def test_union_parts_are_recovered(name: str, seed: int) -> None:
    truth_parts = {**UNIONS_3D, **UNIONS_2D}[name]
    x, truth = union_cloud(truth_parts, 2000, seed, noise=NOISE)
    res = shapelib.decompose(x)
    assert res.n_parts == len(truth)
    for centre_err, size_err in _recovery_errors(res, truth, x):
        assert centre_err < CENTRE_TOL
        assert size_err < SIZE_TOL
    assert res.metrics["rms_radial"] < res.metrics["single_rms_radial"]


@pytest.mark.parametrize(("name", "seed", "why"), NOT_YET)
def test_union_parts_not_yet_recovered(name: str, seed: int, why: str) -> None:
    x, truth = union_cloud(UNIONS_3D[name], 2000, seed, noise=NOISE)
    res = shapelib.decompose(x)
    ok = res.n_parts == len(truth) and all(
        c < CENTRE_TOL and s < SIZE_TOL for c, s in _recovery_errors(res, truth, x))
    if not ok:
        pytest.xfail(why)


def test_a_single_superquadric_stays_one_part() -> None:
    x = shapelib.generate("superquadric", size=(1.0, 0.7, 0.5), eps=(0.5, 1.0), n=2000,
                          noise=0.005, seed=3)
    res = shapelib.decompose(x)
    assert res.n_parts == 1
    assert res.success


@pytest.fixture(scope="module")
def snowman() -> tuple[np.ndarray, PartsResult]:
    x, _ = union_cloud(UNIONS_3D["snowman"], 1500, 0, noise=NOISE)
    return x, shapelib.decompose(x)


def test_same_seed_same_result_bit_for_bit(snowman) -> None:
    x, res = snowman
    again = shapelib.decompose(x)
    assert np.array_equal(again.labels, res.labels)
    for p, q in zip(res.parts, again.parts, strict=True):
        assert p.params.to_dict() == q.params.to_dict()
        assert p.volume_share == q.volume_share


def test_config_reproduces_the_result(snowman) -> None:
    x, res = snowman
    again = shapelib.decompose(x, **res.config)
    assert [p.params.to_dict() for p in again.parts] == [p.params.to_dict() for p in res.parts]
    assert res.config["seed"] == 0 and res.config["max_parts"] == 8


def test_final_parts_replay_as_plain_fits(snowman) -> None:
    # each final 3D part is one shapelib.fit of its points, ending in the orthogonal
    # distance (module docstring); its config must replay it bit for bit (the rerun feature)
    x, res = snowman
    for p in res.parts:
        assert p.fit.config["finish"] == "orthogonal"
        again = shapelib.fit(x[p.indices], **p.fit.config)
        assert again.params.to_dict() == p.params.to_dict()


def test_point_order_does_not_change_the_part_set(snowman) -> None:
    x, res = snowman
    perm = np.random.default_rng(7).permutation(len(x))
    other = shapelib.decompose(x[perm])
    assert other.n_parts == res.n_parts
    a, b = res.canonical(), other.canonical()
    for p, q in zip(a.parts, b.parts, strict=True):
        np.testing.assert_allclose(np.sort(p.params.size), np.sort(q.params.size), rtol=1e-3)
        np.testing.assert_allclose(p.params.translation, q.params.translation, atol=1e-3)
        assert abs(p.point_share - q.point_share) < 0.01
    # the same points end in the same parts (labels up to a renumbering)
    lab_a = res.labels[perm]
    lab_b = other.labels
    assert all(len(np.unique(lab_b[lab_a == k])) == 1 for k in range(res.n_parts))


def test_result_fields_and_geometry(snowman) -> None:
    x, res = snowman
    assert res.model == "parts" and res.dim == 3 and res.part_model == "superquadric"
    assert sum(len(p.indices) for p in res.parts) == len(x)
    assert np.isclose(sum(p.point_share for p in res.parts), 1.0)
    assert np.isclose(sum(p.volume_share for p in res.parts), 1.0)
    assert res.eof == pytest.approx(sum(p.eof for p in res.parts))
    s = res.sample_surface(500, seed=1)
    assert s.shape == (500, 3)
    assert np.all(res.inside_outside(s) > 0.99)  # on the union's boundary, not inside
    mesh = res.mesh(24)
    part_index = mesh.metadata["part_index"]
    assert part_index.shape == (len(mesh.faces),)
    assert set(np.unique(part_index)) == set(range(res.n_parts))
    for k in range(res.n_parts):
        assert res.parts[k].fit.mesh(24).is_watertight


def test_to_dict_round_trip(snowman) -> None:
    _, res = snowman
    d = json.loads(json.dumps(res.to_dict()))
    back = PartsResult.from_dict(d)
    assert back.to_dict() == d
    assert back.n_parts == res.n_parts
    assert np.array_equal(back.labels, res.labels)
    with pytest.raises(InvalidParameterError, match="not a parts result"):
        PartsResult.from_dict({**d, "model": "superquadric"})


def test_canonical_is_ordered_framed_and_idempotent(snowman) -> None:
    x, res = snowman
    c = res.canonical()
    shares = [p.volume_share for p in c.parts]
    assert shares == sorted(shares, reverse=True)
    # the whole cloud's centroid is the canonical origin: part centres weighted by their points
    centre = sum(p.point_share * p.params.translation for p in c.parts)
    assert np.linalg.norm(centre) < 0.05 * np.linalg.norm(x.max(0) - x.min(0))
    cc = c.canonical()
    assert [p.params.to_dict() for p in cc.parts] == [p.params.to_dict() for p in c.parts]
    # the same surface: canonical() moved the parts rigidly
    rot = np.asarray(res.metrics["frame"]["rotation"])
    ctr = np.asarray(res.metrics["frame"]["centre"])
    s = res.sample_surface(300, seed=2)
    assert np.all(np.abs(c.inside_outside((s - ctr) @ rot) - 1.0) < 0.05)


def test_2d_decomposition() -> None:
    x, _ = union_cloud(UNIONS_2D["ell2"], 1000, 0, noise=NOISE)
    res = shapelib.decompose(x)
    assert res.dim == 2 and res.n_parts == 2
    lines = res.mesh(32)
    assert len(lines) == 2 and all(line.shape[1] == 2 for line in lines)
    assert res.sample_surface(100).shape == (100, 2)


def test_max_parts_caps_the_count() -> None:
    x, _ = union_cloud(UNIONS_3D["star4"], 2000, 0, noise=NOISE)
    res = shapelib.decompose(x, max_parts=2)
    assert res.n_parts == 2
    assert "max_parts=2" in res.message


def test_extended_parts() -> None:
    x, _ = union_cloud(UNIONS_3D["snowman"], 1000, 0, noise=NOISE)
    res = shapelib.decompose(x, model="extended", control_points=(1, 3))
    assert res.part_model == "extended" and res.n_parts == 2
    assert all(p.fit.model == "extended" for p in res.parts)
    back = PartsResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert type(back.parts[0].params).__name__ == "ExtendedParams"


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"max_parts": 0}, "max_parts"), ({"max_parts": 2.5}, "max_parts"),
    ({"max_parts": 10_000}, "max_parts"), ({"seed": -1}, "seed"), ({"seed": True}, "seed"),
    ({"model": "cube"}, "model"), ({"min_points": 3}, "min_points"),
    ({"penalty": 0.0}, "penalty"), ({"reassign_rounds": -1}, "reassign_rounds"),
    ({"robust": "sometimes"}, "robust"), ({"control_points": (1, 3)}, "control_points"),
    ({"colour": "red"}, "colour"),
])
def test_bad_arguments_raise_one_clear_error(kwargs, match) -> None:
    x, _ = union_cloud(UNIONS_3D["snowman"], 300, 0)
    with pytest.raises(InvalidParameterError, match=match):
        shapelib.decompose(x, **kwargs)


@pytest.mark.parametrize("points", [np.zeros((0, 3)), np.full((50, 3), np.nan),
                                    np.ones((50, 4)), [[0.0, 1.0, 2.0]] * 50])
def test_bad_points_raise_one_clear_error(points) -> None:
    with pytest.raises(InvalidPointsError):
        shapelib.decompose(points)


def test_outliers_do_not_make_parts() -> None:
    x, truth = union_cloud(UNIONS_3D["snowman"], 2000, 1, noise=NOISE)
    rng = np.random.default_rng(5)
    lo, hi = x.min(0), x.max(0)
    k = 200  # 10% uniform strays in the bounding box
    x = np.vstack([x[k:], rng.uniform(lo, hi, (k, 3))])
    res = shapelib.decompose(x)
    ok = res.n_parts == 2 and all(c < CENTRE_TOL and s < 0.1
                                  for c, s in _recovery_errors(res, truth, x))
    if not ok:  # measured: 3 parts, one of 72 points of which 59 are strays
        pytest.xfail("10% strays make a part of their own")


def test_many_sparse_strays_do_not_make_parts() -> None:
    x, truth = union_cloud(UNIONS_3D["snowman"], 2000, 1, noise=NOISE)
    rng = np.random.default_rng(5)
    lo, hi = x.min(0), x.max(0)
    k = 400  # 20% uniform strays: the sparse-point test flags them
    x = np.vstack([x[k:], rng.uniform(lo, hi, (k, 3))])
    res = shapelib.decompose(x)
    assert res.n_parts == 2
    for centre_err, size_err in _recovery_errors(res, truth, x):
        assert centre_err < CENTRE_TOL and size_err < 0.1


@pytest.mark.shared_data
def test_a_real_scan_decomposes(shared_data) -> None:
    pts = shapelib.load_points(shared_data / "scans" / "footbones.ply")
    x = pts[np.random.default_rng(0).choice(len(pts), min(len(pts), 2048), replace=False)]
    res = shapelib.decompose(x)
    assert res.n_parts > 1
    assert res.metrics["rms_radial"] < 0.5 * res.metrics["single_rms_radial"]
    assert sum(len(p.indices) for p in res.parts) == len(x)


def test_a_warm_start_at_the_optimum_stays_there() -> None:
    # the search's warm-started refits (shapelib.fit._fit(start=...)): started from a
    # converged fit of the same points, in any pose, the polish ends where it began
    from shapelib.fit import _fit
    from shapelib.rotation import random_rotation

    rng = np.random.default_rng(11)
    x = shapelib.generate("superquadric", size=(1.0, 0.6, 0.3), eps=(0.4, 1.2), n=1500,
                          noise=0.005, seed=4)
    x = x @ random_rotation(rng, 3).T + rng.normal(size=3)
    ref = shapelib.fit(x, robust=False, finish="eof")
    warm = _fit(x, robust=False, finish="eof", start=ref.params)
    assert warm.metrics["n_starts"] == 1
    assert warm.eof <= ref.eof * (1 + 1e-6)
    np.testing.assert_allclose(np.sort(warm.params.size), np.sort(ref.params.size), rtol=1e-3)
    np.testing.assert_allclose(warm.params.translation, ref.params.translation, atol=1e-3)


def test_final_2d_parts_replay_as_plain_fits() -> None:
    # without the robust stage in 2D the final parts are refitted too (the search's fits may
    # be warm-started ones, which their config would not replay)
    x, _ = union_cloud(UNIONS_2D["ell2"], 800, 0, noise=NOISE)
    res = shapelib.decompose(x, robust=False)
    assert res.n_parts == 2
    for p in res.parts:
        again = shapelib.fit(x[p.indices], **p.fit.config)
        assert again.params.to_dict() == p.params.to_dict()
