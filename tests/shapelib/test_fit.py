"""Tests of :func:`shapelib.fit`: recovery, invariances, determinism, the result contract and
bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import Phase, example, given, settings
from hypothesis import strategies as st

import shapelib
from shapelib import superquadric as sq
from shapelib.defaults import TOL
from shapelib.errors import InvalidParameterError, InvalidPointsError, ShapelibError
from shapelib.metrics import surface_distance

# derandomized (the same examples every run), no example database; no shrinking, which on a
# failure would refit dozens of clouds: the failing example is printed as generated
SETTINGS = settings(derandomize=True, max_examples=15, deadline=None, database=None,
                    phases=[Phase.explicit, Phase.generate])

sizes_3d = st.tuples(*[st.floats(0.3, 1.0)] * 3)
sizes_2d = st.tuples(*[st.floats(0.3, 1.0)] * 2)
exps = st.floats(0.25, 1.75)


def rel_error(params, truth) -> float:
    """Mean symmetric surface distance relative to the largest true semi-axis."""
    return surface_distance(params, truth, n=2000) / float(truth.size.max())


@pytest.fixture(scope="module")
def cloud():
    """A clean 3D cloud in a random pose, and its true model."""
    return shapelib.generate_with_truth(size=(0.9, 0.6, 0.4), eps=(0.6, 1.3), n=1500, seed=3)


@pytest.fixture(scope="module")
def result(cloud):
    return shapelib.fit(cloud[0], seed=5)


# ------------------------------------------------------------------------------------------
# recovery


@SETTINGS
@given(size=sizes_3d, e1=exps, e2=exps, n=st.integers(1000, 2000), seed=st.integers(0, 10**6))
def test_recovers_clean_shapes(size, e1, e2, n, seed) -> None:
    pts, truth = shapelib.generate_with_truth(size=size, eps=(e1, e2), n=n, seed=seed)
    res = shapelib.fit(pts, seed=0)
    assert rel_error(res.params, truth) < 0.01


@SETTINGS
@given(size=sizes_3d, e1=exps, e2=exps, n=st.integers(1000, 2000), seed=st.integers(0, 10**6))
def test_recovers_noisy_shapes(size, e1, e2, n, seed) -> None:
    pts, truth = shapelib.generate_with_truth(size=size, eps=(e1, e2), n=n, noise=0.01,
                                              seed=seed)
    res = shapelib.fit(pts, seed=0)
    assert rel_error(res.params, truth) < 0.01


@pytest.mark.parametrize("size, eps, n, seed", [
    # found by the hypothesis search above; both once landed in a neighbouring basin.
    # true z (e1) along the longest axis, the other two nearly equal, diamond-ish section
    ((0.4923785090201781, 0.4862047349986482, 0.6), (0.3448246101854351, 1.4955945842064797),
     1883, 1873),
    # three nearly equal sizes: every pi/4 turn is a start, and short probes misrank them
    ((0.3224833919238893, 0.3, 0.3224833919238893), (1.648121353353765, 0.832339287383137),
     1157, 1157),
])
def test_recovers_found_hard_cases(size, eps, n, seed) -> None:
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=n, noise=0.01, seed=seed)
    res = shapelib.fit(pts, seed=0)
    assert rel_error(res.params, truth) < 0.01


@SETTINGS
@given(size=sizes_2d, e=exps, n=st.integers(1000, 2000), seed=st.integers(0, 10**6))
def test_recovers_superellipses(size, e, n, seed) -> None:
    pts, truth = shapelib.generate_with_truth("superellipse", size=size, eps=(e,), n=n,
                                              seed=seed)
    res = shapelib.fit(pts, seed=0)
    assert res.model == "superellipse" and res.params.dim == 2
    assert rel_error(res.params, truth) < 0.01


@settings(SETTINGS, max_examples=6)
@given(size=sizes_3d, e1=exps, e2=exps, seed=st.integers(0, 10**6))
@example(size=(1.0, 1.0, 1.0), e1=1.0, e2=0.75, seed=0)  # found by shrinking: fails at 1e3
def test_scale_invariance(size, e1, e2, seed) -> None:
    pts, truth = shapelib.generate_with_truth(size=size, eps=(e1, e2), n=1200, seed=seed)
    base = shapelib.fit(pts, seed=0)
    for k in (1e-3, 1e3):
        res = shapelib.fit(pts * k, seed=0)
        np.testing.assert_allclose(res.params.eps, base.params.eps, atol=1e-3)
        # a1 <-> a2 (with a quarter turn about z) is the same surface: compare them as a pair
        got, ref = res.params.size, k * base.params.size
        np.testing.assert_allclose(np.sort(got[:2]), np.sort(ref[:2]), rtol=1e-3)
        assert got[2] == pytest.approx(ref[2], rel=1e-3)
        np.testing.assert_allclose(res.params.translation, k * base.params.translation,
                                   atol=1e-3 * k * float(truth.size.max()))
        assert surface_distance(res.params, truth.replace(
            size=k * truth.size, translation=k * truth.translation), n=1000) < 0.01 * k * max(size)


def test_huge_coordinates_fit() -> None:
    # coordinates ~1e12 spread over ~1e11: the fitter normalises, nothing overflows
    pts, truth = shapelib.generate_with_truth(size=(1.0, 0.7, 0.5), eps=(0.5, 1.5), n=1500,
                                              seed=8)
    k, off = 1e11, np.array([1e12, -2e12, 3e12])
    res = shapelib.fit(pts * k + off, seed=0)
    big = truth.replace(size=truth.size * k, translation=truth.translation * k + off)
    assert np.all(np.isfinite(res.params.size))
    assert surface_distance(res.params, big, n=1000) / (k * 1.0) < 0.01


def test_single_start_lm_can_land_in_a_local_minimum_that_multistart_escapes() -> None:
    # a half-cut partial view: the moment start's centre is the visible part's centroid, and
    # LM from it settles in a wrong basin (this sample: 5% off); multistart tries the
    # partial-view centres
    rng = np.random.default_rng(2026)
    for _ in range(9):  # the benchmark's ninth shape
        size, eps = rng.uniform(0.3, 1.0, 3), rng.uniform(0.2, 1.8, 2)
    pts, truth = shapelib.generate_with_truth(size=size, eps=eps, n=1500, seed=1008,
                                              partial=True, noise=0.01)
    single = shapelib.fit(pts, multistart=False, seed=0)
    multi = shapelib.fit(pts, seed=0)
    assert rel_error(single.params, truth) > 0.02
    assert rel_error(multi.params, truth) < 0.01
    assert multi.eof < 0.5 * single.eof


def test_exponents_on_their_bound_converge() -> None:
    # the optimum of a box-like cloud has an exponent on TOL.eps_min; the LM holds parameters
    # on a bound whose descent points out of the box (active set) instead of crawling along it
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 1.4, 1.0))
    pts = trimesh.sample.sample_surface_even(box, 1500, seed=3)[0]
    res = shapelib.fit(pts, seed=0, robust=False, eof="eof3")
    assert res.success, res.message
    assert np.isclose(res.params.eps.min(), TOL.eps_min)


def test_same_seed_gives_identical_params(cloud) -> None:
    a = shapelib.fit(cloud[0], seed=11)
    b = shapelib.fit(cloud[0].copy(), seed=11)
    for field in ("size", "eps", "rotation", "translation"):
        np.testing.assert_array_equal(getattr(a.params, field), getattr(b.params, field))
    assert a.eof == b.eof and a.nfev == b.nfev
    np.testing.assert_array_equal(a.weights, b.weights)


def test_fit_does_not_modify_its_input(cloud) -> None:
    pts = cloud[0].copy()
    shapelib.fit(pts, seed=0)
    np.testing.assert_array_equal(pts, cloud[0])


def test_result_fields(result, cloud) -> None:
    pts = cloud[0]
    p = result.params
    assert isinstance(p, shapelib.SuperquadricParams)
    assert p.size.shape == (3,) and p.eps.shape == (2,)
    assert p.rotation.shape == (3, 3) and p.translation.shape == (3,)
    np.testing.assert_allclose(p.rotation.T @ p.rotation, np.eye(3), atol=1e-10)
    assert np.linalg.det(p.rotation) == pytest.approx(1.0)
    assert result.model == "superquadric" and result.dim == 3
    assert result.eof_name == "eof3"
    assert isinstance(result.eof, float) and 0 <= result.eof < 1e-3
    assert isinstance(result.success, bool) and result.success
    assert isinstance(result.message, str) and result.message
    assert isinstance(result.nfev, int) and result.nfev > 0
    assert isinstance(result.runtime_s, float) and result.runtime_s > 0
    assert result.inliers.shape == (len(pts),) and result.inliers.dtype == bool
    assert result.inliers.all()  # clean data
    assert result.weights.shape == (len(pts),)
    assert result.n_points == len(pts)
    assert result.volume == pytest.approx(sq.volume(p))
    # the reported EOF is the EOF of the reported parameters on the input points
    from shapelib.eof import eof_value

    assert result.eof == pytest.approx(eof_value(p, pts, "eof3"), rel=1e-9)


def test_result_is_frozen(result) -> None:
    with pytest.raises(AttributeError):
        result.eof = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        result.params.size[0] = 1.0
    with pytest.raises(ValueError):
        result.inliers[0] = False


def test_to_dict_is_json_and_has_the_contract_keys(result) -> None:
    d = result.to_dict()
    for key in ("model", "dim", "params", "eof", "volume", "n_points", "runtime_s", "config"):
        assert key in d
    assert set(d["params"]) == {"size", "eps", "rotation", "translation"}
    assert d["model"] == "superquadric" and d["dim"] == 3 and d["n_points"] == result.n_points
    assert d["config"]["seed"] == 5
    assert {"shapelib", "numpy", "scipy", "git_revision", "platform", "kernels"} <= set(
        d["provenance"])
    assert d["provenance"]["shapelib"] == shapelib.__version__
    assert "versions" not in d["config"] and d["fit_kwargs"]["eof"] is None
    back = json.loads(json.dumps(d))  # plain JSON types only (no numpy scalars or arrays)
    assert back == d
    np.testing.assert_allclose(back["params"]["size"], result.params.size)
    again = shapelib.SuperquadricParams.from_dict(back["params"])
    np.testing.assert_array_equal(again.rotation, result.params.rotation)


def test_fit_kwargs_reproduce_the_fit(cloud) -> None:
    res = shapelib.fit(cloud[0], seed=4, eof="radial", robust=False, max_nfev=50)
    kw = res.fit_kwargs
    assert "versions" not in kw and kw["seed"] == 4 and kw["eof"] == "radial"
    again = shapelib.fit(cloud[0], **kw)
    np.testing.assert_array_equal(again.params.size, res.params.size)
    np.testing.assert_array_equal(again.params.rotation, res.params.rotation)
    assert again.config == res.config


@pytest.mark.parametrize("eof", ["eof1", "eof2", "eof3", "radial"])
def test_every_eof_recovers_a_clean_shape(cloud, eof) -> None:
    pts, truth = cloud
    res = shapelib.fit(pts, eof=eof, seed=0)
    assert res.eof_name == eof
    assert rel_error(res.params, truth) < 0.01


# ------------------------------------------------------------------------------------------
# GA and hybrid


GA_OPTS = {"population": 24, "generations": 25}


def test_ga_and_hybrid_run_and_hybrid_is_at_least_as_good(cloud) -> None:
    pts, truth = cloud
    ga = shapelib.fit(pts, optimizer="ga", seed=1, **GA_OPTS)
    hy = shapelib.fit(pts, optimizer="hybrid", seed=1, **GA_OPTS)
    assert ga.config["optimizer"] == "ga" and hy.config["optimizer"] == "hybrid"
    assert ga.config["population"] == 24
    assert ga.message.startswith("GA") and hy.message.startswith("GA, then LM")
    assert np.isfinite(ga.eof) and np.isfinite(hy.eof)
    assert hy.eof <= ga.eof
    assert rel_error(hy.params, truth) <= rel_error(ga.params, truth) + 1e-4
    # the GA is seeded: the same seed gives the same individual
    again = shapelib.fit(pts, optimizer="ga", seed=1, **GA_OPTS)
    np.testing.assert_array_equal(again.params.size, ga.params.size)


def test_ga_in_2d_runs() -> None:
    pts, _ = shapelib.generate_with_truth("superellipse", size=(1.0, 0.5), eps=(0.7,), n=500,
                                          seed=2)
    res = shapelib.fit(pts, optimizer="hybrid", seed=0, **GA_OPTS)
    assert res.model == "superellipse" and np.isfinite(res.eof)


# ------------------------------------------------------------------------------------------
# bad input


def _one_line_error(exc_type, fn, *args, **kwargs) -> str:
    with pytest.raises(exc_type) as info:
        fn(*args, **kwargs)
    assert isinstance(info.value, ShapelibError)
    msg = str(info.value)
    assert msg and "\n" not in msg
    return msg.lower()


def _rng_cloud(n: int, d: int = 3, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, d))


@pytest.mark.parametrize(
    ("points", "words"),
    [
        (np.empty((0, 3)), ["empty"]),
        (np.empty((0,)), ["empty"]),
        ([], ["empty"]),
        (_rng_cloud(21), ["at least", "22"]),  # 11 parameters, 2 points each
        (_rng_cloud(11, 2), ["at least", "12"]),
        (np.where(np.arange(300)[:, None] == 17, np.nan, _rng_cloud(300)), ["nan", "row 17"]),
        (np.where(np.arange(300)[:, None] == 5, np.inf, _rng_cloud(300)), ["inf"]),
        (np.ones((100, 3)), ["identical"]),
        (np.ones((100, 2)) * 3.0, ["identical"]),
        (np.outer(np.linspace(-1, 1, 100), [1.0, 2.0, 3.0]) + 5.0, ["collinear"]),
        (np.outer(np.linspace(-1, 1, 100), [1.0, 2.0]), ["collinear"]),
        (np.c_[_rng_cloud(100, 2), np.zeros(100)] @ np.linalg.qr(_rng_cloud(3, 3))[0],
         ["coplanar", "2d", "superellipse"]),
        (_rng_cloud(100, 4), ["shape"]),
        (_rng_cloud(100, 1), ["shape"]),
        (np.zeros((10, 10, 3)), ["shape"]),
        ("not points", ["array"]),
        ([[0.0, 1.0, 2.0]] * 30 + [[1.0, 2.0]], ["rectangular"]),
    ],
    ids=["empty", "empty-1d", "empty-list", "few-3d", "few-2d", "nan", "inf", "identical-3d",
         "identical-2d", "collinear-3d", "collinear-2d", "coplanar", "4-columns", "1-column",
         "3d-array", "string", "ragged"],
)
def test_bad_points_raise_one_clean_line(points, words) -> None:
    msg = _one_line_error(InvalidPointsError, shapelib.fit, points)
    for w in words:
        assert w in msg, msg


def test_bad_options_raise_one_clean_line(cloud) -> None:
    pts = cloud[0]
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, model="superellipse")
    assert "superellipse" in msg and "(n, 2)" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, model="cube")
    assert "model" in msg and "cube" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, eof="eof9")
    assert "eof" in msg and "eof9" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, optimizer="adam")
    assert "optimizer" in msg and "adam" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, robust="maybe")
    assert "robust" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, max_nfev=0)
    assert "max_nfev" in msg
    msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, population_size=3)
    assert "population_size" in msg
    for seed in ("1", 1.5, None, True):
        msg = _one_line_error(InvalidParameterError, shapelib.fit, pts, seed=seed)
        assert "seed" in msg


def test_numpy_integer_seed_is_accepted(cloud) -> None:
    a = shapelib.fit(cloud[0], seed=np.int64(3))
    b = shapelib.fit(cloud[0], seed=3)
    np.testing.assert_array_equal(a.params.size, b.params.size)
    json.dumps(a.to_dict())


@pytest.mark.parametrize("seed", [9, 14, 28, 39])
def test_a_rotated_open_scan_fits_to_the_same_shape(seed) -> None:
    # half-cut noisy views: several basins of nearly equal EOF, where the fit used to depend on
    # the input's pose (seed 39: 11% apart); now it runs in the cloud's own principal axes
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    size, eps = rng.uniform(0.3, 1, 3), rng.uniform(0.2, 1.8, 2)
    pts, _ = shapelib.generate_with_truth(size=size, eps=eps, n=2000, noise=0.01, partial=True,
                                          seed=seed)
    q = Rotation.random(random_state=seed + 100).as_matrix()
    a, b = shapelib.fit(pts, seed=0), shapelib.fit(pts @ q.T, seed=0)
    back = b.params.replace(rotation=q.T @ b.params.rotation,
                            translation=q.T @ b.params.translation)
    assert surface_distance(a.params, back, n=1000) < 1e-3 * size.max()
    assert b.eof == pytest.approx(a.eof, rel=1e-6)


def test_a_rotated_2d_outline_fits_to_the_same_shape() -> None:
    pts, _ = shapelib.generate_with_truth("superellipse", size=(0.9, 0.5), eps=(0.4,), n=500,
                                          noise=0.01, partial=True, seed=4)
    c, s = np.cos(2.0), np.sin(2.0)
    q = np.array([[c, -s], [s, c]])
    a, b = shapelib.fit(pts, seed=0), shapelib.fit(pts @ q.T, seed=0)
    back = b.params.replace(rotation=q.T @ b.params.rotation,
                            translation=q.T @ b.params.translation)
    assert surface_distance(a.params, back, n=1000) < 1e-3


def test_distinct_drops_copies_of_earlier_candidates_and_keeps_the_order():
    from shapelib.eof import pack_theta
    from shapelib.fit_starts import distinct as _distinct
    from shapelib.params import SuperquadricParams
    from shapelib.rotation import exp_so3

    rot = exp_so3(np.array([0.3, -0.2, 0.5]))
    flip = rot @ np.diag([-1.0, -1.0, 1.0])  # the same surface: an axis-pair sign flip

    def cand(size, r, t=(0.0, 0.0, 0.0), eps=(0.5, 1.2)):
        return SuperquadricParams(size=size, eps=eps, rotation=r, translation=t)

    cands = [cand((0.9, 0.6, 0.4), rot),              # 0
             cand((0.9, 0.6, 0.4), flip),             # 1: copy of 0 (sign flip)
             cand((0.9, 0.6, 0.405), rot),            # 2: copy of 0 (within tol)
             cand((0.9, 0.6, 0.5), rot),              # 3: another size
             cand((0.9, 0.6, 0.4), exp_so3(np.array([0.3, -0.2, 0.9]))),  # 4: another turn
             cand((0.9, 0.6, 0.4), rot, t=(0.1, 0, 0))]                    # 5: moved
    r0s = np.stack([c.rotation for c in cands])
    th = np.stack([pack_theta(c, r0) for c, r0 in zip(cands, r0s, strict=True)])
    assert _distinct(th, r0s, np.arange(6), 3).tolist() == [0, 3, 4, 5]
    # the better-ranked copy stays: with 2 ranked first, 0 and 1 are its copies
    assert _distinct(th, r0s, np.array([2, 0, 1, 3, 4, 5]), 3).tolist() == [2, 3, 4, 5]
