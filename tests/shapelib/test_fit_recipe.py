"""Issue 14: ``res.config`` is the resolved recipe and ``fit(points, **res.config)`` replays
it; ``res.fit_kwargs`` is the request; ``res.provenance`` says where the fit ran."""

from __future__ import annotations

import json

import numpy as np
import pytest

import shapelib
from shapelib import _kernels
from shapelib.errors import InvalidParameterError


def _same(a, b) -> bool:
    return (np.array_equal(a.params.size, b.params.size)
            and np.array_equal(a.params.eps, b.params.eps)
            and np.array_equal(a.params.rotation, b.params.rotation)
            and np.array_equal(a.params.translation, b.params.translation)
            and np.array_equal(a.signature, b.signature) and a.eof == b.eof)


@pytest.fixture(scope="module")
def half():
    """A noisy half view: the default fit finishes it in the orthogonal distance."""
    return shapelib.generate(size=(1.0, 0.7, 0.5), eps=(0.5, 1.2), n=2000, noise=0.005,
                             partial=True, seed=0)


def test_the_partial_view_finish_is_recorded_and_replayed(half) -> None:
    res = shapelib.fit(half)
    assert res.metrics["stages"]["orthogonal_finish"] and res.config["finish"] == "orthogonal"
    assert res.config["eof"] == "eof3" and res.fit_kwargs["eof"] is None
    again = shapelib.fit(half, **res.config)
    assert _same(res, again) and again.config == res.config
    # through JSON, as the store keeps it
    assert _same(res, shapelib.fit(half, **json.loads(json.dumps(res.config))))
    # naming the EOF still minimises it alone: the silent difference, now visible
    named = shapelib.fit(half, eof="eof3")
    assert named.config["finish"] == "eof" and not _same(res, named)
    assert _same(named, shapelib.fit(half, eof="eof3", finish="eof"))
    assert _same(res, shapelib.fit(half, eof="eof3", finish="orthogonal"))


def test_the_robust_decision_is_recorded_and_replayed() -> None:
    pts = shapelib.generate(size=(0.9, 0.6, 0.4), eps=(0.6, 1.3), n=1500, outliers=0.2,
                            noise=0.005, seed=21)
    res = shapelib.fit(pts)
    assert res.fit_kwargs["robust"] == "auto" and res.config["robust"] is True
    assert res.metrics["stages"]["robust"]
    assert _same(res, shapelib.fit(pts, **res.config))
    assert shapelib.fit(shapelib.generate(n=600, seed=1)).config["robust"] is False


def test_escalation_is_recorded_and_replayed_either_way(half) -> None:
    res = shapelib.fit(half)
    assert res.config["escalate"] is res.metrics["stages"]["escalated"]
    forced = shapelib.fit(half, escalate=not res.config["escalate"])
    assert forced.config["escalate"] is (not res.config["escalate"])
    assert forced.metrics["n_starts"] != res.metrics["n_starts"]
    assert _same(forced, shapelib.fit(half, **forced.config))


@pytest.mark.parametrize("dim", [2, 3])
def test_n_starts_counts_the_wide_set(dim) -> None:
    pts = (shapelib.generate(size=(0.9, 0.6, 0.4), eps=(0.6, 1.3), n=800, seed=2) if dim == 3
           else shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.6,), n=400, seed=2))
    calm = shapelib.fit(pts, escalate=False)
    wide = shapelib.fit(pts, escalate=True)
    from shapelib.fit_starts import wide_starts

    n_wide = len(wide_starts(pts))
    assert n_wide == (54 if dim == 3 else 10)
    assert wide.metrics["n_starts"] == calm.metrics["n_starts"] + n_wide


def test_kernels_are_part_of_the_recipe(half) -> None:
    ref = shapelib.fit(half[:600], kernels="numpy")
    assert ref.config["kernels"] == "numpy" and ref.provenance["kernels"] == "numpy"
    assert _same(ref, shapelib.fit(half[:600], **ref.config))
    default = shapelib.fit(half[:600])
    assert default.config["kernels"] == _kernels.state()
    with pytest.raises(InvalidParameterError, match="kernels"):
        shapelib.fit(half, kernels="cuda")


def test_bad_recipe_values_raise_one_clean_line(half) -> None:
    for kw, word in (({"finish": "polish"}, "finish"), ({"escalate": "yes"}, "escalate")):
        with pytest.raises(InvalidParameterError, match=word):
            shapelib.fit(half, **kw)
    outline = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.6,), n=200, seed=0)
    with pytest.raises(InvalidParameterError, match="N, 3"):
        shapelib.fit(outline, finish="orthogonal")
    with pytest.raises(InvalidParameterError, match="extended"):
        shapelib.fit(half, model="extended", finish="eof")


def test_provenance_names_versions_revision_platform_and_kernels(half) -> None:
    prov = shapelib.fit(half[:400]).provenance
    assert prov["shapelib"] == shapelib.__version__ and prov["numpy"] == np.__version__
    assert prov["platform"] and prov["machine"] and prov["kernels"] in _kernels.KERNELS
    rev = prov["git_revision"]  # a checkout here; None from a wheel
    assert rev is None or len(rev.removesuffix("-dirty")) == 40


def test_2d_and_ga_recipes_replay() -> None:
    outline = shapelib.generate("superellipse", size=(1.0, 0.5), eps=(0.6,), n=300,
                                noise=0.01, seed=4)
    res = shapelib.fit(outline)
    assert res.config["finish"] == "eof" and _same(res, shapelib.fit(outline, **res.config))
    pts = shapelib.generate(size=(0.9, 0.6, 0.4), eps=(0.6, 1.3), n=400, seed=5)
    ga = shapelib.fit(pts, optimizer="hybrid", population=16, generations=10)
    assert _same(ga, shapelib.fit(pts, **ga.config))
