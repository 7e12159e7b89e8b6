"""Background jobs: status and result, and saving a previewed fit to the library."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Form, Path
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from .. import fitting
from ..deps import ReadAuth, ServicesDep, WriteAuth
from ..errors import ApiError, Invalid
from ..schemas import ERRORS, JobAccepted, JobPublic
from .specimens import job_accepted

router = APIRouter(prefix="/jobs", tags=["jobs"])

JobId = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$", description="Job id")]


@router.get("/{job_id}", dependencies=ReadAuth, summary="Status, progress and result of a job",
            response_model=JobPublic, response_model_exclude_unset=True, responses=ERRORS)
async def get_job(svc: ServicesDep, job_id: JobId) -> dict[str, Any]:
    """``status`` is queued, running, done or failed; ``progress`` has the stage, and for
    extended fits the levels done so far (control points, EOF, evaluations); ``result`` is set
    when done, ``error`` (``{code, message, status}``) when failed."""
    job = await run_in_threadpool(svc.job_store.get, job_id)
    req = job.pop("request")
    job["request"] = {k: req.get(k) for k in ("name", "label", "model", "options", "seed",
                                              "filename")}
    return job


@router.post("/{job_id}/save", dependencies=WriteAuth, status_code=202,
             summary="Store the points and fit of a finished preview job in the library",
             response_model=JobAccepted, response_model_exclude_unset=True, responses=ERRORS)
async def save_job(
    svc: ServicesDep, job_id: JobId,
    name: Annotated[str | None, Form(max_length=255)] = None,
    label: Annotated[str | None, Form(max_length=255)] = None,
    meta: Annotated[str | None, Form(description="JSON object of metadata")] = None,
) -> JSONResponse:
    """Queues an ``ingest`` job with the same points, model, options and seed (fits are
    seeded, so the stored fit equals the preview); returns 202 with its ``job_id``."""
    job = await run_in_threadpool(svc.job_store.get, job_id)
    if job["kind"] != "fit":
        raise Invalid(f"job {job_id} is a {job['kind']} job; only fit previews can be saved")
    if job["status"] != "done":
        raise ApiError(f"job {job_id} is {job['status']}; wait until it is done", status=409)
    req = dict(job["request"])
    meta_d = fitting.parse_json_object(meta, "meta")
    spec_name = (name or "").strip() or req.get("name")
    if not spec_name:
        raise Invalid("name: give a specimen name")
    req.update(name=spec_name, label=label or req.get("label"), meta=meta_d or req.get("meta"))
    points = await run_in_threadpool(svc.job_store.points, job_id)
    return job_accepted(svc.jobs.submit("ingest", points, req))
