"""Signatures are pinned: the vectors of seeded inputs stored by ``make_signature_fixture.py``.

A stored index is only as good as the promise that the same input gives the same vector in
its space's version; this checks every space (with and without points, plain and extended
models, 3D and 2D) bit for bit.  Regenerate the fixture only with a new space version.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from make_signature_fixture import model, signatures

FIXTURE = Path(__file__).resolve().parent / "data" / "signatures.npz"


def _load() -> list[tuple[dict, dict]]:
    data = np.load(FIXTURE, allow_pickle=False)
    n = 1 + max(int(k.split("/")[0]) for k in data.files)
    out = []
    for i in range(n):
        case = {k.split("/")[2]: data[k] for k in data.files if k.startswith(f"{i}/in/")}
        case["kind"] = str(case["kind"])
        sigs = {k.split("/", 2)[2]: data[k] for k in data.files if k.startswith(f"{i}/sig/")}
        out.append((case, sigs))
    return out


CASES = _load()


@pytest.mark.parametrize("i", range(len(CASES)))
def test_signatures_match_the_fixture_bit_for_bit(i):
    case, stored = CASES[i]
    now = signatures(case)
    assert sorted(now) == sorted(stored)
    for key, vec in stored.items():
        assert now[key].dtype == np.float32
        np.testing.assert_array_equal(now[key].view(np.uint32), vec.view(np.uint32),
                                      err_msg=key)


def test_fixture_covers_every_space_and_both_dimensions():
    from shapelib.signature import signature_spaces

    keys = {k.split("|")[0] for _, s in CASES for k in s}
    assert keys == {n for n, sp in signature_spaces().items() if sp["model"] != "parts"}
    assert {len(c["size"]) for c, _ in CASES} == {2, 3}
    assert {c["kind"] for c, _ in CASES} == {"plain", "extended"}


def test_fixture_check_can_fail():
    """A 1e-6 change of one semi-axis changes the stored vector: the check above is sharp."""
    case, stored = CASES[0]
    moved = {**case, "size": case["size"] * [1 + 1e-6, 1, 1]}
    key = "superquadric-3d-v1|bare"
    assert not np.array_equal(signatures(moved)[key], stored[key])
    assert model(case).dim == 3
