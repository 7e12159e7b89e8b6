"""index.query.library_spaces: which version of a space a library keeps."""

from __future__ import annotations

from typing import Any

import pytest

from index import query

KNOWN = ("combined-3d-v1", "combined-3d-v2", "superquadric-3d-v1", "superquadric-3d-v2",
         "superellipse-2d-v1")


@pytest.fixture
def counts(monkeypatch: pytest.MonkeyPatch) -> Any:
    def use(rows: list[tuple[str, int, int]]) -> None:
        monkeypatch.setattr(query, "space_dim_counts", lambda db, states=None: tuple(rows))
    return use


def test_a_new_library_maps_nothing(counts: Any) -> None:
    counts([])
    assert query.library_spaces(object(), KNOWN) == {}


def test_an_older_version_held_is_kept(counts: Any) -> None:
    counts([("combined-3d-v1", 3, 5), ("superellipse-2d-v1", 2, 4)])
    assert query.library_spaces(object(), KNOWN) == {"combined-3d-v2": "combined-3d-v1"}


def test_a_held_space_is_never_redirected(counts: Any) -> None:
    counts([("combined-3d-v1", 3, 9), ("combined-3d-v2", 3, 1)])
    assert query.library_spaces(object(), KNOWN) == {}


def test_the_most_populated_version_wins_and_ties_go_to_the_newer(counts: Any) -> None:
    counts([("superquadric-3d-v1", 3, 2), ("superquadric-3d-v2", 3, 2), ("combined-3d-v1", 3, 1)])
    known = (*KNOWN, "superquadric-3d-v3")
    out = query.library_spaces(object(), known)
    assert out == {"superquadric-3d-v3": "superquadric-3d-v2",
                   "combined-3d-v2": "combined-3d-v1"}
    counts([("superquadric-3d-v1", 3, 3), ("superquadric-3d-v2", 2, 1),
            ("superquadric-3d-v2", 3, 1)])
    assert query.library_spaces(object(), known)["superquadric-3d-v3"] == "superquadric-3d-v1"


def test_families_are_names_up_to_the_version() -> None:
    assert query.space_family("combined-3d-v2") == "combined-3d"
    assert query.space_family("superquadric-parts-3d-v1") == "superquadric-parts-3d"
    assert query.space_family("no-version") == "no-version"
