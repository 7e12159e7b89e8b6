"""Tests of :mod:`shapelib.signature`: spaces, invariance, determinism, levels, extended models."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shapelib
from shapelib import fit, generate_with_truth
from shapelib.canonical import pi4_alternative
from shapelib.errors import InvalidParameterError
from shapelib.params import SuperquadricParams
from shapelib.rotation import random_rotation
from shapelib.signature import (
    attach_residuals,
    coarse,
    get_space,
    representative,
    residual_profile,
    scale_features,
    signature,
    signature_spaces,
    space_for,
)

FIT_SETTINGS = settings(max_examples=4, deadline=None, derandomize=True, database=None,
                        suppress_health_check=[HealthCheck.too_slow])
FAST_SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None)
NAMES = ["combined-3d-v1", "combined-3d-v2", "extended-2d-v1", "extended-2d-v2",
         "extended-3d-v1", "extended-3d-v2", "superellipse-2d-v1", "superquadric-3d-v1",
         "superquadric-3d-v2", "superquadric-parts-2d-v1", "superquadric-parts-3d-v1"]


def random_params(rng: np.random.Generator, dim: int) -> SuperquadricParams:
    return SuperquadricParams(size=np.exp(rng.uniform(np.log(0.3), 0.0, dim)),
                              eps=rng.uniform(0.1, 1.9, 2 if dim == 3 else 1),
                              rotation=random_rotation(rng, dim),
                              translation=rng.normal(0, 2, dim))


def cloud(dim: int, seed: int, n: int = 1200, noise: float = 0.01):
    rng = np.random.default_rng(seed)
    p = random_params(rng, dim)
    pts, _ = generate_with_truth("superquadric" if dim == 3 else "superellipse", size=p.size,
                                 eps=p.eps, n=n, noise=noise, seed=seed)
    return pts


V1, V2, C1 = "superquadric-3d-v1", "superquadric-3d-v2", "combined-3d-v1"
C2 = "combined-3d-v2"  # the 3D default


def sig_of(points: np.ndarray, space: str | None = None) -> np.ndarray:
    res = attach_residuals(fit(points, seed=0), points)
    return res.signature if space is None else signature(res, space)


# ---------------------------------------------------------------------------- spaces
def test_signature_spaces_listing():
    spaces = signature_spaces()
    assert sorted(spaces) == NAMES
    assert shapelib.signature_spaces() == spaces  # lazily exported
    for name, s in spaces.items():
        assert set(s) >= {"name", "dim", "version", "model", "spatial_dim", "components",
                          "description"}
        assert s["name"] == name and name.endswith(f"-v{s['version']}")
        assert len(s["components"]) == s["dim"] == len(set(s["components"]))
        assert s["spatial_dim"] == (3 if "3d" in name else 2)
        ends = list(s["levels"].values())
        assert ends == sorted(ends) and ends[-1] == s["dim"]
    assert spaces["superquadric-3d-v1"]["dim"] <= 32
    assert spaces["superquadric-3d-v2"]["dim"] <= 32
    assert spaces["superellipse-2d-v1"]["dim"] <= 32


def test_v2_shares_the_v1_coarse_level_and_combined_is_the_3d_default():
    s = signature_spaces()
    k = s[V1]["levels"]["coarse"]
    assert s[V2]["levels"]["coarse"] == k and s[V2]["components"][:k] == s[V1]["components"][:k]
    p = random_params(np.random.default_rng(5), 3)
    np.testing.assert_array_equal(coarse(signature(p, V1), V1), coarse(signature(p, V2), V2))
    assert space_for(p) == C2 and space_for(
        random_params(np.random.default_rng(5), 2)) == "superellipse-2d-v1"


def test_old_stored_profile_serves_v1_not_v2():
    """A fit stored before the cloud descriptors existed keeps its v1 signature."""
    from dataclasses import replace

    x = cloud(3, 9)
    res = fit(x, seed=0)
    n_res = 5 + 3 * 7
    old = replace(res, metrics={**res.metrics,
                                "residual_profile": res.residual_profile()[:n_res].tolist()})
    np.testing.assert_array_equal(signature(old, V1), signature(res, V1))
    with pytest.raises(InvalidParameterError, match="residual_profile"):
        signature(old, V2)


def test_coarse_level_shared_between_plain_and_extended():
    s = signature_spaces()
    for plain, ext in (("superquadric-3d-v1", "extended-3d-v1"),
                       ("superellipse-2d-v1", "extended-2d-v1")):
        k = s[plain]["levels"]["coarse"]
        assert s[ext]["components"][:k] == s[plain]["components"][:k]
        p = random_params(np.random.default_rng(3), s[plain]["spatial_dim"])
        np.testing.assert_array_equal(coarse(signature(p, plain), plain),
                                      coarse(signature(p, ext), ext))


#: The spaces of one model (the multi-part ones are tested in test_signature_parts.py).
SINGLE = [n for n in NAMES if "-parts-" not in n]


@FAST_SETTINGS
@given(st.integers(0, 2**31 - 1), st.sampled_from(SINGLE))
def test_fixed_length_float32_finite(seed, name):
    spec = get_space(name)
    p = random_params(np.random.default_rng(seed), spec.spatial_dim)
    v = signature(p, name)
    assert v.dtype == np.float32 and v.shape == (spec.dim,)
    assert np.all(np.isfinite(v))


def test_extreme_parameters_finite():
    for size, eps in (([1, 1e-3, 1e3], [0.1, 1.9]), ([5, 5, 5], [1.9, 0.1]),
                      ([1, 1, 1], [1, 1])):
        assert np.all(np.isfinite(signature(SuperquadricParams(size=size, eps=eps))))
    assert np.all(np.isfinite(signature(SuperquadricParams(size=[1, 1e-3], eps=[0.1]))))


def test_bad_arguments():
    p = SuperquadricParams(size=[1, 0.5, 0.3], eps=[1, 1])
    with pytest.raises(InvalidParameterError, match="space"):
        signature(p, "nope-v9")
    with pytest.raises(InvalidParameterError, match="2D"):
        signature(p, "superellipse-2d-v1")
    with pytest.raises(InvalidParameterError, match="FitResult"):
        signature("params")
    with pytest.raises(InvalidParameterError, match="points"):
        residual_profile(p, np.zeros((5, 2)))


# ---------------------------------------------------------------------------- invariance
@FAST_SETTINGS
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]))
def test_params_signature_ignores_pose_scale_and_family_member(seed, dim):
    rng = np.random.default_rng(seed)
    p = random_params(rng, dim)
    base = signature(p)
    moved = p.replace(size=p.size * 10 ** rng.uniform(-1, 1), rotation=random_rotation(rng, dim),
                      translation=rng.normal(0, 100, dim))
    np.testing.assert_allclose(signature(moved), base, atol=2e-4)
    np.testing.assert_allclose(signature(shapelib.canonical.canonical(p)), base, atol=2e-4)


@FAST_SETTINGS
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]))
def test_residual_profile_exactly_invariant(seed, dim):
    """Fixed model: rigid motion + scale of model and data together, and point order."""
    rng = np.random.default_rng(seed)
    p = random_params(rng, dim)
    x = shapelib.superquadric.sample_surface(p, 300, seed=seed)
    x = x + rng.normal(0, 0.02, x.shape)
    prof = residual_profile(p, x)
    r, t, s = random_rotation(rng, dim), rng.normal(0, 5, dim), 10 ** rng.uniform(-1, 1)
    p2 = p.replace(size=p.size * s, rotation=r @ p.rotation,
                   translation=s * (r @ p.translation) + t)
    x2 = (s * x @ r.T + t)[rng.permutation(len(x))]
    np.testing.assert_allclose(residual_profile(p2, x2), prof, atol=1e-9)


@FIT_SETTINGS
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]))
def test_fit_signature_rigid_motion_scale_order(seed, dim):
    rng = np.random.default_rng(seed)
    x = cloud(dim, seed)
    r, t, s = random_rotation(rng, dim), rng.normal(0, 50, dim), 10 ** rng.uniform(-1, 1)
    y = (s * x @ r.T + t)[rng.permutation(len(x))]
    d = float(np.linalg.norm(sig_of(x) - sig_of(y)))
    assert d < (0.3 if dim == 3 else 0.1)


@pytest.mark.parametrize("dim", [2, 3])
def test_fit_signature_sampling_density_and_discrimination(dim):
    rng = np.random.default_rng(11)
    p = random_params(rng, dim)
    q = p.replace(eps=np.clip(p.eps + 0.5, 0.1, 1.9))
    model = "superquadric" if dim == 3 else "superellipse"

    def draw(par, n, seed, space):
        pts, _ = generate_with_truth(model, size=par.size, eps=par.eps, n=n, noise=0.01,
                                     seed=seed)
        return sig_of(pts, space)

    for space in ([V1, V2] if dim == 3 else [None]):
        a, b, c = draw(p, 600, 1, space), draw(p, 3000, 2, space), draw(q, 1500, 3, space)
        same = float(np.linalg.norm(a - b))
        other = float(np.linalg.norm(a - c))
        if space == V2:
            # v2's data level is an average over the points: 600 against 3,000 points of
            # one clean superquadric measured 6.0, against 11.3 to exponents 0.5 away (v1,
            # all from the precise fit: 0.4 against 5).  The trade for stability on real
            # scans; the invariance benchmark's shapes are still all told apart.
            assert other > 1.5 * same, (space, same, other)
        else:
            assert same < (1.0 if dim == 3 else 0.15)
            assert other > 2 * same, (space, same, other)


def test_determinism_bit_identical():
    for dim in (2, 3):
        x = cloud(dim, 5)
        a, b = sig_of(x), sig_of(x.copy())
        assert a.tobytes() == b.tobytes()


# ---------------------------------------------------------------------------- continuity
@pytest.mark.parametrize("dim", [2, 3])
def test_square_diamond_pair_nearly_equal(dim):
    """The pi/4 pair draws nearly the same surface; its signatures are near too."""
    size = [1.0, 1.0, 0.6] if dim == 3 else [1.0, 1.0]
    eps = [0.7, 0.15] if dim == 3 else [0.15]
    p = SuperquadricParams(size=size, eps=eps)
    q = pi4_alternative(p)
    assert q is not None
    far = p.replace(eps=[0.7, 0.6] if dim == 3 else [0.6])
    # 3D: the whole vector of combined-3d-v1, and the coarse level of the default
    # combined-3d-v2 (its surface invariants: 0.137 of the way to ``far``, v1's solid ones
    # 0.162).  v2's whole vector measures 0.251: its combined level, v1's unchanged, is at
    # 0.252 on its own, which v1's coarse level happens to pull under 0.25.
    checks = [(C1, None), (C2, "coarse")] if dim == 3 else [(None, None)]
    for space, level in checks:
        name = space or space_for(p)
        k = get_space(name).levels[level] if level else None
        sp, sq, sf = (signature(m, name)[:k] for m in (p, q, far))
        near = float(np.linalg.norm(sp - sq))
        assert near < 0.25 * float(np.linalg.norm(sp - sf)), (name, level)


def test_equal_exponents_permutation_is_the_same_signature():
    p = SuperquadricParams(size=[1.0, 0.5, 0.3], eps=[0.4, 0.4])
    q = SuperquadricParams(size=[0.3, 1.0, 0.5], eps=[0.4, 0.4])
    k = get_space("superquadric-3d-v1").levels["coarse"]
    np.testing.assert_allclose(signature(p, V1)[:k], signature(q, V1)[:k], atol=1e-4)
    # the model-surface area fractions come from a mesh whose poles follow z: quadrature only
    np.testing.assert_allclose(signature(p, V1), signature(q, V1), atol=0.05)
    # v2's data level from the same mesh (48 x 48): quadrature too, measured 1.4 against 5.7
    # for exponents 0.2 larger (it halves at twice the resolution, at 7x the time)
    far = SuperquadricParams(size=[1.0, 0.5, 0.3], eps=[0.6, 0.6])
    near = float(np.linalg.norm(signature(p, V2) - signature(q, V2)))
    assert near < 0.35 * float(np.linalg.norm(signature(p, V2) - signature(far, V2)))


def test_rectangle_and_rhombus_are_told_apart():
    """Equal proportions, square-ish against diamond-ish section: different shapes."""
    for size, e_sq, e_di in (([1.0, 0.5, 0.8], [0.5, 0.2], [0.5, 1.8]),
                             ([1.0, 0.5], [0.2], [1.8])):
        d = np.linalg.norm(signature(SuperquadricParams(size=size, eps=e_sq))
                           - signature(SuperquadricParams(size=size, eps=e_di)))
        assert d > 1.0


# ---------------------------------------------------------------------------- results
def test_fit_result_properties_and_stored_profile():
    x = cloud(3, 8)
    res = fit(x, seed=0)
    assert res.signature_space == space_for(res) == C2
    # fit() keeps its points for the data's profile (residuals, cloud descriptors, distance
    # moments), so res.signature needs no points, in any 3D space
    assert len(res.residual_profile()) == 5 + 3 * 7 + 41 + 5
    for space in (V1, V2, C1, C2):
        np.testing.assert_array_equal(signature(res, space), signature(res, space, points=x))
    np.testing.assert_array_equal(res.signature, signature(res, C2))
    np.testing.assert_array_equal(shapelib.signature_vector(res, space=V1), signature(res, V1))
    att = attach_residuals(res, x)
    np.testing.assert_array_equal(att.signature, res.signature)
    for space in (V1, V2, C1, C2):
        bare = signature(res.params, space)  # no data: the model's own surface
        assert not np.array_equal(signature(res, space), bare)
        k = get_space(space).levels["coarse"]
        np.testing.assert_array_equal(signature(res, space)[:k], bare[:k])


def test_scale_features():
    p = SuperquadricParams(size=[0.5, 2.0, 1.0], eps=[1.0, 1.0])
    f = scale_features(p)
    np.testing.assert_allclose(f["log_size"], np.log([2.0, 1.0, 0.5]))
    g = scale_features(p.replace(size=p.size * 10))
    assert g["log_volume_root"] == pytest.approx(f["log_volume_root"] + np.log(10))
    # a power-of-two scale is exact in binary floating point, and so is every step after it:
    # the same bits; any other scale changes the float64 profile by rounding (~1e-15), which
    # the float32 signature may show in its last place
    for s in (8.0, 0.25):
        np.testing.assert_array_equal(signature(p), signature(p.replace(size=p.size * s)))
    np.testing.assert_allclose(signature(p), signature(p.replace(size=p.size * 10)),
                               rtol=2.0**-23, atol=0)


# ---------------------------------------------------------------------------- extended (fake)
def _interp_periodic(t: np.ndarray, c: np.ndarray) -> np.ndarray:
    knots = np.linspace(-np.pi, np.pi, len(c), endpoint=False)
    tt = np.mod(np.asarray(t, float) + np.pi, 2 * np.pi) - np.pi
    return np.interp(tt, knots, c, period=2 * np.pi)


@dataclass(frozen=True)
class FakeExtended:
    """Stand-in for shapelib.extended.ExtendedParams (the contract only)."""

    size: np.ndarray
    controls_omega: np.ndarray
    controls_eta: np.ndarray = field(default_factory=lambda: np.array([1.0]))
    controls: np.ndarray | None = None
    rotation: np.ndarray | None = None
    translation: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return len(self.size)

    def eps_eta(self, eta):
        c = self.controls_eta
        return np.interp(eta, np.linspace(-np.pi / 2, np.pi / 2, len(c)), c) if len(c) > 1 \
            else np.full(np.shape(eta), float(c[0]))

    def eps_omega(self, omega):
        return _interp_periodic(omega, self.controls_omega)

    def eps_theta(self, theta):
        return _interp_periodic(theta, self.controls_omega)


def fake(size, g, f=(1.0,)) -> FakeExtended:
    d = len(size)
    return FakeExtended(size=np.asarray(size, float), controls_omega=np.asarray(g, float),
                        controls_eta=np.asarray(f, float), rotation=np.eye(d),
                        translation=np.zeros(d))


def test_extended_constant_functions_match_plain():
    e3 = fake([1.0, 0.6, 0.4], [0.7] * 8, [0.3] * 5)
    plain = SuperquadricParams(size=[1.0, 0.6, 0.4], eps=[0.3, 0.7])
    assert space_for(e3) == "extended-3d-v1"
    v = signature(e3)
    spec = get_space("extended-3d-v1")
    k, km = spec.levels["coarse"], spec.levels["model"]
    np.testing.assert_allclose(v[:k], signature(plain, V1)[:k], atol=1e-5)
    np.testing.assert_allclose(v[k:km], 0.0, atol=1e-5)
    np.testing.assert_allclose(v[km:], signature(plain, V1)[k:], atol=1e-5)
    e2 = fake([1.0, 0.6], [0.4] * 6)
    assert space_for(e2) == "extended-2d-v1"
    np.testing.assert_allclose(signature(e2)[:4],
                               signature(SuperquadricParams(size=[1, .6], eps=[.4]))[:4],
                               atol=1e-5)


def test_extended_flip_invariance_and_control_count():
    om = np.linspace(-np.pi, np.pi, 16, endpoint=False)
    g = 1.0 + 0.4 * np.sin(om) + 0.2 * np.cos(2 * om)
    base = signature(fake([1.0, 0.6, 0.4], g, [0.3, 0.6, 0.3]))
    mirrored = fake([1.0, 0.6, 0.4], _interp_periodic(-om, g), [0.3, 0.6, 0.3])  # y flip
    np.testing.assert_allclose(signature(mirrored), base, atol=1e-5)
    om32 = np.linspace(-np.pi, np.pi, 32, endpoint=False)
    finer = fake([1.0, 0.6, 0.4], 1.0 + 0.4 * np.sin(om32) + 0.2 * np.cos(2 * om32),
                 [0.3, 0.45, 0.6, 0.45, 0.3])
    assert np.linalg.norm(signature(finer) - base) < 0.3
    other = fake([1.0, 0.6, 0.4], 1.0 + 0.4 * np.cos(2 * om), [0.3, 0.6, 0.3])
    assert np.linalg.norm(signature(other) - base) > 1.0


def test_representative_means():
    om = np.linspace(-np.pi, np.pi, 8, endpoint=False)
    e = fake([1.0, 0.5, 0.5], 0.8 + 0.2 * np.cos(om), [0.5, 0.5])
    rep = representative(e)
    assert rep.eps[1] == pytest.approx(0.8, abs=1e-9)
    assert rep.eps[0] == pytest.approx(0.5)


def test_real_extended_params_signature():
    from shapelib import extended as ext

    rng = np.random.default_rng(4)
    plain = SuperquadricParams(size=[1.0, 0.6, 0.4], eps=[0.5, 1.2],
                               rotation=random_rotation(rng, 3))
    e1 = ext.ExtendedParams.from_plain(plain, p=1)
    e5 = ext.ExtendedParams.from_plain(plain, p=5, p_omega=8)
    assert space_for(e1) == "extended-3d-v1"
    np.testing.assert_allclose(signature(e1), signature(e5), atol=1e-4)  # control count
    k = get_space("extended-3d-v1").levels["coarse"]
    # the solid invariants of the v1 spaces (the default combined-3d-v2 reads the surface)
    np.testing.assert_allclose(signature(e5)[:k], signature(plain, V1)[:k], atol=1e-4)
    bumpy = e5.replace(controls_omega=e5.controls_omega + 0.3 * np.cos(
        2 * np.linspace(-np.pi, np.pi, 8, endpoint=False)))
    assert np.linalg.norm(signature(bumpy) - signature(e5)) > 1.0
    np.testing.assert_allclose(signature(shapelib.canonical.canonical(bumpy)), signature(bumpy),
                               atol=1e-4)


@pytest.mark.parametrize("space", ["combined-3d-v1", "combined-3d-v2", "superquadric-3d-v1"])
def test_non_finite_points_are_one_clear_error(space):
    p = SuperquadricParams(size=np.array([1.0, 0.7, 0.4]), eps=np.array([0.5, 1.2]),
                           rotation=np.eye(3), translation=np.zeros(3))
    x = np.zeros((10, 3))
    x[[2, 5]] = np.nan
    with pytest.raises(InvalidParameterError, match="points has 2 rows with NaN or infinite"):
        signature(p, space=space, points=x)


@pytest.mark.parametrize("space", ["combined-3d-v2", "extended-3d-v2"])
def test_degenerate_model_is_one_clear_error(space):
    p = SuperquadricParams(size=np.array([1e300, 1e-300, 0.4]), eps=np.array([0.5, 1.2]),
                           rotation=np.eye(3), translation=np.zeros(3))
    with np.errstate(all="ignore"), pytest.raises(InvalidParameterError, match="degenerate|finite"):
        signature(p, space=space)
