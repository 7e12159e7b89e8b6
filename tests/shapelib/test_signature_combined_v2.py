"""The surface-moment coarse level of ``combined-3d-v2`` (the 3D default) and its stability."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shapelib import fit
from shapelib.generate import generate_with_truth
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation
from shapelib.signature import DEFAULT_SPACES, coarse, get_space, signature
from shapelib.signature.moments import (
    _TRI_BARY,
    _TRI_W,
    SURFACE_RESOLUTION,
    _surface_raw_3d,
    cloud_invariants,
)
from shapelib.superquadric import mesh

FAST = settings(max_examples=12, deadline=None, derandomize=True, database=None)
FITS = settings(max_examples=5, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
C2 = "combined-3d-v2"

sizes = st.tuples(*[st.floats(np.log(0.25), 0.0) for _ in range(3)]).map(
    lambda t: np.exp(np.array(t)))
exps = st.tuples(st.floats(0.1, 1.9), st.floats(0.1, 1.9)).map(np.array)


def test_default_3d_space_reads_the_fitted_surface():
    spec = get_space(DEFAULT_SPACES[3])
    assert DEFAULT_SPACES[3] == C2 and spec.coarse == "surface" and spec.version == 2
    k = spec.levels["coarse"]
    p = SuperquadricParams(size=[1.0, 0.6, 0.4], eps=[0.4, 1.3])
    raw = coarse(signature(p, C2), C2) * spec.spread[:k] / spec.weight[:k] + spec.offset[:k]
    np.testing.assert_allclose(raw, _surface_raw_3d(p.size, p.eps), rtol=1e-5, atol=1e-6)
    # its combined level is combined-3d-v1's, unchanged
    np.testing.assert_array_equal(signature(p, C2)[k:], signature(p, "combined-3d-v1")[k:])


@FAST
@given(sizes, exps)
def test_surface_invariants_match_an_independent_fine_triangulation(size, eps):
    """The octant quadrature agrees with the whole closed mesh of ``mesh()`` at 200 steps
    integrated by the same exact triangle rule, and with its own 200-step grid."""
    a = size / np.prod(size) ** (1.0 / 3.0)
    m = mesh(SuperquadricParams(size=a, eps=eps), 200)
    tri = np.asarray(m.triangles)
    pts = np.einsum("qk,fkd->fqd", _TRI_BARY, tri).reshape(-1, 3)
    w = (np.asarray(m.area_faces)[:, None] * _TRI_W[None, :]).reshape(-1)
    ours = _surface_raw_3d(size, eps)
    np.testing.assert_allclose(ours, cloud_invariants(pts, w), atol=5e-4)
    np.testing.assert_allclose(ours, _surface_raw_3d(size, eps, 4 * SURFACE_RESOLUTION),
                               atol=2e-4)


@FAST
@given(st.integers(0, 2**31 - 1))
def test_cloud_invariants_ignore_pose_scale_and_order(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(300, 3)) * rng.uniform(0.2, 3.0, 3)
    y = float(np.exp(rng.uniform(-3, 3))) * x[rng.permutation(300)] @ random_rotation(rng, 3).T
    np.testing.assert_allclose(cloud_invariants(y + rng.normal(0, 10, 3)), cloud_invariants(x),
                               rtol=1e-8, atol=1e-9)


@FAST
@given(sizes, exps, st.integers(0, 2**31 - 1))
def test_surface_invariants_are_continuous(size, eps, seed):
    """A 1e-4 step of the log sizes and exponents moves every invariant by < 5e-4 (measured
    at most 1.2e-4 over 200 random shapes): no jump at frame ambiguities or equal sizes."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=5)
    d *= 1e-4 / np.linalg.norm(d)
    moved = _surface_raw_3d(size * np.exp(d[:3]), np.clip(eps + d[3:], 0.1, 1.9))
    assert np.max(np.abs(moved - _surface_raw_3d(size, eps))) < 5e-4


def _between_median(m: int = 150) -> float:
    """Median coarse distance between random superquadrics (bare parameters)."""
    rng = np.random.default_rng(7)
    v = np.array([coarse(signature(SuperquadricParams(
        size=np.exp(rng.uniform(np.log(0.25), 0.0, 3)), eps=rng.uniform(0.1, 1.9, 2)), C2), C2)
        for _ in range(m)])
    d = np.linalg.norm(v[:, None] - v[None], axis=2)
    return float(np.median(d[~np.eye(m, dtype=bool)]))


BETWEEN = _between_median()


def _posed_sample(size: np.ndarray, eps: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts, _ = generate_with_truth("superquadric", size=size, eps=eps, n=int(rng.integers(500, 900)),
                                 noise=0.01, pose="identity", seed=int(rng.integers(2**31)))
    scale = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
    return scale * pts @ random_rotation(rng, 3).T + rng.normal(0, 10 * scale, 3)


@FITS
@given(sizes, exps, st.integers(0, 2**31 - 1))
def test_coarse_level_is_stable_under_resampling_noise_and_pose(size, eps, seed):
    """The stability rule (issue 12): perturb (another sampling, 1 % noise, a random pose and
    scale), refit, compare: the default space's coarse level moves by less than 0.1 of the
    median distance between random shapes, while two different shapes are farther apart."""
    a, b = (coarse(fit(_posed_sample(size, eps, s), seed=0).signature, C2)
            for s in (seed, seed + 1))
    assert np.linalg.norm(a - b) < 0.1 * BETWEEN
    other = SuperquadricParams(size=size[::-1] * [1.0, 1.0, 0.5], eps=1.9 - eps + 0.1)
    c = coarse(fit(_posed_sample(other.size, other.eps, seed + 2), seed=0).signature, C2)
    if np.max(np.abs(coarse(signature(other, C2), C2) - coarse(signature(
            SuperquadricParams(size=size, eps=eps), C2), C2))) > 0.5:
        assert np.linalg.norm(a - c) > 0.1 * BETWEEN


@pytest.mark.shared_data
@pytest.mark.slow
def test_psb_halves_coarse_level_meets_the_ratio_target(shared_data) -> None:
    """Issue 12's ratio target on 24 PSB models (the halves of ``test_fit_real``): the default
    space's coarse level has within-pair / between-model median distance < 0.1 (measured
    0.078); the solid invariants of superquadric-3d-v1 on the same fits measure 0.144."""
    from test_fit_real import _halves

    pts = np.load(shared_data / "psb-train.npz")["points"].astype(float)
    pick = np.random.default_rng(12).choice(len(pts), 24, replace=False)
    ratio = {}
    vecs: dict[str, tuple[list, list]] = {C2: ([], []), "superquadric-3d-v1": ([], [])}
    for i in pick:
        fa, fb = (fit(h, seed=0) for h in _halves(pts[i], int(i)))
        for space, (a, b) in vecs.items():
            a.append(coarse(signature(fa.params, space), space))
            b.append(coarse(signature(fb.params, space), space))
    for space, (a, b) in vecs.items():
        d = np.linalg.norm(np.asarray(a)[:, None] - np.asarray(b)[None], axis=2)
        ratio[space] = np.median(np.diag(d)) / np.median(d[~np.eye(len(d), dtype=bool)])
    assert ratio[C2] < 0.1, ratio
    assert ratio["superquadric-3d-v1"] > ratio[C2], ratio  # the solid's: the check is sharp
