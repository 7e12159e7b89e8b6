"""The indexes follow SQL across restarts, lost or corrupt files, other databases, and a
hypothesis state machine checks search against brute force after adds, deletes, restarts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from store_helpers import FAKE, cloud

from index import ShapeDB
from index.codec import signature_array
from index.db import read_session
from index.models import Experiment

SPACE = "fake-3d-v1"


def _fill(db: Any, n: int, start: int = 0) -> None:
    for i in range(start, start + n):
        db.ingest_points(cloud(i, n=40), name=f"c{i}")


def _sql_vectors(db: Any) -> tuple[np.ndarray, np.ndarray]:
    with read_session(db.engine) as s:
        rows = s.execute(Experiment.__table__.select().order_by(Experiment.id)).all()
    ids = np.array([r.id for r in rows], np.int64)
    vecs = np.array([signature_array(r.signature) for r in rows], np.float32).reshape(-1, 4)
    return ids, vecs


def _agrees_with_brute_force(db: Any, q: np.ndarray, k: int = 5) -> None:
    ids, vecs = _sql_vectors(db)
    if len(ids) == 0:
        return
    got = db.query_vector(q, space=SPACE, k=k)
    d = np.sqrt(((vecs.astype(np.float64) - q) ** 2).sum(1))
    want = np.sort(d)[: min(k, len(ids))]
    assert np.allclose([r["distance"] for r in got], want, atol=1e-4)  # ties may swap ids
    assert {r["fit_id"] for r in got} <= set(ids.tolist())


def test_restart_reuses_saved_index(backend: Any) -> None:
    with backend.open("r") as db:
        _fill(db, 5)
    with backend.open("r") as db:
        acts: list[str] = []
        db.index.get(SPACE, actions=acts)
        assert acts == []  # loaded from disk, already in step


@pytest.mark.parametrize("damage", ["delete_dir", "corrupt", "stale", "other_db"])
def test_index_recovers(backend: Any, tmp_path: Path, damage: str) -> None:
    with backend.open("r") as db:
        _fill(db, 6)
    idx = backend.index_dir("r")
    if damage == "delete_dir":
        for p in idx.iterdir():
            p.unlink()
    elif damage == "corrupt":
        f = next(idx.glob("*.faiss"))
        f.write_bytes(f.read_bytes()[:-20])
    elif damage == "stale":
        # changes the saved files do not know about (as after a crash before saving)
        backup = {p.name: p.read_bytes() for p in idx.iterdir()}
        with backend.open("r") as db2:
            _fill(db2, 3, start=10)
            db2.delete_specimen(name="c1")
        for p in idx.iterdir():
            p.unlink()
        for name, data in backup.items():
            (idx / name).write_bytes(data)
    elif damage == "other_db":
        # a new database at the same URL finds the old index files (same ids 1..6)
        backend.reset("r")
        with backend.open("r", index_dir=tmp_path / "elsewhere") as db:
            _fill(db, 6, start=100)
    with backend.open("r") as db:
        rep = db.check()
        assert rep["ok"], rep
        if damage != "delete_dir":
            assert rep["repaired"]
        _agrees_with_brute_force(db, cloud(2, n=40).std(0).tolist() + [1.0])


def test_cached_result_rows_follow_deletes_by_another_process(backend: Any) -> None:
    """Summary rows of hits are cached per index epoch; a delete elsewhere drops them."""
    from index.query import describe

    a = backend.open("c")
    b = backend.open("c")
    try:
        _fill(a, 6)
        ids, vecs = _sql_vectors(a)
        q = vecs[2] + 0.01
        before = a.query_vector(q, space=SPACE, k=6)
        assert {r["name"] for r in before} == {f"c{i}" for i in range(6)}
        st = a.index.get(SPACE)
        cached = a.rows.rows(SPACE, (st.state_uid, st.delete_seq))
        assert set(cached) == set(ids.tolist())  # every hit's row is now cached
        b.delete_specimen(name="c3")
        b.ingest_points(cloud(50, n=40), name="new")
        after = a.query_vector(q, space=SPACE, k=6)
        names = {r["name"] for r in after}
        assert "c3" not in names and "new" in names
        fresh = describe(a, [r["fit_id"] for r in after])  # straight from SQL
        for r in after:
            assert {k: r[k] for k in fresh[r["fit_id"]]} == fresh[r["fit_id"]]
        st = a.index.get(SPACE)
        assert int(ids[3]) not in a.rows.rows(SPACE, (st.state_uid, st.delete_seq))
    finally:
        a.close()
        b.close()


def test_query_config_follows_fits_added_by_another_process(backend: Any) -> None:
    """The reference fit config and the space choice are memoised per index state: fits
    stored by another process change the answer at once."""
    from index.query import choose_space, reference_config

    a = backend.open("m")
    b = backend.open("m")
    try:
        for i in range(2):
            a.ingest_points(cloud(i, n=40), name=f"s0-{i}", seed=0)
        assert reference_config(a, SPACE)["fit_kwargs"]["seed"] == 0
        got = reference_config(a, SPACE)
        got["fit_kwargs"]["seed"] = 99  # the caller's copy, not the memo
        assert reference_config(a, SPACE)["fit_kwargs"]["seed"] == 0
        assert choose_space(a, space=None, point_dim=3) == SPACE
        for i in range(3):
            b.ingest_points(cloud(10 + i, n=40), name=f"s5-{i}", seed=5)
        assert reference_config(a, SPACE)["fit_kwargs"]["seed"] == 5
        b.ingest_points(cloud(20, n=40, dim=2), name="flat")  # a 2-D space appears
        spaces = {st.space for st in a.index.spaces()}
        space_2d = next(sp for sp in spaces if sp != SPACE)
        assert choose_space(a, space=None, point_dim=2) == space_2d
        assert choose_space(a, space=None, point_dim=None) == SPACE  # 5 fits against 1
    finally:
        a.close()
        b.close()


def test_row_cache_drops_a_space_past_capacity() -> None:
    from index.fastread import RowCache

    c = RowCache(3)
    rows = c.rows("s", ("u", 0))
    c.put(rows, {1: "a", 2: "b"})
    assert c.rows("s", ("u", 0)) == {1: "a", 2: "b"}
    c.put(rows, {3: "c", 4: "d"})  # over capacity: start again from the new rows
    assert c.rows("s", ("u", 0)) == {3: "c", 4: "d"}
    assert c.rows("s", ("u", 1)) == {}  # another epoch: nothing cached
    assert RowCache(0).put(rows, {5: "e"}) is None and 5 not in rows


class IndexMachine(RuleBasedStateMachine):
    """Adds, deletes, restarts and corruptions; search must always match brute force."""

    def __init__(self) -> None:
        super().__init__()
        import tempfile

        self.dir = Path(tempfile.mkdtemp(prefix="shapelib-sm-"))
        self.db = ShapeDB(self.dir / "sm.db", core=FAKE)
        self.n = 0
        self.names: list[str] = []

    @rule(seed=st.integers(0, 10_000))
    def add(self, seed: int) -> None:
        name = f"x{self.n}"
        self.n += 1
        self.db.ingest_points(cloud(seed, n=30), name=name)
        self.names.append(name)

    @precondition(lambda self: self.names)
    @rule(data=st.data())
    def delete(self, data: st.DataObject) -> None:
        name = data.draw(st.sampled_from(self.names))
        self.db.delete_specimen(name=name)
        self.names.remove(name)

    @rule()
    def restart(self) -> None:
        self.db.close()
        self.db = ShapeDB(self.dir / "sm.db", core=FAKE)

    @rule()
    def crash_restart(self) -> None:
        # forget the in-memory index without saving (like kill -9), then reopen
        self.db.index.forget()
        self.db.engine.dispose()
        self.db = ShapeDB(self.dir / "sm.db", core=FAKE)

    @precondition(lambda self: self.names)
    @rule()
    def corrupt_file(self) -> None:
        self.db.close()
        for f in (self.dir / "sm.db.faiss").glob("*.faiss"):
            f.write_bytes(b"garbage")
        self.db = ShapeDB(self.dir / "sm.db", core=FAKE)

    @precondition(lambda self: self.names)
    @rule(kind=st.sampled_from(["flat", "hnsw"]))
    def switch_type(self, kind: str) -> None:
        self.db.reindex(index_type=kind)

    @invariant()
    def search_is_exact(self) -> None:
        if self.names:
            q = np.random.default_rng(self.n).uniform(0, 4, 4).astype(np.float32)
            _agrees_with_brute_force(self.db, q)
            ids, _ = _sql_vectors(self.db)
            assert np.array_equal(np.sort(self.db.index.get(SPACE).ids()), ids)

    def teardown(self) -> None:
        rep = self.db.check(deep=False)
        self.db.close()
        assert rep["ok"], rep


TestIndexMachine = IndexMachine.TestCase
TestIndexMachine.settings = settings(
    max_examples=12, stateful_step_count=12, deadline=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
