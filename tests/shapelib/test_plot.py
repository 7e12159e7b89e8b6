"""Tests of :mod:`shapelib.plot`: every figure renders to a PNG."""

from __future__ import annotations

import json

import numpy as np
import pytest

import shapelib
from shapelib.errors import InvalidParameterError
from shapelib.extended import generate_extended

pytest.importorskip("matplotlib")
from shapelib import plot  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def fits():
    p3, _ = generate_extended(n=800, seed=0, noise=0.005)
    p2, _ = generate_extended(size=(1.0, 0.6), controls=(0.4, 1.3, 0.7), n=300, seed=1)
    return (p3, shapelib.fit(p3, model="extended", control_points=(1, 3)),
            p2, shapelib.fit(p2, model="extended", control_points=(1, 3)))


def _png(path):
    data = path.read_bytes()
    assert data.startswith(PNG) and len(data) > 2000


def test_plot_fit_3d_and_2d(tmp_path, fits):
    p3, r3, p2, r2 = fits
    plot.plot_fit(r3, p3, tmp_path / "a.png", views=4)
    plot.plot_fit(r2, p2, tmp_path / "b.png")
    plot.plot_fit(shapelib.fit(p2).params, p2, tmp_path / "c.png")
    for n in "abc":
        _png(tmp_path / f"{n}.png")
    with pytest.raises(InvalidParameterError, match="points"):
        plot.plot_fit(r3, p2)


def test_plot_controls_and_history(tmp_path, fits):
    _, r3, _, r2 = fits
    plot.plot_controls(r3, tmp_path / "c3.png")
    plot.plot_controls(r2, tmp_path / "c2.png")
    plot.plot_history(r3, tmp_path / "h.png")
    for n in ("c3", "c2", "h"):
        _png(tmp_path / f"{n}.png")
    with pytest.raises(InvalidParameterError, match="history"):
        plot.plot_history(shapelib.fit(fits[0]))


def test_render_json_and_point_file(tmp_path, fits):
    p3, r3, _, _ = fits
    js = tmp_path / "r.json"
    js.write_text(json.dumps(r3.to_dict()))
    plot.render(js, tmp_path / "r.png", points=p3)
    _png(tmp_path / "r.png")
    xyz = tmp_path / "pts.xyz"
    np.savetxt(xyz, p3)
    plot.render(xyz, tmp_path / "f.png")
    _png(tmp_path / "f.png")
