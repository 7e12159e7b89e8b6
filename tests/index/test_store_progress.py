"""``progress=`` of the long calls (issue 15 item 9): ``progress(done, total, item)`` once per
item, in order, with the call's own per-item reports; None/True/False for the bar."""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from store_helpers import cloud, snapshot, write_clouds

from index import BadRequest
from index.progress import Bar, reporting, resolve


class Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple[int, int, dict[str, Any]]] = []

    def __call__(self, done: int, total: int, item: dict[str, Any]) -> None:
        self.calls.append((done, total, item))


def _check(rec: Recorder, items: list[dict[str, Any]]) -> None:
    n = len(items)
    assert [(d, t) for d, t, _ in rec.calls] == [(i + 1, n) for i in range(n)]
    assert [it for _, _, it in rec.calls] == items  # the returned reports, in order


def test_ingest_reports_every_item_in_input_order(db: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 5)
    bad = tmp_path / "in" / "broken.npy"
    bad.write_bytes(b"not an array")
    rec = Recorder()
    rep = db.ingest([*files[:3], bad, *files[3:]], progress=rec)
    _check(rec, rep["items"])
    assert [it["status"] for _, _, it in rec.calls] == ["stored"] * 3 + ["failed"] + ["stored"] * 2
    again = Recorder()  # a second ingest: every item already stored, reported all the same
    rep2 = db.ingest(files, progress=again)
    _check(again, rep2["items"])
    assert {it["status"] for it in rep2["items"]} == {"exists"}


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_parallel_ingest_reports_in_input_order(db: Any, tmp_path: Path) -> None:
    files = write_clouds(tmp_path / "in", 8)
    rec = Recorder()
    rep = db.ingest(files, jobs=2, progress=rec, options={"delay": 0.05})
    _check(rec, rep["items"])
    assert [it["name"] for _, _, it in rec.calls] == [f"s{i:03d}" for i in range(8)]


def test_rerun_reports_every_rerun(db: Any) -> None:
    for i in range(4):
        db.ingest_points(cloud(i), name=f"r{i}")
    rec = Recorder()
    rows = db.rerun(all_fits=True, progress=rec)
    _check(rec, rows)
    assert [it["fit_id"] for _, _, it in rec.calls] == [1, 2, 3, 4]
    one = Recorder()
    _check(one, db.rerun(fit_id=2, progress=one))
    assert len(one.calls) == 1


def test_reindex_reports_every_space(db: Any) -> None:
    db.ingest_points(cloud(0), name="three")
    db.ingest_points(np.random.default_rng(0).normal(size=(50, 2)), name="two")
    rec = Recorder()
    rows = db.reindex(progress=rec)
    _check(rec, rows)
    assert sorted(it["space"] for _, _, it in rec.calls) == ["fake-2d-v1", "fake-3d-v1"]
    one = Recorder()
    _check(one, db.reindex(space="fake-2d-v1", progress=one))


@pytest.mark.parametrize("bad", [1, "yes", [print]])
def test_a_bad_progress_is_refused_before_any_work(db: Any, tmp_path: Path, bad: Any) -> None:
    files = write_clouds(tmp_path / "in", 2)
    db.ingest_points(cloud(9), name="kept")
    before = snapshot(db)
    for call in (lambda: db.ingest(files, progress=bad),
                 lambda: db.rerun(all_fits=True, progress=bad),
                 lambda: db.reindex(progress=bad)):
        with pytest.raises(BadRequest, match="progress must be None, True, False or a "
                                             "callable"):
            call()
    assert snapshot(db) == before


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_the_default_is_a_bar_on_an_interactive_stderr_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "stderr", _Stream(tty=True))
    assert isinstance(resolve(None, "ingest"), Bar)
    monkeypatch.setattr(sys, "stderr", _Stream(tty=False))
    assert resolve(None, "ingest") is None
    assert isinstance(resolve(True, "ingest"), Bar) and resolve(False, "ingest") is None
    fn = Recorder()
    assert resolve(fn, "ingest") is fn


def test_a_quiet_default_writes_nothing_and_true_draws_the_bar(
        db: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = write_clouds(tmp_path / "in", 3)
    db.ingest(files[:1])  # pytest's stderr is no terminal: the default is quiet
    assert capsys.readouterr() == ("", "")
    db.ingest(files[1:], progress=True)
    out, err = capsys.readouterr()
    # not a terminal: the bar's final state once, on stderr; stdout untouched
    assert out == "" and "ingest s002" in err and "100%" in err, err


def test_the_bar_is_closed_when_the_call_fails() -> None:
    bar = Bar("ingest")
    with pytest.raises(RuntimeError), reporting(bar, 3) as step:
        step({"name": "a"})
        assert bar._progress is not None  # started by the first item
        raise RuntimeError("fit failed")
    assert bar._progress is None
