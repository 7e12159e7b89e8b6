"""The extended fit chooses its own starting basin among the plain fit's tied finalists."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shapelib
import shapelib.fit_extended as fe
from shapelib import superquadric as sq
from shapelib.fit_select import tied
from shapelib.generate import generate_with_truth
from shapelib.params import SuperquadricParams

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "outlines" / "apodemus.jsonl"


def _apodemus(i: int) -> np.ndarray:
    if not DATA.is_file():
        pytest.skip(f"shared Momocs outlines not found at {DATA}")
    return np.asarray(json.loads(DATA.read_text().splitlines()[i])["points"], float)


def _from_plain_answer_only(monkeypatch: pytest.MonkeyPatch, xy: np.ndarray, p: int):
    """The extended fit as it was before: level 1 from the plain fit's own answer only."""
    with monkeypatch.context() as m:
        m.setattr(fe, "_tied_finalists", lambda plain, x, eof: [])
        return shapelib.fit(xy, model="extended", control_points=(1, p), patience=p,
                            rel_tol=0.0)


@pytest.mark.parametrize("i", [3, 5])
def test_level_one_takes_the_better_of_two_tied_plain_basins(monkeypatch, i):
    # apodemus outlines 3 and 5: the plain fit's tie rule keeps the minimum-volume basin
    # (eps ~0.1-0.3) over a tied one (eps 1.9) whose orthogonal refinement fits the outline
    # better (RMS orthogonal distance measured 0.87x; the extended fit from the plain
    # answer alone, as on main, is that refinement: 1.0x)
    xy = _apodemus(i)
    plain = shapelib.fit(xy)
    assert len(fe._tied_finalists(plain, xy, "eof2")) >= 1
    res = shapelib.fit(xy, model="extended", control_points=(1, 1))
    old = _from_plain_answer_only(monkeypatch, xy, 1)
    assert res.metrics["tied_starts"] >= 2
    assert res.metrics["start_finalist"] != 0
    assert res.metrics["rms_orthogonal"] < 0.95 * old.metrics["rms_orthogonal"]
    # the plain fit itself is the same with or without the extended fit's choice
    again = shapelib.fit(xy).params
    assert np.array_equal(again.size, plain.params.size)
    assert np.array_equal(again.eps, plain.params.eps)
    assert np.array_equal(again.rotation, plain.params.rotation)


@pytest.mark.parametrize("i", [0, 3])
def test_progression_keeps_the_best_run_over_the_tied_starts(monkeypatch, i):
    xy = _apodemus(i)
    res = shapelib.fit(xy, model="extended", control_points=(1, 10), patience=10, rel_tol=0.0)
    old = _from_plain_answer_only(monkeypatch, xy, 10)
    # compared under the plain fit's (here unit) weights: every point counts
    assert res.metrics["eof_unweighted"] <= old.metrics["eof_unweighted"] * (1 + 1e-12)
    assert res.metrics["n_frames"] > old.metrics["n_frames"]


def test_replay_bit_for_bit_with_tied_starts():
    xy = _apodemus(3)
    res = shapelib.fit(xy, model="extended", control_points=(1, 6))
    again = shapelib.fit(xy, **res.config)
    assert again.metrics["start_finalist"] == res.metrics["start_finalist"]
    assert np.array_equal(again.params.controls, res.params.controls)
    assert np.array_equal(again.params.size, res.params.size)
    assert np.array_equal(again.params.rotation, res.params.rotation)
    assert np.array_equal(again.params.translation, res.params.translation)
    assert again.eof == res.eof


def test_finalists_are_not_part_of_the_result_value():
    pts = generate_with_truth("superellipse", size=(1.0, 0.6), eps=(0.5,), n=200, noise=0.01,
                              seed=3)[0]
    res = shapelib.fit(pts)
    assert "finalists" not in res.to_dict()
    assert all(isinstance(c, SuperquadricParams) for c in res.finalists)
    assert "finalists" not in repr(res)


@settings(max_examples=25, deadline=None)
@given(a=st.floats(0.4, 1.0), b=st.floats(0.2, 0.9), eps=st.floats(0.2, 1.8),
       grow=st.floats(1.3, 2.0), seed=st.integers(0, 10_000))
def test_tied_keeps_the_best_and_its_copies_and_drops_a_clearly_worse_one(a, b, eps, grow,
                                                                           seed):
    truth = SuperquadricParams(size=[a, b], eps=[eps], rotation=np.eye(2),
                               translation=np.zeros(2))
    rng = np.random.default_rng(seed)
    pts = sq.surface_points(truth, rng.uniform(-np.pi, np.pi, 300))
    pts = pts + rng.normal(0.0, 0.002 * a, pts.shape)
    worse = SuperquadricParams(size=[a * grow, b * grow], eps=[eps], rotation=np.eye(2),
                               translation=np.zeros(2))
    got = tied([worse, truth, truth, worse], pts, "eof2")
    assert got == [1, 2]
    assert tied([truth], pts, "eof2") == [0]
