""":meth:`index.isolated.IsolatedFits.run`, the one mechanism every server fit goes through:
the result or the function's own error comes back, progress reports cross the process
boundary as they happen, and a fit past the time limit is stopped."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
from store_helpers import FAKE, cloud

from index.errors import FitTimeLimit
from index.isolated import IsolatedFits
from index.worker import fit_points


@pytest.fixture
def fits() -> Any:
    f = IsolatedFits(slots=2, timeout_s=20.0)
    yield f
    f.close()


def test_result_and_reports_come_back(fits: IsolatedFits) -> None:
    got: list[dict[str, Any]] = []
    pts = cloud(3)
    res = fits.run(fit_points, FAKE, pts, {"levels": 3}, core=FAKE, report=got.append)
    assert [g["control_points"] for g in got] == [1, 2, 3]
    here = fit_points(FAKE, pts, {"levels": 3})
    assert np.array_equal(res.signature, here.signature)  # the same fit, in a child
    assert fits._live == set()


def test_the_function_s_error_is_raised_here(fits: IsolatedFits) -> None:
    import store_fakecore

    with pytest.raises(store_fakecore.ShapelibError, match="points must be"):
        fits.run(fit_points, FAKE, np.zeros((3, 3)), {}, core=FAKE)


def test_past_the_time_limit_the_child_is_stopped(fits: IsolatedFits) -> None:
    fits.timeout_s = 1.0
    got: list[Any] = []
    t0 = time.perf_counter()
    with pytest.raises(FitTimeLimit, match="time limit of 1 s"):
        fits.run(fit_points, FAKE, cloud(4), {"delay": 30}, core=FAKE, report=got.append)
    assert time.perf_counter() - t0 < 5.0
    assert fits._live == set()


def _modules_named(obj: Any) -> set[str]:
    """Top-level names of the modules a pickle of ``obj`` refers to (every string it
    holds that names one: GLOBAL arguments and the strings STACK_GLOBAL takes)."""
    import pickle
    import pickletools

    names = set()
    for op, arg, _ in pickletools.genops(pickle.dumps(obj)):
        if isinstance(arg, str) and op.name in ("GLOBAL", "SHORT_BINUNICODE", "BINUNICODE",
                                                "UNICODE"):
            names.add(arg.replace(" ", ".").split(".")[0])
    return names & {"shapelib", "trimesh", "scipy", "index", "numba"}


def test_a_query_fit_sends_back_plain_data_only() -> None:
    """What :func:`index.worker.query_signature` sends to the server unpickles with numpy
    and builtins alone: no fit result, whose unpickling would import the core's model and
    mesh modules (trimesh, scipy.spatial) in the process answering searches."""
    import shapelib
    from index.worker import query_signature

    pts = shapelib.generate("superquadric", size=(1.0, 0.7, 0.5), eps=(0.6, 1.2), n=400,
                            seed=3, noise=0.005)
    res = shapelib.fit(pts, model="superquadric", seed=0)
    assert _modules_named(res) >= {"shapelib"}  # what the check catches
    sig, fitted = query_signature("shapelib", pts, {"model": "superquadric", "seed": 0},
                                  str(res.signature_space))
    assert np.array_equal(sig, np.asarray(res.signature, np.float32))
    assert fitted["eof"] == float(res.eof) and {"size", "eps"} <= set(fitted["params"])
    assert _modules_named((sig, fitted)) == set()
