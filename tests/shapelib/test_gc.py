"""shapelib._gc: the one-off freeze of import-time objects."""

from __future__ import annotations

import gc

from shapelib import _gc


def test_freeze_once_acts_once_and_can_be_switched_off(monkeypatch):
    monkeypatch.setattr(_gc, "_done", False)
    monkeypatch.setenv("SHAPELIB_GC_FREEZE", "0")
    before = gc.get_freeze_count()
    assert _gc.freeze_once() is False and gc.get_freeze_count() == before
    monkeypatch.delenv("SHAPELIB_GC_FREEZE")
    keep = [[i] for i in range(100)]  # container objects alive now get frozen
    assert _gc.freeze_once() is True
    assert gc.get_freeze_count() >= before + len(keep)
    assert _gc.freeze_once() is False  # only the first call acts
    gc.unfreeze()
