"""The compiled kernels (shapelib._kernels) against the numpy reference implementation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shapelib import _kernels as K
from shapelib.eof import EOF_NAMES, Problem
from shapelib.extended import ExtendedParams, generate_extended
from shapelib.fit_extended import ExtendedProblem, ext_eof_value, polish_ext
from shapelib.lm import lm_probe, lm_probe_batch, lm_problem, lm_starts
from shapelib.params import SuperquadricParams
from shapelib.rotation import exp_so3, rot2d
from shapelib.superquadric import radial_distance


def _case(seed: int, dim: int, eof: str, n: int = 300, weighted: bool = True):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, dim)) * rng.uniform(0.2, 3.0)
    n_par = 11 if dim == 3 else 6
    theta = rng.normal(size=n_par) * 0.4
    ne = 2 if dim == 3 else 1
    theta[dim:dim + ne] = rng.uniform(0.1, 1.9, ne)
    r0 = exp_so3(rng.normal(size=3)) if dim == 3 else np.eye(3)
    sw = rng.uniform(0.0, 1.0, n) if weighted else None
    return Problem(x=x, eof=eof, r0=r0, sqrt_w=sw), theta


def test_vexp_vlog_match_libm_over_their_range():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.uniform(-700, 700, 20000), rng.uniform(-1, 1, 20000), [0.0]])
    out = np.empty_like(v)
    K.vexp_array(v, out)
    np.testing.assert_allclose(out, np.exp(v), rtol=4e-15, atol=0)
    w = np.concatenate([np.exp(rng.uniform(-700, 700, 20000)), rng.uniform(0.5, 2.0, 20000),
                        [1.0, 1e-12, 2.0 ** 0.5]])
    got = np.empty_like(w)
    K.vlog_array(w, got)
    ref = np.log(w)
    assert np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1.0)) < 4e-15


def test_vexp_clamps_instead_of_overflowing():
    out = np.empty(2)
    K.vexp_array(np.array([-1e4, 1e4]), out)
    assert np.all(np.isfinite(out)) and out[0] > 0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dim=st.sampled_from([2, 3]),
       eof=st.sampled_from(EOF_NAMES), weighted=st.booleans())
def test_kernel_residuals_and_jacobian_match_numpy(seed, dim, eof, weighted):
    prob, theta = _case(seed, dim, eof, weighted=weighted)
    r_ref, j_ref = prob.evaluate_numpy(theta)
    r, j = prob.evaluate(theta)
    scale_r = max(np.abs(r_ref).max(), 1e-300)
    np.testing.assert_allclose(r, r_ref, rtol=1e-11, atol=1e-12 * scale_r)
    np.testing.assert_allclose(j, j_ref, rtol=1e-9, atol=1e-10 * max(np.abs(j_ref).max(), 1e-300))
    r2, j2 = prob.evaluate(theta, jacobian=False)
    np.testing.assert_array_equal(r2, r)
    assert j2.shape == (0, prob.n)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dim=st.sampled_from([2, 3]),
       eof=st.sampled_from(EOF_NAMES))
def test_normal_equations_match_dense_products(seed, dim, eof):
    prob, theta = _case(seed, dim, eof, n=700)
    r, j = prob.evaluate_numpy(theta)
    jtj = np.empty((prob.n, prob.n))
    g = np.empty(prob.n)
    cost = K.normal_equations(prob.xt, prob.sw, theta, prob.r0, prob.code, jtj, g)
    np.testing.assert_allclose(cost, r @ r, rtol=1e-11)
    ref = j.T @ j
    np.testing.assert_allclose(jtj, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())
    np.testing.assert_allclose(g, j.T @ r, rtol=1e-9, atol=1e-11 * np.abs(j.T @ r).max())
    np.testing.assert_array_equal(jtj, jtj.T)


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_marquardt_follows_the_numpy_loop(dim, monkeypatch):
    prob, theta = _case(3, dim, "eof2", n=400, weighted=False)
    lo = np.full(prob.n, -1e6)
    hi = np.full(prob.n, 1e6)
    sl = prob.i_eps
    lo[sl], hi[sl] = 0.1, 1.9
    th_k, c_k, n_k = lm_problem(prob, theta, lo, hi, iters=8, rtol=1e-12)
    th_n, c_n, n_n = lm_probe(prob.evaluate_numpy, theta, lo, hi, iters=8, rtol=1e-12)
    assert n_k == n_n
    np.testing.assert_allclose(c_k, c_n, rtol=1e-8)
    np.testing.assert_allclose(th_k, th_n, rtol=1e-6, atol=1e-8)
    # the batched form, K starts at once
    thetas = np.stack([theta, theta + 0.05, theta - 0.05])
    thetas[:, sl] = np.clip(thetas[:, sl], 0.1, 1.9)
    r0s = np.stack([prob.r0] * 3) if dim == 3 else None
    tk, ck, _ = lm_starts(prob.x, "eof2", thetas, r0s, lo, hi, iters=4)
    from functools import partial

    from shapelib.eof import evaluate_batch

    tn, cn, _ = lm_probe_batch(partial(evaluate_batch, prob.x, "eof2", r0s=r0s), thetas, lo,
                               hi, iters=4)
    np.testing.assert_allclose(ck, cn, rtol=1e-8)
    np.testing.assert_allclose(tk, tn, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("dim,eof,weighted", [(2, "eof2", True), (3, "eof3", True),
                                              (3, "radial", False)])
def test_compiled_marquardt_follows_the_numpy_loop_through_rejected_steps(dim, eof, weighted):
    """The compiled loop folds a candidate's normal equations only when it keeps the step:
    after a rejected step it must solve again with the current point's, as numpy does."""
    prob, theta = _case(5, dim, eof, n=300, weighted=weighted)
    lo = np.full(prob.n, -1e6)
    hi = np.full(prob.n, 1e6)
    sl = prob.i_eps
    lo[sl], hi[sl] = 0.1, 1.9
    costs: list[float] = []

    def recording(t):
        r, j = prob.evaluate_numpy(t)
        costs.append(float(r @ r))
        return r, j

    # undamped Gauss-Newton steps from a poor start overshoot: some are rejected
    th_n, c_n, n_n = lm_probe(recording, theta, lo, hi, iters=15, lam0=1e-9, rtol=1e-12)
    best = np.minimum.accumulate(costs)
    rejected = [i for i in range(1, len(costs)) if not costs[i] < best[i - 1]]
    assert rejected and rejected[0] < len(costs) - 1  # a rejection, and steps after it
    th_k, c_k, n_k = lm_problem(prob, theta, lo, hi, iters=15, lam0=1e-9, rtol=1e-12)
    assert n_k == n_n
    np.testing.assert_allclose(c_k, c_n, rtol=1e-8)
    np.testing.assert_allclose(th_k, th_n, rtol=1e-6, atol=1e-8)


def test_batch_costs_match_single_evaluations():
    prob, theta = _case(5, 3, "eof3", n=250, weighted=False)
    rng = np.random.default_rng(1)
    pop = theta + 0.1 * rng.normal(size=(16, prob.n))
    out = np.empty(16)
    K.costs(prob.xt, pop, prob.r0, prob.code, out)
    ref = [float(r @ r) for r in (prob.evaluate_numpy(t, jacobian=False)[0] for t in pop)]
    np.testing.assert_allclose(out, ref, rtol=1e-11)


@pytest.mark.parametrize("dim", [2, 3])
def test_radial_distance_kernel_matches_numpy(dim, monkeypatch):
    rng = np.random.default_rng(dim)
    if dim == 3:
        p = SuperquadricParams(size=[0.4, 0.9, 1.3], eps=[0.2, 1.7],
                               rotation=exp_so3(rng.normal(size=3)), translation=[1, -2, 0.5])
    else:
        p = SuperquadricParams(size=[0.4, 0.9], eps=[1.7], rotation=rot2d(2.0),
                               translation=[1, -2])
    x = rng.normal(size=(400, dim)) * 2
    got = radial_distance(p, x)
    monkeypatch.setenv("SHAPELIB_KERNELS", "numpy")
    assert not K.enabled()
    ref = radial_distance(p, x)
    np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-13)


def test_switching_kernels_off_gives_the_same_fit(monkeypatch):
    import shapelib

    pts = shapelib.generate(size=[0.5, 0.8, 1.0], eps=[0.6, 1.3], n=800, noise=0.005,
                            pose="random", seed=4)
    a = shapelib.fit(pts, seed=0)
    monkeypatch.setenv("SHAPELIB_KERNELS", "numpy")
    b = shapelib.fit(pts, seed=0)
    np.testing.assert_allclose(a.params.size, b.params.size, rtol=1e-5)
    np.testing.assert_allclose(a.params.eps, b.params.eps, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.params.translation, b.params.translation, atol=1e-6)


def test_fits_use_only_the_kernel_signatures_warmup_compiles():
    # A new argument type (a read-only array, another layout) makes numba compile another
    # specialisation on first use: ~10 s inside somebody's first fit on a fresh install.
    import numba

    import shapelib
    from shapelib import _kernels

    if not _kernels.enabled():
        pytest.skip("numba kernels off")
    shapelib.warmup()
    import importlib
    import pkgutil

    disp = {}  # every compiled function of every kernel module, entry point or not
    for info in pkgutil.iter_modules(_kernels.__path__):
        mod = importlib.import_module(f"{_kernels.__name__}.{info.name}")
        disp.update({f"{info.name}.{k}": v for k, v in vars(mod).items()
                     if isinstance(v, numba.core.registry.CPUDispatcher)})
    before = {k: set(v.signatures) for k, v in disp.items()}
    rng = np.random.default_rng(5)
    for kw in ({}, {"noise": 0.01, "outliers": 0.2}, {"noise": 0.01, "partial": True}):
        pts = shapelib.generate(size=rng.uniform(0.3, 1, 3), eps=rng.uniform(0.2, 1.8, 2),
                                n=800, seed=1, **kw)
        _ = shapelib.fit(pts).signature
    rng = np.random.default_rng(2026)
    for i in range(20):  # 2D: some probes come down to a single start (the read-only case)
        shapelib.fit(shapelib.generate("superellipse", size=rng.uniform(0.3, 1, 2),
                                       eps=rng.uniform(0.2, 1.8, 1), n=500, noise=0.01,
                                       seed=1000 + i))
    for i, kw in enumerate(({"size": [0.9, 0.6, 0.5]}, {"size": [1.0, 0.6]})):  # extended
        pts, _ = generate_extended(n=600, noise=0.01, seed=i, **kw)
        for eof in (None, "eof2", "radial"):
            w = (np.ones(len(pts)), None)[i]
            _ = shapelib.fit(pts, model="extended", eof=eof, control_points=(1, 3)).signature
            ext_eof_value(shapelib.fit(pts, model="extended", control_points=2).params, pts,
                          eof or ("eof3" if len(kw["size"]) == 3 else "orthogonal"), w)
    new = {k: set(v.signatures) - before[k] for k, v in disp.items()}
    assert not any(new.values()), new


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]),
       kind=st.sampled_from(["general", "flat", "line", "point", "sphere"]))
def test_plane_variance_kernel_matches_lapack(seed, dim, kind):
    # the smallest covariance eigenvalue of each neighbourhood, closed form against eigvalsh
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(40, dim)) * rng.uniform(0.01, 100.0)
    if kind == "flat":      # a plane (line in 2D) with a little noise
        x[:, -1] *= 1e-3
    elif kind == "line":    # every point on one line: two zero eigenvalues in 3D
        x = np.outer(rng.normal(size=40), rng.normal(size=dim))
    elif kind == "point":   # identical points
        x = np.tile(rng.normal(size=dim), (40, 1))
    elif kind == "sphere":  # isotropic neighbourhoods (near-equal eigenvalues)
        x = rng.normal(size=(40, dim))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
    nb = np.stack([rng.choice(40, 12, replace=False) for _ in range(25)]).astype(np.intp)
    got = np.empty(len(nb))
    K.plane_variance(np.ascontiguousarray(x), nb, got)
    nbr = x[nb] - x[nb].mean(axis=1, keepdims=True)
    cov = (nbr.transpose(0, 2, 1) @ nbr) / nb.shape[1]
    ref = np.linalg.eigvalsh(cov)[:, 0]
    scale = np.linalg.eigvalsh(cov)[:, -1]  # rounding is relative to the largest eigenvalue
    # the documented accuracy: rounding, but half the digits at the cubic's double root
    # (3D neighbours on a line: the two smallest eigenvalues both zero)
    rel = 1e-7 if (kind == "line" and dim == 3) else 1e-12
    floor = 1e-28 * float(np.max(x * x))  # identical points: the mean's rounding, squared
    np.testing.assert_allclose(got, ref, rtol=0, atol=max(rel * float(scale.max()), floor))


def test_local_noise_same_with_kernels_off(monkeypatch):
    from scipy.spatial import cKDTree  # noqa: F401  (the estimate's neighbour search)

    from shapelib.fit_noise import local_noise
    from shapelib.superquadric import sample_surface

    p = SuperquadricParams(size=[0.9, 0.6, 0.4], eps=[0.5, 1.2], rotation=np.eye(3),
                           translation=np.zeros(3))
    x = sample_surface(p, 2000, seed=1) + np.random.default_rng(1).normal(0, 0.01, (2000, 3))
    fast = local_noise(x, np.random.default_rng(3))
    monkeypatch.setenv("SHAPELIB_KERNELS", "numpy")
    slow = local_noise(x, np.random.default_rng(3))
    assert fast == pytest.approx(slow, rel=1e-9)
    assert 0.005 < fast < 0.02  # the planes' spread: about the 1% noise added


@pytest.mark.parametrize("bad", [-1, 40])
def test_plane_variance_refuses_indices_outside_the_points(bad):
    from shapelib.fit_noise import _plane_variance

    x = np.random.default_rng(0).normal(size=(40, 3))
    nb = np.tile(np.arange(12), (3, 1))
    nb[1, 5] = bad
    with pytest.raises(IndexError, match="neighbour indices"):
        _plane_variance(x, nb)


def _ext_case(seed: int, dim: int, eof: str, p: int, weighted: bool, n: int = 250):
    """An extended problem on noisy samples of a random model, and a nearby parameter vector."""
    rng = np.random.default_rng(seed)
    if dim == 3:
        pts, truth = generate_extended(size=rng.uniform(0.4, 1.0, 3),
                                       controls_eta=rng.uniform(0.3, 1.7, 3),
                                       controls_omega=rng.uniform(0.3, 1.7, 4), n=n,
                                       noise=0.03, seed=seed)
        start = truth.with_controls(p, p + 1)
        counts: tuple[int, ...] = (p, p + 1)
        r0 = truth.rotation @ exp_so3(rng.normal(size=3) * 0.2)
    else:
        pts, truth = generate_extended(size=rng.uniform(0.4, 1.0, 2),
                                       controls=rng.uniform(0.3, 1.7, 4), n=n, noise=0.03,
                                       seed=seed)
        start, counts, r0 = truth.with_controls(p), (p,), np.eye(3)
    sw = rng.uniform(0.1, 1.0, n) if weighted else None
    prob = ExtendedProblem(x=pts, eof=eof, counts=counts, r0=r0, sqrt_w=sw)
    theta = prob.pack(start)
    theta[:dim] += rng.normal(size=dim) * 0.1  # sizes and pose off the truth
    theta[-dim:] += rng.normal(size=dim) * 0.05
    return prob, theta


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dim=st.sampled_from([2, 3]),
       eof=st.sampled_from([*EOF_NAMES, "orthogonal"]), p=st.integers(1, 7),
       weighted=st.booleans())
def test_extended_kernel_residuals_and_jacobian_match_numpy(seed, dim, eof, p, weighted):
    if eof == "orthogonal" and dim == 3:
        eof = "eof3"
    prob, theta = _ext_case(seed, dim, eof, p, weighted)
    r_ref, j_ref = prob.evaluate_numpy(theta)
    r, j = prob.evaluate(theta)
    assert j.shape == j_ref.shape == (len(prob.x), prob.n)
    np.testing.assert_allclose(r, r_ref, rtol=1e-11, atol=1e-12 * np.abs(r_ref).max())
    # column by column: each relative to its own scale (sizes, controls, pose differ a lot)
    scale = np.maximum(np.abs(j_ref).max(axis=0), 1e-300)
    np.testing.assert_allclose(j / scale, j_ref / scale, rtol=0, atol=1e-9)
    r2, j2 = prob.evaluate(theta, jacobian=False)
    np.testing.assert_array_equal(r2, r)
    assert j2.shape == (0, prob.n)


@pytest.mark.parametrize(("dim", "eof"), [(3, "eof3"), (3, "radial"), (2, "orthogonal"),
                                          (2, "eof2")])
def test_compiled_extended_polish_reaches_the_scipy_minimum(dim, eof, monkeypatch):
    # the compiled Marquardt loop (with its active set on the bounds) against scipy's trf
    prob, theta = _ext_case(11, dim, eof, 4, weighted=False, n=400)
    th_k, nfev_k, ok_k, _ = polish_ext(prob, theta, 200)
    monkeypatch.setenv("SHAPELIB_KERNELS", "numpy")
    th_s, _, ok_s, _ = polish_ext(prob, theta, 200)
    c_k, c_s = prob.cost(th_k), prob.cost(th_s)
    assert ok_k and ok_s and nfev_k < 200
    assert c_k <= c_s * (1 + 1e-6)
    assert c_s <= c_k * (1 + 1e-3)  # same minimum: neither lands far above the other
    np.testing.assert_allclose(th_k, th_s, rtol=0, atol=2e-3)


def test_compiled_extended_polish_holds_parameters_on_their_bounds():
    # controls driven onto TOL.eps_min: the active set keeps them there and the rest converges
    from shapelib.defaults import TOL

    truth = ExtendedParams(size=[1.0, 0.6], controls=[TOL.eps_min, 1.0, TOL.eps_min, 1.4])
    pts = truth.sample_surface(300, seed=2)
    prob = ExtendedProblem(x=pts, eof="orthogonal", counts=(4,))
    theta = prob.pack(truth.replace(controls=[0.3, 1.1, 0.3, 1.2], size=[1.05, 0.55]))
    th, nfev, ok, _ = polish_ext(prob, theta, 200)
    assert ok and nfev < 100
    assert prob.cost(th) < 1e-12 * len(pts)
    np.testing.assert_allclose(th[2:6], truth.controls, atol=1e-5)


def test_switching_kernels_off_gives_the_same_extended_fit(monkeypatch):
    import shapelib

    pts, _ = generate_extended(size=[1.0, 0.5], controls=[0.4, 1.5, 0.8, 1.2], n=300,
                               noise=0.005, pose="random", seed=3)
    a = shapelib.fit(pts, model="extended", control_points=(1, 6), seed=0)
    monkeypatch.setenv("SHAPELIB_KERNELS", "numpy")
    b = shapelib.fit(pts, model="extended", control_points=(1, 6), seed=0)
    assert a.metrics["control_points"] == b.metrics["control_points"]
    assert a.eof == pytest.approx(b.eof, rel=1e-3)
    # the same curve (possibly in the other, quarter-turned frame): compare the geometry
    np.testing.assert_allclose(a.params.translation, b.params.translation, atol=1e-4)
    np.testing.assert_allclose(a.params.radial_distance(pts), b.params.radial_distance(pts),
                               atol=1e-4)



@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), grid=st.sampled_from([16, 40, 512]))
def test_blocked_nearest_vertex_search_is_the_brute_force_argmin(seed, grid):
    # the 2D foot search's first stage: runs of vertices behind bounding circles must find
    # exactly the nearest grid vertex (the lowest index on a tie), whatever the shape
    from shapelib._kernels.contour import _BLOCK, _blocks, _nearest
    from shapelib.contour import curve_points

    rng = np.random.default_rng(seed)
    size = rng.uniform(0.05, 2.0, 2)
    ctrl = rng.uniform(0.1, 1.9, rng.integers(1, 8))
    tg = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    v = curve_points(size, ctrl, tg).s
    vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    nb = -(-grid // _BLOCK)
    cx, cy, rad, lb = (np.empty(nb) for _ in range(4))
    _blocks(vx, vy, cx, cy, rad)
    # points near the curve, far from it, at the centre and on vertices (ties of neighbours)
    p = np.vstack([v[rng.integers(0, grid, 30)] + rng.normal(0, 0.05, (30, 2)),
                   rng.normal(0, 3.0, (30, 2)), [[0.0, 0.0]], v[rng.integers(0, grid, 5)]])
    for px, py in p:
        d2 = (vx - px) ** 2 + (vy - py) ** 2
        k0 = int(rng.integers(0, grid))  # any starting vertex: it only sets the first bound
        assert _nearest(px, py, vx, vy, cx, cy, rad, lb, k0) == int(np.argmin(d2))


def test_stale_kernel_cache_is_dropped_when_any_kernel_source_changes(tmp_path):
    # numba checks a cached entry point against its own file only; the digest over every
    # kernel source drops machine code compiled from another version of a helper module
    from shapelib._kernels._jit import _STAMP, drop_stale_cache, sources_digest

    cached = [tmp_path / "extended.ext_residuals_jacobian-32.py311.nbi",
              tmp_path / "extended.ext_residuals_jacobian-32.py311.1.nbc"]
    for f in cached:
        f.write_bytes(b"old machine code")
    (tmp_path / "contour.cpython-311.pyc").write_bytes(b"bytecode")
    (tmp_path / _STAMP).write_text("digest of other kernel sources\n")
    assert drop_stale_cache(str(tmp_path))
    assert not any(f.exists() for f in cached)
    assert (tmp_path / "contour.cpython-311.pyc").exists()  # only numba's files go
    assert (tmp_path / _STAMP).read_text().strip() == sources_digest()
    # up to date: the cache is kept
    cached[0].write_bytes(b"new machine code")
    assert not drop_stale_cache(str(tmp_path))
    assert cached[0].exists()
