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
