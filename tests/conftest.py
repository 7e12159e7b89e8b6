"""Fixtures shared by every test package.

``shared_data`` is the real-data directory ``../shared/data`` next to the repository.  It is not
part of the project, so tests that use it skip (with the reason) when it is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: ``<repo>/../shared/data``: real scans, outlines and benchmarks (not shipped with the repo).
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``; skips the test when the directory is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (../shared/data is not in the repo)")
    return SHARED_DATA


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile shapelib's numba kernels before any test runs (see shapelib._kernels.warmup).

    In a fresh checkout the first compilation takes tens of seconds; doing it here keeps it out
    of every test's own timing (hypothesis deadlines, server start-up timeouts).
    """
    from shapelib._kernels import warmup

    warmup()
