"""FitResult.metrics: the deferred residual profile reads like a plain dict entry."""

from __future__ import annotations

import copy
import json
import pickle
import threading
import time

import numpy as np
import pytest

import shapelib
from shapelib.result import Metrics
from shapelib.signature import residual_profile


class _Counter:
    def __init__(self, value):
        self.calls = 0
        self.value = value

    def __call__(self):
        self.calls += 1
        return self.value


def test_deferred_entry_computed_once_at_first_read():
    f = _Counter([1.0, 2.0])
    m = Metrics({"a": 1}, deferred={"b": f})
    assert m.pending == ("b",) and f.calls == 0
    assert m["b"] == [1.0, 2.0]
    assert m["b"] == [1.0, 2.0] and f.calls == 1 and m.pending == ()


@pytest.mark.parametrize("read", [
    lambda m: m["b"],
    lambda m: m.get("b"),
    lambda m: "b" in m,
    lambda m: list(m),
    lambda m: len(m),
    lambda m: dict(m.items()),
    lambda m: list(m.keys()),
    lambda m: list(m.values()),
    lambda m: repr(m),
    lambda m: m == {"a": 1, "b": 5},
    lambda m: json.dumps(m),
    lambda m: {**m},
    lambda m: dict(m),
    lambda m: m | {},
    lambda m: {} | m,
    lambda m: m.copy(),
    lambda m: copy.copy(m),
    lambda m: copy.deepcopy(m),
    lambda m: pickle.loads(pickle.dumps(m)),
    lambda m: list(reversed(m)),
])
def test_every_read_sees_the_deferred_entry(read):
    m = Metrics({"a": 1}, deferred={"b": lambda: 5})
    out = read(m)
    assert m.pending == ()
    # whatever came back holds (or reports) the entry exactly as a plain dict would
    plain = {"a": 1, "b": 5}
    expected = read(plain)
    assert out == expected
    assert type(out) is type(expected)  # copies come back as plain dicts


def test_copies_are_plain_dicts_and_writes_keep_the_entry():
    m = Metrics({"a": 1}, deferred={"b": lambda: 5})
    m["c"] = 3
    assert dict.__getitem__(m, "b") == 5  # the write realised the deferred entry first
    assert type(pickle.loads(pickle.dumps(m))) is dict
    m2 = Metrics({"a": 1}, deferred={"b": lambda: 5})
    del m2["a"]
    assert m2 == {"b": 5}


def test_concurrent_first_reads_all_see_the_entry():
    gate = threading.Barrier(8)

    def slow():  # the first reader is still computing when the others arrive
        time.sleep(0.02)
        return 7

    m = Metrics({}, deferred={"k": slow})
    seen = []

    def reader():
        gate.wait()
        seen.append(m.get("k"))

    threads = [threading.Thread(target=reader) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen == [7] * 8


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


def test_c_level_serialisers_see_the_profile():
    # orjson and pydantic-core read a dict's storage directly: res.metrics must be complete
    orjson = pytest.importorskip("orjson")
    from pydantic import TypeAdapter

    pts = shapelib.generate(size=(0.8, 0.5, 0.3), eps=(0.4, 0.9), n=600, seed=3)
    for dump in (orjson.dumps, TypeAdapter(dict).dump_json):
        res = shapelib.fit(pts)
        assert b'"residual_profile"' in dump({"metrics": res.metrics})
    res = shapelib.fit(pts)
    again = pickle.loads(pickle.dumps(res))
    assert type(again.metrics) is dict and again.metrics == res.metrics


def test_in_place_union_and_writes_keep_the_written_value():
    m = Metrics({"a": 1}, deferred={"b": lambda: "computed"})
    m |= {"b": "mine"}
    assert m["b"] == "mine"
    m2 = Metrics({"a": 1}, deferred={"b": lambda: "computed"})
    m2["b"] = "mine"
    assert m2["b"] == "mine" and m2.pending == ()


def test_signature_needs_no_points_after_a_fit():
    pts = shapelib.generate(size=(0.8, 0.5, 0.3), eps=(0.4, 0.9), n=1000, seed=2)
    res = shapelib.fit(pts)
    np.testing.assert_array_equal(res.signature, shapelib.signature_vector(res, points=pts))
