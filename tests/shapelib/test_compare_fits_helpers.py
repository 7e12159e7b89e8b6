"""tests/bench/compare_fits.py's figures: bit-identity counts, changes and CPU ratios.

The benchmark is not collected by pytest; its module is imported by path (nothing is fitted
or read at import).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "compare_fits.py"


@pytest.fixture(scope="module")
def cf():
    spec = importlib.util.spec_from_file_location("compare_fits_under_test", _PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _fits(rng, n=6):
    # size (3), eps (2), rotation (9), translation (3), eof, nfev, success
    v = rng.uniform(0.2, 1.8, (n, 20))
    v[:, -1] = 1.0
    return {"v": v, "h": np.array([f"h{i}" for i in range(n)]),
            "w": np.array([f"w{i}" for i in range(n)]), "cpu": rng.uniform(0.02, 0.05, n)}


def test_identical_fits_count_as_bit_identical(cf):
    a = _fits(np.random.default_rng(0))
    fig = cf.compare(a, {k: v.copy() for k, v in a.items()})
    assert fig["bit_identical"] == 6 and fig["same_weights"] == 6
    assert fig["moved_over_1e-3"] == 0 and fig["shape_change_max"] == 0.0
    assert fig["cpu_ratio_median"] == 1.0


def test_changes_ratios_and_digests_are_counted(cf):
    a = _fits(np.random.default_rng(1))
    b = {k: v.copy() for k, v in a.items()}
    b["v"][0, 3] += 1e-15   # an exponent at rounding level: not identical, not moved
    b["v"][1, 0] += 0.01    # a size: moved
    b["v"][2, 10] += 0.5    # a rotation entry only: not identical, shape unchanged
    b["h"][4] = "other"
    b["w"][5] = "other"
    b["cpu"] = a["cpu"] * 0.8
    fig = cf.compare(a, b)
    assert fig["bit_identical"] == 3
    assert fig["moved_over_1e-3"] == 1
    assert fig["shape_change_max"] == pytest.approx(0.01)
    assert fig["same_message_stages_config"] == 5 and fig["same_weights"] == 5
    assert fig["cpu_ratio_median"] == pytest.approx(0.8)
    assert fig["cpu_ratio_total"] == pytest.approx(0.8)
