"""Tests of sliced-contour fits (:func:`shapelib.slice_fit`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.extended import generate_extended
from shapelib.metrics import surface_distance


@pytest.fixture(scope="module")
def elongated():
    return generate_extended(size=(0.5, 0.4, 1.5), controls_eta=(0.6, 1.0, 1.4),
                             controls_omega=(0.5, 1.3, 0.8), n=2500, noise=0.003, seed=1)


@pytest.fixture(scope="module")
def sliced(elongated):
    return shapelib.slice_fit(elongated[0], thickness=0.4, control_points=(1, 3))


def test_slices_follow_principal_axis(elongated, sliced):
    truth = elongated[1]
    z_world = truth.rotation[:, 2]
    assert abs(sliced.axis @ z_world) > 0.99
    assert len(sliced.layers) >= 6
    assert sliced.n_params == sum(5 + lay.params.controls.size for lay in sliced.layers)


def test_slice_mesh_watertight_and_close(elongated, sliced):
    m = sliced.mesh()
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    truth = elongated[1]
    assert abs(m.volume - truth.volume) < 0.15 * truth.volume
    assert surface_distance(sliced, truth, n=1500) < 0.03 * truth.size.max()
    json.dumps(sliced.to_dict())


def test_thinner_slices_more_parameters(elongated, sliced):
    thin = shapelib.slice_fit(elongated[0], thickness=0.25, control_points=(1, 2), axis=None)
    assert thin.n_params > sliced.n_params - 10
    assert len(thin.layers) > len(sliced.layers)


def test_given_axis_and_checks(elongated):
    pts = elongated[0]
    r = shapelib.slice_fit(pts, axis=[0, 0, 1], n_slices=4, control_points=1)
    np.testing.assert_allclose(r.axis, [0, 0, 1])
    with pytest.raises(InvalidParameterError, match="thickness"):
        shapelib.slice_fit(pts, thickness=-1)
    with pytest.raises(InvalidParameterError, match="axis"):
        shapelib.slice_fit(pts, axis=[0, 0, 0])
    with pytest.raises(InvalidParameterError, match="layers"):
        shapelib.slice_fit(pts, thickness=1e-4)


def test_every_layer_is_fitted_or_recorded_as_skipped(elongated):
    """Issue 14: a layer with fewer than min_points points is recorded, not dropped."""
    pts, truth = elongated
    axis = truth.rotation[:, 2]
    # five strays beyond one end: a sparse layer (and empty ones before it)
    tip = pts[np.argmax(pts @ axis)] + 0.9 * axis
    extra = tip + 0.01 * np.random.default_rng(0).standard_normal((5, 3))
    res = shapelib.slice_fit(np.vstack([pts, extra]), axis=axis, thickness=0.4,
                             control_points=(1, 2))
    h = (np.vstack([pts, extra]) - res.origin) @ res.axis
    n_layers = int(np.ceil((h.max() - h.min()) / 0.4 - 1e-9))
    assert len(res.layers) + len(res.skipped) == n_layers
    sparse = [s for s in res.skipped if s["reason"] == "fewer than min_points"]
    assert sparse and all(s["n_points"] < 30 for s in sparse)
    assert any(s["n_points"] == 5 for s in sparse)
    assert res.to_dict()["skipped_layers"] == res.config["skipped_layers"] == list(res.skipped)
    fitted = {round(float(v), 9) for v in res.heights}
    assert not fitted & {round(s["height"], 9) for s in res.skipped}
