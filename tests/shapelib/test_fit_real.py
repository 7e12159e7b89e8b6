"""The default fit on real shapes: it converges, and it is a continuous function of the data."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import shapelib
from shapelib.metrics import surface_distance
from shapelib.signature import coarse, signature

SPACE = "superquadric-3d-v1"


def _posed(x: np.ndarray, rng: np.random.Generator, noise: float) -> tuple[np.ndarray, tuple]:
    """``x`` turned, scaled, shifted and noised; returns the cloud and (R, s, t)."""
    c = x.mean(axis=0)
    rms = float(np.sqrt(np.mean(np.sum((x - c) ** 2, axis=1))))
    y = x + rng.normal(0.0, noise * rms, x.shape)
    rot = Rotation.random(rng=rng).as_matrix()
    s = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
    t = rng.normal(0.0, 5.0 * s * rms, 3)
    return s * (y - c) @ rot.T + t, (rot, s, t, c)


def _unposed(params: shapelib.SuperquadricParams, pose: tuple) -> shapelib.SuperquadricParams:
    rot, s, t, c = pose
    return params.replace(size=params.size / s, rotation=rot.T @ params.rotation,
                          translation=(params.translation - t) @ rot / s + c)


@settings(max_examples=12, deadline=None)
@given(a=st.tuples(*[st.floats(0.35, 1.0)] * 3), e=st.tuples(*[st.floats(0.25, 1.75)] * 2),
       seed=st.integers(0, 2**16))
def test_refit_of_a_perturbed_resample_gives_a_nearby_surface(a, e, seed) -> None:
    # perturb (resample, noise, pose, scale), refit, compare: the fitted surface moves by about
    # the noise, not by a jump to another basin
    pts = shapelib.generate(size=a, eps=e, n=2400, seed=seed)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(pts))
    fits = []
    for part in (perm[:1200], perm[1200:]):
        y, pose = _posed(pts[part], rng, 0.005)
        fits.append(_unposed(shapelib.fit(y, seed=0).params, pose))
    assert surface_distance(fits[0], fits[1], n=2000) < 0.01 * max(a)


def _halves(points: np.ndarray, i: int) -> list[np.ndarray]:
    rng = np.random.default_rng([7, i])
    perm = rng.permutation(len(points))
    return [_posed(points[p], rng, 0.01)[0] for p in (perm[:1024], perm[1024:])]


@pytest.mark.shared_data
@pytest.mark.slow
def test_psb_models_converge_and_their_halves_agree(shared_data) -> None:
    data = np.load(shared_data / "psb-train.npz")
    pts = data["points"].astype(float)
    pick = np.random.default_rng(12).choice(len(pts), 24, replace=False)
    ok = [shapelib.fit(pts[i], seed=0).success for i in pick]
    assert np.mean(ok) >= 0.97, f"{sum(ok)} of {len(ok)} converged"
    a, b = [], []
    for i in pick:
        fa, fb = (shapelib.fit(h, seed=0) for h in _halves(pts[i], int(i)))
        a.append(coarse(signature(fa.params), SPACE))
        b.append(coarse(signature(fb.params), SPACE))
    d = np.linalg.norm(np.asarray(a)[:, None] - np.asarray(b)[None], axis=2)
    within = np.median(np.diag(d))
    between = np.median(d[~np.eye(len(d), dtype=bool)])
    # the fit before the stability work: 0.37 on 100 models (tests/bench/bench_real.py)
    assert within < 0.3 * between


@pytest.mark.shared_data
def test_every_shared_scan_converges(shared_data) -> None:
    for path in sorted((shared_data / "scans").iterdir()):
        pts, _ = shapelib.load_points_info(path, n_samples=4096, seed=0)  # as `ingest` does
        res = shapelib.fit(pts, seed=0)
        assert res.success, (path.name, res.message)
        assert res.message.startswith("converged"), (path.name, res.message)


@pytest.mark.shared_data
def test_forced_escalation_after_an_em_that_weighted_most_points_out(shared_data) -> None:
    """``escalate=True`` on a half of PSB model 44 whose EM left too few inliers to rank starts
    by: the robust stage skips the search (it raised numpy's LinAlgError from the principal
    frame of an empty pool)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_real.py"
    spec = importlib.util.spec_from_file_location("bench_real_for_halves", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)  # cheap: nothing is read or fitted at import
    pts = np.load(shared_data / "psb-train.npz")["points"].astype(float)[44]
    _, half = bench.make_halves(pts, 2026, 44)
    res = shapelib.fit(half, seed=0, escalate=True)
    assert res.metrics["robust_iters"] > 0  # the robust stage ran
    assert np.all(np.isfinite(res.params.size)) and res.eof > 0
