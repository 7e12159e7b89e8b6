"""Tests of :mod:`shapelib.superquadric`: implicit function, surface, volume, normals, meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from shapelib import superquadric as sq
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation

EPS_3D = [(0.25, 0.25), (0.5, 1.5), (1.0, 1.0), (1.75, 0.3), (1.75, 1.75)]
EPS_2D = [0.25, 0.6, 1.0, 1.5, 1.75]


def _posed(size, eps, seed: int) -> SuperquadricParams:
    rng = np.random.default_rng(seed)
    d = len(size)
    return SuperquadricParams(size=size, eps=eps, rotation=random_rotation(rng, d),
                              translation=rng.normal(0.0, 2.0, d))


def _random_surface(params: SuperquadricParams, n: int, seed: int) -> np.ndarray:
    """Points of the parametric surface at random angles, away from the poles."""
    rng = np.random.default_rng(seed)
    if params.dim == 3:
        eta = rng.uniform(-1.5, 1.5, n)
        om = rng.uniform(-np.pi, np.pi, n)
        return sq.surface_points(params, eta, om)
    return sq.surface_points(params, rng.uniform(-np.pi, np.pi, n))


def _object_frame_F(p: np.ndarray, size, eps) -> np.ndarray:
    """The inside-outside function written out directly from its definition (object frame)."""
    a = np.asarray(size, float)
    if len(a) == 3:
        e1, e2 = eps
        xy = np.abs(p[:, 0] / a[0]) ** (2 / e2) + np.abs(p[:, 1] / a[1]) ** (2 / e2)
        return xy ** (e2 / e1) + np.abs(p[:, 2] / a[2]) ** (2 / e1)
    (e,) = np.atleast_1d(eps)
    return np.abs(p[:, 0] / a[0]) ** (2 / e) + np.abs(p[:, 1] / a[1]) ** (2 / e)


# ------------------------------------------------------------------------------------------
# inside-outside function


@pytest.mark.parametrize("eps", EPS_3D)
def test_inside_outside_signs_3d(eps) -> None:
    p = _posed((1.0, 0.6, 0.4), eps, seed=1)
    x = _random_surface(p, 500, seed=2)
    c = p.translation
    np.testing.assert_allclose(sq.inside_outside(p, x), 1.0, atol=1e-9)
    assert np.all(sq.inside_outside(p, c + 0.9 * (x - c)) < 1.0)
    assert np.all(sq.inside_outside(p, c + 1.1 * (x - c)) > 1.0)
    assert sq.inside_outside(p, c[None])[0] < 1e-6  # the centre is deep inside


@pytest.mark.parametrize("eps", EPS_2D)
def test_inside_outside_signs_2d(eps) -> None:
    p = _posed((1.0, 0.45), [eps], seed=3)
    x = _random_surface(p, 500, seed=4)
    c = p.translation
    np.testing.assert_allclose(sq.inside_outside(p, x), 1.0, atol=1e-9)
    assert np.all(sq.inside_outside(p, c + 0.9 * (x - c)) < 1.0)
    assert np.all(sq.inside_outside(p, c + 1.1 * (x - c)) > 1.0)


@pytest.mark.parametrize(("size", "eps"), [((1.0, 0.6, 0.4), (0.4, 1.3)), ((0.7, 0.3), (1.6,))])
def test_inside_outside_matches_the_definition(size, eps) -> None:
    p = _posed(size, eps, seed=5)
    rng = np.random.default_rng(6)
    x = p.translation + rng.uniform(-1.5, 1.5, (400, len(size)))
    obj = (x - p.translation) @ p.rotation  # R^T (x - t), written row-wise
    np.testing.assert_allclose(sq.inside_outside(p, x), _object_frame_F(obj, size, eps),
                               rtol=1e-10)


def test_inside_outside_far_away_does_not_overflow() -> None:
    p = SuperquadricParams(size=(1.0, 1.0, 1.0), eps=(0.1, 0.1))
    f = sq.inside_outside(p, np.array([[1e3, 0.0, 0.0], [0.0, 0.0, 1e-3]]))
    assert f[0] > 1.0 and np.isfinite(f[1]) and f[1] < 1.0


@pytest.mark.parametrize("dim", [2, 3])
def test_surface_points_satisfy_F_equal_one(dim: int) -> None:
    rng = np.random.default_rng(7)
    for k in range(10):
        size = rng.uniform(0.2, 2.0, dim)
        eps = rng.uniform(0.2, 1.8, 2 if dim == 3 else 1)
        p = _posed(size, eps, seed=100 + k)
        x = _random_surface(p, 300, seed=k)
        np.testing.assert_allclose(sq.inside_outside(p, x), 1.0, atol=1e-9)
        np.testing.assert_allclose(sq.radial_distance(p, x), 0.0, atol=1e-9)


def test_world_object_frames_are_inverse() -> None:
    p = _posed((1.0, 0.5, 0.3), (1.0, 1.0), seed=8)
    x = np.random.default_rng(9).normal(size=(50, 3))
    np.testing.assert_allclose(sq.to_world(p, sq.to_object(p, x)), x, atol=1e-12)
    np.testing.assert_allclose(sq.to_object(p, p.translation[None]), 0.0, atol=1e-12)


# ------------------------------------------------------------------------------------------
# volume and area


@pytest.mark.parametrize(
    ("size", "eps", "expected"),
    [
        ((1.0, 1.0, 1.0), (1.0, 1.0), 4.0 / 3.0 * np.pi),  # unit sphere
        ((1.5, 0.7, 0.4), (1.0, 1.0), 4.0 / 3.0 * np.pi * 1.5 * 0.7 * 0.4),  # ellipsoid
        ((1.5, 0.7, 0.4), (2.0, 2.0), 4.0 / 3.0 * 1.5 * 0.7 * 0.4),  # octahedron
        # e1 = 2, e2 = 1: elliptic double cone, sections pi a1 a2 (1 - |z|/a3)^2
        ((1.5, 0.7, 0.4), (2.0, 1.0), 2.0 / 3.0 * np.pi * 1.5 * 0.7 * 0.4),
        # e1 = 1, e2 = 2: rhombic sections 2 a1 a2 (1 - z^2/a3^2)
        ((1.5, 0.7, 0.4), (1.0, 2.0), 8.0 / 3.0 * 1.5 * 0.7 * 0.4),
        ((1.5, 0.7), (1.0,), np.pi * 1.5 * 0.7),  # ellipse
        ((1.5, 0.7), (2.0,), 2.0 * 1.5 * 0.7),  # rhombus
    ],
)
def test_volume_known_shapes(size, eps, expected) -> None:
    # closed forms of textbook solids, and the result is pose invariant
    assert sq.volume(SuperquadricParams(size=size, eps=eps)) == pytest.approx(expected, rel=1e-12)
    assert sq.volume(_posed(size, eps, seed=10)) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("eps", EPS_3D)
def test_volume_is_the_integral_of_section_areas(eps) -> None:
    # the section at height z is a superellipse of exponent e2 and semi-axes a_i s(z), with
    # s(z) = (1 - |z/a3|^(2/e1))^(e1/2); its area is 4 a1 a2 s^2 G(1 + e2/2)^2 / G(1 + e2)
    from scipy.special import gamma

    a1, a2, a3 = 1.5, 0.7, 0.4
    e1, e2 = eps
    k = 4 * a1 * a2 * gamma(1 + e2 / 2) ** 2 / gamma(1 + e2)
    expected = 2 * quad(lambda z: k * (1 - (z / a3) ** (2 / e1)) ** e1, 0.0, a3)[0]
    p = SuperquadricParams(size=(a1, a2, a3), eps=eps)
    assert sq.volume(p) == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("eps", EPS_3D)
def test_volume_matches_mesh_volume(eps) -> None:
    p = _posed((1.0, 0.6, 0.4), eps, seed=11)
    v = sq.volume(p)
    errs = [abs(sq.mesh(p, res).volume / v - 1.0) for res in (32, 64, 128)]
    assert errs[-1] < 2e-3
    assert errs[0] > errs[1] > errs[2]  # the chord error shrinks: the mesh converges to V


@pytest.mark.parametrize("eps", EPS_3D)
def test_volume_matches_monte_carlo(eps) -> None:
    size = np.array([1.0, 0.6, 0.4])
    p = _posed(size, eps, seed=12)
    rng = np.random.default_rng(13)
    n = 200_000
    obj = rng.uniform(-size, size, (n, 3))  # the object-frame bounding box
    inside = sq.inside_outside(p, sq.to_world(p, obj)) < 1.0
    box = float(np.prod(2 * size))
    frac = inside.mean()
    se = box * np.sqrt(frac * (1 - frac) / n)
    assert abs(frac * box - sq.volume(p)) < 4.5 * se


@pytest.mark.parametrize("eps", EPS_2D)
def test_area_matches_shoelace_and_monte_carlo(eps) -> None:
    size = np.array([1.0, 0.45])
    p = _posed(size, [eps], seed=14)
    line = sq.polyline(p, 20_000)
    x, y = line[:, 0], line[:, 1]
    shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert shoelace == pytest.approx(sq.volume(p), rel=2e-5)
    rng = np.random.default_rng(15)
    n = 200_000
    obj = rng.uniform(-size, size, (n, 2))
    frac = (sq.inside_outside(p, sq.to_world(p, obj)) < 1.0).mean()
    box = float(np.prod(2 * size))
    assert abs(frac * box - sq.volume(p)) < 4.5 * box * np.sqrt(frac * (1 - frac) / n)


# ------------------------------------------------------------------------------------------
# normals and radial distance


@pytest.mark.parametrize(("size", "eps"), [((1.0, 0.6, 0.4), e) for e in EPS_3D]
                         + [((1.0, 0.45), (e,)) for e in EPS_2D])
def test_normals_match_finite_difference_gradient(size, eps) -> None:
    p = _posed(size, eps, seed=16)
    rng = np.random.default_rng(17)
    d = len(size)
    c = p.translation
    x = c + rng.uniform(0.8, 1.2, (1000, 1)) * (_random_surface(p, 1000, seed=18) - c)
    # F is only C^1 across the symmetry planes when 2/e < 2 (|z|^(2/e)): keep central
    # differences away from them so their truncation error stays below the tolerance
    x = x[np.all(np.abs(sq.to_object(p, x)) > 0.05 * np.asarray(size), axis=1)][:200]
    assert len(x) == 200
    n = sq.normals(p, x)
    h = 1e-6
    grad = np.empty_like(x)
    for i in range(d):
        e = np.zeros(d)
        e[i] = h
        grad[:, i] = (sq.inside_outside(p, x + e) - sq.inside_outside(p, x - e)) / (2 * h)
    gn = grad / np.linalg.norm(grad, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, gn, atol=1e-5)
    assert np.all(np.einsum("ij,ij->i", n, x - c) > 0)  # outward


def test_normals_of_a_sphere_are_radial() -> None:
    p = SuperquadricParams(size=(2.0, 2.0, 2.0), eps=(1.0, 1.0), translation=(1.0, -1.0, 0.5))
    x = np.random.default_rng(19).normal(size=(100, 3)) + p.translation
    r = x - p.translation
    np.testing.assert_allclose(sq.normals(p, x), r / np.linalg.norm(r, axis=1, keepdims=True),
                               atol=1e-12)


# ------------------------------------------------------------------------------------------
# meshes and export


@pytest.mark.parametrize("eps", EPS_3D)
def test_mesh_is_watertight_and_outward(eps) -> None:
    m = sq.mesh(_posed((1.0, 0.6, 0.4), eps, seed=20), 24)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    assert len(m.vertices) == 24 * 2 * 23 + 2  # rings of 2n vertices between the two poles


def test_mesh_orientation_whatever_the_handedness() -> None:
    p = SuperquadricParams(size=(1.0, 0.6, 0.4), eps=(1.0, 1.0), rotation=-np.eye(3))
    m = sq.mesh(p, 16)
    assert m.is_watertight and m.volume > 0


def test_mesh_and_polyline_reject_the_wrong_dimension() -> None:
    with pytest.raises(ValueError, match="polyline"):
        sq.mesh(SuperquadricParams(size=(1.0, 0.5), eps=(1.0,)))
    with pytest.raises(ValueError, match="mesh"):
        sq.polyline(SuperquadricParams(size=(1.0, 0.5, 0.3), eps=(1.0, 1.0)))


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "glb"])
def test_mesh_round_trips_through_trimesh(tmp_path: Path, ext: str) -> None:
    m = sq.mesh(_posed((1.0, 0.6, 0.4), (0.4, 1.2), seed=21), 32)
    path = tmp_path / f"shape.{ext}"
    m.export(path)
    back = trimesh.load(path, force="mesh")
    assert len(back.vertices) == len(m.vertices)
    assert len(back.faces) == len(m.faces)
    assert back.is_watertight
    assert back.volume == pytest.approx(m.volume, rel=1e-6)  # float32 formats keep ~7 digits


# ------------------------------------------------------------------------------------------
# surface sampling


def _spheroid_band_area(a: float, b: float, x0: float, x1: float) -> float:
    """Area of the prolate spheroid ``x^2/a^2 + (y^2 + z^2)/b^2 = 1`` between x0 and x1."""
    def integrand(x: float) -> float:
        y2 = b * b * (1 - x * x / (a * a))
        dy_dx_y = -b * b * x / (a * a)  # y * dy/dx
        return 2 * np.pi * np.sqrt(y2 + dy_dx_y**2)

    return quad(integrand, x0, x1)[0]


def test_sample_surface_is_area_weighted_3d() -> None:
    # a strongly elongated ellipsoid: uniform-angle sampling would crowd the ends
    a, b = 3.0, 0.5
    p = _posed((a, b, b), (1.0, 1.0), seed=22)
    n = 40_000
    x = sq.sample_surface(p, n, seed=23)
    assert x.shape == (n, 3)
    along = sq.to_object(p, x)[:, 0]
    bands = [(-a, -2.0), (-2.0, 0.0), (0.0, 1.0), (1.0, 2.5), (2.5, a)]
    total = _spheroid_band_area(a, b, -a, a)
    for lo, hi in bands:
        expected = _spheroid_band_area(a, b, lo, hi) / total
        got = np.mean((along >= lo) & (along < hi))
        assert abs(got - expected) < 4.5 * np.sqrt(expected * (1 - expected) / n), (lo, hi)


def test_sample_surface_is_length_weighted_2d() -> None:
    # a rhombus (eps = 2) has four equal straight sides; an elongated rectangle-ish shape has
    # long and short sides.  Test the rhombus, where arc length is exact.
    a, b = 3.0, 0.5
    p = _posed((a, b), (2.0,), seed=24)
    n = 20_000
    obj = sq.to_object(p, sq.sample_surface(p, n, seed=25))
    # on a rhombus the arc length is proportional to |x| travelled: uniform in x on each side
    hist = np.histogram(obj[:, 0], bins=6, range=(-a, a))[0] / n
    np.testing.assert_allclose(hist, 1 / 6, atol=4.5 * np.sqrt((1 / 6) * (5 / 6) / n))
    np.testing.assert_allclose(np.abs(obj[:, 0] / a) + np.abs(obj[:, 1] / b), 1.0, atol=1e-9)


@pytest.mark.parametrize(("size", "eps"), [((1.0, 0.6, 0.4), e) for e in EPS_3D]
                         + [((1.0, 0.45), (e,)) for e in EPS_2D])
def test_sample_surface_lies_on_the_surface(size, eps) -> None:
    p = _posed(size, eps, seed=26)
    x = sq.sample_surface(p, 3000, seed=27)
    # chord error of the default resolution: documented below 1e-4 of the size
    assert np.abs(sq.radial_distance(p, x)).max() < 2e-3 * max(size)
    assert np.median(np.abs(sq.radial_distance(p, x))) < 1e-4 * max(size)


def test_sample_surface_is_seeded() -> None:
    p = _posed((1.0, 0.6, 0.4), (0.5, 0.5), seed=28)
    np.testing.assert_array_equal(sq.sample_surface(p, 100, seed=3),
                                  sq.sample_surface(p, 100, seed=3))
    assert not np.array_equal(sq.sample_surface(p, 100, seed=3), sq.sample_surface(p, 100, seed=4))


@settings(max_examples=25, deadline=None)
@given(size=st.tuples(*[st.floats(0.05, 3.0)] * 3), eps=st.tuples(*[st.floats(0.1, 1.9)] * 2),
       rot_seed=st.integers(0, 2**16), seed=st.integers(0, 2**16),
       resolution=st.sampled_from([8, 32, 96]))
def test_sample_surface_samples_the_mesh_by_area(size, eps, rot_seed, seed, resolution) -> None:
    # sample_surface computes the faces and their areas without a Trimesh: the same points
    # bit for bit as sampling mesh()'s triangles by trimesh's own face areas
    p = SuperquadricParams(size=size, eps=eps,
                           rotation=random_rotation(np.random.default_rng(rot_seed), 3),
                           translation=np.random.default_rng(rot_seed).normal(size=3))
    m = sq.mesh(p, resolution)
    assert m.volume > 0  # outward faces
    rng = np.random.default_rng(seed)
    n = 200
    area = m.area_faces
    face = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = m.triangles[face]
    want = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    np.testing.assert_array_equal(sq.sample_surface(p, n, seed=seed, resolution=resolution),
                                  want)
