"""Tests of :mod:`shapelib.descriptors`: invariance, the harmonic energies, weights."""

from __future__ import annotations

import numpy as np
import pytest

from shapelib import generate_with_truth
from shapelib.descriptors import (
    cloud_descriptors,
    descriptor_names,
    harmonic_energies,
    n_descriptors,
)
from shapelib.rotation import random_rotation


def blob(n: int = 800, seed: int = 0) -> np.ndarray:
    pts, truth = generate_with_truth("superquadric", size=(1.0, 0.6, 0.35), eps=(0.4, 1.3),
                                     n=n, noise=0.01, seed=seed)
    obj = (pts - truth.translation) @ truth.rotation  # the model's own frame
    obj[:, 0] += 0.3 * obj[:, 1] ** 2  # no mirror symmetry left: odd degrees count too
    return obj


def test_names_and_length():
    names = descriptor_names()
    assert len(names) == n_descriptors() == len(set(names)) == cloud_descriptors(blob()).size


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exactly_invariant_to_rigid_motion_scale_and_order(seed):
    rng = np.random.default_rng(seed)
    x = blob(seed=seed)
    y = (10 ** rng.uniform(-2, 2) * x @ random_rotation(rng, 3).T + rng.normal(0, 50, 3))
    y = y[rng.permutation(len(y))]
    np.testing.assert_allclose(cloud_descriptors(y), cloud_descriptors(x), rtol=1e-7,
                               atol=1e-9)


def test_harmonic_energies_match_scipy():
    special = pytest.importorskip("scipy.special")
    if not hasattr(special, "sph_harm_y"):
        pytest.skip("scipy < 1.15 has no sph_harm_y")
    sph_harm_y = special.sph_harm_y
    rng = np.random.default_rng(3)
    u = rng.normal(size=(300, 3)) + [0.8, 0.0, 0.3]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    g = rng.uniform(0.2, 2.0, (300, 2))
    got = harmonic_energies(u, g, 6)
    theta, phi = np.arccos(u[:, 2]), np.arctan2(u[:, 1], u[:, 0])
    for deg in range(1, 7):
        m = np.arange(-deg, deg + 1)
        f = g.T @ sph_harm_y(deg, m[None, :], theta[:, None], phi[:, None])
        raw = np.sum(np.abs(f) ** 2, axis=1) - (g**2).sum(0) * (2 * deg + 1) / (4 * np.pi)
        ref = 4 * np.pi * raw / (g.sum(0) ** 2 - (g**2).sum(0))
        np.testing.assert_allclose(got[:, deg - 1], ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("lmax", [1, 4, 8])
def test_compiled_harmonic_power_matches_the_numpy_reference(lmax):
    from shapelib import _kernels
    from shapelib.descriptors import _harmonic_power_numpy, _sh_weights

    if not _kernels.enabled():
        pytest.skip("numba kernels off (SHAPELIB_KERNELS=numpy or no numba)")
    rng = np.random.default_rng(lmax)
    u = rng.normal(size=(500, 3)) + [0.5, -0.2, 0.9]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    g = rng.uniform(0.1, 3.0, (500, 3))
    got, ref = np.zeros((3, lmax)), np.zeros((3, lmax))
    _kernels.harmonic_power(u, g, lmax, _sh_weights(lmax), got)
    _harmonic_power_numpy(u, g, lmax, ref)
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_harmonic_energies_unbiased_for_isotropic_directions():
    rng = np.random.default_rng(4)
    vals = []
    for _ in range(40):
        u = rng.normal(size=(200, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        vals.append(harmonic_energies(u, np.ones((200, 1)), 4)[0])
    mean, se = np.mean(vals, axis=0), np.std(vals, axis=0) / np.sqrt(40)
    assert np.all(np.abs(mean) < 4 * se + 1e-4), (mean, se)
    # ... while a squashed cloud has a clear quadrupole
    u = rng.normal(size=(200, 3)) * [1, 1, 0.2]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert harmonic_energies(u, np.ones((200, 1)), 2)[0, 1] > 20 * se[1]


def test_weights():
    """Integer weights act as repeated points, except in the harmonic energies (whose
    unbiased estimate drops only the self-pairs, so copies of a point count as pairs);
    weights are relative."""
    x = blob(300)
    w = np.random.default_rng(5).integers(1, 4, len(x)).astype(float)
    names = descriptor_names()
    plain = [i for i, n in enumerate(names) if not n.startswith("sh_")]
    np.testing.assert_allclose(cloud_descriptors(x, w)[plain],
                               cloud_descriptors(np.repeat(x, w.astype(int), axis=0))[plain],
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cloud_descriptors(x, 7 * w), cloud_descriptors(x, w),
                               rtol=1e-9, atol=1e-12)


def test_sampling_density_moves_them_little():
    """600 against 4,000 points of one shape, in units of the spread over PSB models."""
    from shapelib._signature_v2 import SPREAD

    a, b = cloud_descriptors(blob(600, 1)), cloud_descriptors(blob(4000, 2))
    other = blob(2000, 3)
    other[:, 2] *= 1.6
    c = cloud_descriptors(other)
    assert np.linalg.norm((a - b) / SPREAD) < 0.25 * np.linalg.norm((a - c) / SPREAD)


def test_cube_and_octahedron_told_apart_by_the_odd_invariant():
    names = descriptor_names()
    i = names.index("t_harmonic4_cubic")
    vals = {}
    for e in (0.2, 1.8):
        pts, _ = generate_with_truth("superquadric", size=(1, 1, 1), eps=(e, e), n=2000,
                                     seed=1)
        vals[e] = cloud_descriptors(pts)[i]
    assert vals[0.2] < -0.05 and vals[1.8] > 0.05, vals
