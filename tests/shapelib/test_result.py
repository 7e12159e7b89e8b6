"""FitResult.metrics: the deferred residual profile, computed at the first read."""

from __future__ import annotations

import copy
import json
import pickle
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

import shapelib
from shapelib.result import Metrics
from shapelib.signature import residual_profile


def _fit(n: int = 600, seed: int = 3):
    pts = shapelib.generate(size=(0.8, 0.5, 0.3), eps=(0.4, 0.9), n=n, seed=seed)
    return shapelib.fit(pts), pts


def _with_thunk(res, thunk):
    """``res`` whose metrics hold ``thunk`` as the deferred residual profile."""
    out = replace(res, metrics=Metrics({"a": 1}, deferred={"residual_profile": thunk}))
    assert type(out.__dict__["_metrics"]) is Metrics
    return out


def test_deferred_entry_computed_once_at_the_first_read():
    calls = []

    def thunk():
        calls.append(1)
        return [1.0, 2.0]

    res = _with_thunk(_fit()[0], thunk)
    assert calls == []
    assert res.metrics == {"a": 1, "residual_profile": [1.0, 2.0]}
    assert type(res.metrics) is dict and res.metrics is res.metrics
    assert calls == [1]


def test_concurrent_first_reads_get_one_complete_dict():
    def slow():  # the first reader is still computing when the others arrive
        time.sleep(0.02)
        return [7.0]

    res = _with_thunk(_fit()[0], slow)
    gate = threading.Barrier(8)
    seen = []

    def reader():
        gate.wait()
        seen.append(res.metrics)

    threads = [threading.Thread(target=reader) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(m is seen[0] for m in seen) and seen[0]["residual_profile"] == [7.0]


@pytest.mark.parametrize("dim", [2, 3])
def test_fit_defers_the_profile_and_it_equals_the_eager_one(dim):
    model = "superquadric" if dim == 3 else "superellipse"
    kw = {"size": (0.9, 0.6, 0.4), "eps": (0.6, 1.3)} if dim == 3 else {
        "size": (0.9, 0.5), "eps": (0.7,)}
    pts = shapelib.generate(model, n=800, noise=0.005, seed=4, **kw)
    res = shapelib.fit(pts, model=model)
    held = res.__dict__["_metrics"]  # what the fit handed in, before anything read it
    assert type(held) is Metrics and held.pending == ("residual_profile",)
    keep = pts.copy()
    pts[:] = 0.0  # the caller reuses its buffer: the deferred profile must not see it
    prof = np.asarray(res.metrics["residual_profile"])
    np.testing.assert_array_equal(prof, residual_profile(res.params, keep))
    assert type(res.metrics) is dict and res.metrics is res.metrics  # one plain dict
    d = json.loads(json.dumps(res.to_dict()))
    assert d["metrics"]["residual_profile"] == prof.tolist()


def _orjson(m):
    orjson = pytest.importorskip("orjson")
    return orjson.dumps(m)


def _pydantic(m):
    from pydantic import TypeAdapter

    return TypeAdapter(dict).dump_json(m)


@pytest.mark.parametrize("read", [
    lambda res: json.dumps({"metrics": res.metrics}).encode(),
    lambda res: json.dumps(res.metrics, sort_keys=True).encode(),
    lambda res: _orjson({"metrics": res.metrics}),   # reads a dict's storage at C level
    lambda res: _pydantic(res.metrics),               # so does pydantic-core
    lambda res: json.dumps({**res.metrics}).encode(),
    lambda res: json.dumps(copy.deepcopy(res.metrics)).encode(),
    lambda res: json.dumps(pickle.loads(pickle.dumps(res)).metrics).encode(),
])
def test_every_reader_sees_the_profile(read):
    res, _ = _fit()
    assert b'"residual_profile"' in read(res)


def test_pickled_before_any_read_comes_back_plain():
    res, _ = _fit()
    again = pickle.loads(pickle.dumps(res))
    assert type(again.__dict__["_metrics"]) is dict
    assert again.metrics == res.metrics


def test_signature_needs_no_points_after_a_fit():
    res, pts = _fit(n=1000, seed=2)
    np.testing.assert_array_equal(res.signature, shapelib.signature_vector(res, points=pts))
