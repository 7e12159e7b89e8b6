"""Background jobs: previews with progress, saving, failures, and surviving a restart."""

from __future__ import annotations

import threading

import numpy as np

from api.jobs import JobRunner, JobStore


def test_preview_fit_then_save(client, h):
    pts = h.cloud(1, n=800)
    r = client.post("/fit", files={"file": ("p.xyz", h.xyz_bytes(pts))},
                    data={"model": "extended", "control_points": "1,3"})
    assert r.status_code == 202, r.text
    job_id = r.json()["job_id"]
    job = h.wait_job(client, job_id)
    assert job["status"] == "done" and job["kind"] == "fit"
    res = job["result"]
    assert res["model"] == "extended" and res["geometry"]["dim"] == 3
    assert len(res["points"]) == 800 and len(res["splines"]) == 2
    levels = res["levels"]
    assert levels[0]["control_points"] == 1 and len(levels) >= 2
    assert [lv["cumulative_nfev"] for lv in levels] == sorted(lv["cumulative_nfev"]
                                                              for lv in levels)
    assert job["progress"]["stage"] == "done"
    assert client.get("/fits").json()["fits"] == []  # a preview stores nothing
    r = client.post(f"/jobs/{job_id}/save", data={"name": "kept", "label": "L"})
    assert r.status_code == 202, r.text
    saved = h.wait_job(client, r.json()["job_id"])
    assert saved["status"] == "done", saved
    fit = client.get(f"/fits/{saved['result']['fit_id']}").json()
    assert fit["name"] == "kept" and fit["label"] == "L" and fit["model"] == "extended"
    assert np.allclose(fit["params"]["size"], res["params"]["size"])  # seeded: same fit


def test_saving_an_ingest_job_is_refused(client, h):
    r = client.post("/specimens", files={"file": ("a.xyz", h.xyz_bytes(h.cloud(2)))},
                    data={"background": "1"})
    job_id = r.json()["job_id"]
    h.wait_job(client, job_id)
    h.assert_error(client.post(f"/jobs/{job_id}/save"), 422, "preview")


def test_job_errors(client, h):
    h.assert_error(client.get("/jobs/" + "0" * 32), 404, "no job")
    h.assert_error(client.get("/jobs/not-a-job"), 422, "job_id")


def test_a_failing_job_reports_a_clean_error(client, h, monkeypatch):
    import api.fitting as fitting
    from shapelib.errors import InvalidPointsError

    def boom(*a, **k):
        raise InvalidPointsError("points are too few for this model")

    monkeypatch.setattr(fitting, "run_fit", boom)
    r = client.post("/fit", files={"file": ("p.xyz", h.xyz_bytes(h.cloud(3)))})
    job = h.wait_job(client, r.json()["job_id"])
    assert job["status"] == "failed"
    assert job["error"]["status"] == 422 and "too few" in job["error"]["message"]


def test_jobs_survive_a_restart(make_client, h, tmp_path):
    """A job queued by a server that stopped is run by the next one; results persist."""
    c = make_client()
    jobs_file = c.app.state.services.job_store.path
    assert jobs_file is not None and jobs_file.name == "jobs.sqlite"
    # a job left queued by a process that died: write it straight into the table
    store = JobStore(jobs_file)
    req = {"name": "late", "label": None, "meta": {}, "model": None, "options": {}, "seed": 0,
           "filename": "late.xyz", "info": {}}
    orphan = store.create("ingest", h.cloud(4), req)
    store.update(orphan, status="running")
    store.close()
    c2 = make_client()  # "restart": a new app on the same database
    job = h.wait_job(c2, orphan)
    assert job["status"] == "done" and job["progress"].get("resumed") is True
    assert job["attempts"] == 1
    fit = c2.get(f"/fits/{job['result']['fit_id']}").json()
    assert fit["name"] == "late"
    c3 = make_client()
    assert c3.get(f"/jobs/{orphan}").json()["status"] == "done"


def test_runner_runs_handlers_and_records_progress(tmp_path):
    store = JobStore(tmp_path / "j.sqlite")
    seen = []

    def handler(points, req, report):
        report({"stage": "half"})
        seen.append(points.shape)
        return {"sum": float(points.sum()), "x": req["x"]}

    runner = JobRunner(store, {"k": handler})
    jid = runner.submit("k", np.ones((5, 3)), {"x": 1})
    job = runner.wait(jid, 10)
    assert job["status"] == "done" and job["result"] == {"sum": 15.0, "x": 1}
    assert seen == [(5, 3)]
    runner.shutdown(wait=True)
    store.close()


def test_runners_sharing_a_jobs_file_never_run_a_job_twice(tmp_path):
    """Several server processes (``serve --workers N``) share one jobs file: a live runner's
    job is left alone, and an orphan (its runner gone) is resumed by exactly one runner."""
    path = tmp_path / "jobs.sqlite"
    release = threading.Event()
    runs: list[str] = []

    def slow(points, req, report):
        runs.append(req["name"])
        assert release.wait(30)
        return {"name": req["name"]}

    def fast(points, req, report):
        runs.append(req["name"])
        return {"name": req["name"]}

    stores = [JobStore(path) for _ in range(4)]
    a = JobRunner(stores[0], {"k": slow})
    live = a.submit("k", np.ones((4, 3)), {"name": "live"})
    # a job of a runner that died (its id has no lock file), left running
    orphan = stores[0].create("k", np.ones((4, 3)), {"name": "orphan"}, runner="0" * 32)
    stores[0].update(orphan, status="running")
    others = [JobRunner(s, {"k": fast}) for s in stores[1:]]
    started = [r.start() for r in others]
    assert sum(started) == 1  # the orphan, once; not the live job
    # (wait on the runner that took it: its future may be done, and gone, already; looking
    # for it in the runners' futures failed once under load)
    job = others[started.index(1)].wait(orphan, 30)
    assert job["status"] == "done" and job["attempts"] == 1
    assert job["progress"].get("resumed") is True
    release.set()
    assert a.wait(live, 30)["status"] == "done"
    assert sorted(runs) == ["live", "orphan"]
    # a runner that shut down leaves its unfinished jobs to the next start
    left = stores[0].create("k", np.ones((4, 3)), {"name": "left"}, runner=a.id)
    e = JobRunner(stores[1], {"k": fast})
    assert e.start() == 0  # a is alive
    a.shutdown(wait=True)
    f = JobRunner(stores[2], {"k": fast})
    assert f.start() == 1 and f.wait(left, 30)["status"] == "done"
    for r in (*others, e, f):
        r.shutdown(wait=True)
    for s in stores:
        s.close()


def test_points_are_dropped_when_a_job_ends_and_jobs_are_pruned(tmp_path):
    """Issue 17: a finished job keeps no points (a preview keeps them for save), and finished
    jobs go after the retention."""
    import pytest

    from api.errors import NotFound

    store = JobStore(tmp_path / "j.sqlite")

    def ok(points, req, report):
        return {"n": len(points)}

    def bad(points, req, report):
        raise ValueError("boom")

    runner = JobRunner(store, {"ingest": ok, "fit": ok, "bad": bad}, retention_s=3600)
    ing = runner.submit("ingest", np.ones((5, 3)), {})
    fit = runner.submit("fit", np.ones((6, 3)), {})
    failed = runner.submit("bad", np.ones((7, 3)), {})
    for j in (ing, fit, failed):
        runner.wait(j, 10)
    assert store.get(ing)["status"] == "done" and store.get(failed)["status"] == "failed"
    for j in (ing, failed):
        with pytest.raises(NotFound, match="no longer kept"):
            store.points(j)
    assert store.points(fit).shape == (6, 3)  # a preview can still be saved
    assert store.prune(3600) == 0  # nothing old enough yet
    running = store.create("ingest", np.ones((2, 3)), {})  # never run: unfinished
    assert store.prune(-1) == 3  # every finished job, however recent; the queued one stays
    assert [j for j, _ in store.unfinished()] == [running]
    runner.shutdown(wait=True)
    store.close()
