"""Specimens: upload (fit and store), keyset-paginated listing, one specimen, delete."""

from __future__ import annotations

from pathlib import PurePath
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Path, Query, UploadFile
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from .. import fitting
from ..deps import MAX_INT, ReadAuth, ServicesDep, UploadWriteAuth, WriteAuth, read_points
from ..errors import Invalid
from ..schemas import (
    ERRORS,
    JobAccepted,
    LabelChanged,
    SpecimenDeleted,
    SpecimenPublic,
    SpecimensPage,
    Stored,
)

router = APIRouter(prefix="/specimens", tags=["specimens"])

SpecimenId = Annotated[int, Path(ge=1, le=MAX_INT, description="Specimen id")]


def job_accepted(job_id: str) -> JSONResponse:
    """The 202 answer for work handed to a background job."""
    url = f"/jobs/{job_id}"
    return JSONResponse({"job_id": job_id, "status": "queued", "url": url}, status_code=202,
                        headers={"Location": url})


@router.post("", dependencies=UploadWriteAuth, status_code=201,
             summary="Upload a scan: fit it and store the specimen",
             response_model=Stored, response_model_exclude_unset=True,
             responses={200: {"description": "The same scan and fit were already stored",
                              "model": Stored},
                        202: {"description": "Queued as a background job (large or extended "
                                             "fits); poll GET /jobs/{job_id}",
                              "model": JobAccepted}, **ERRORS})
async def create_specimen(
    svc: ServicesDep,
    file: Annotated[UploadFile, File(description="Mesh (ply, obj, stl, off, glb) or point "
                                                 "file (xyz, pts, csv, tsv, txt, npy)")],
    name: Annotated[str | None, Form(max_length=255, description="Default: file stem")] = None,
    label: Annotated[str | None, Form(max_length=255)] = None,
    meta: Annotated[str | None, Form(description="JSON object of metadata")] = None,
    model: Annotated[str | None, Form(description="superquadric, superellipse or extended "
                                                  "(default: plain model by dimension)")] = None,
    control_points: Annotated[str | None, Form(description="extended: 'max' or 'min,max'")]
    = None,
    seed: Annotated[int, Form(ge=0, le=MAX_INT)] = 0,
    options: Annotated[str | None, Form(description="JSON object of extra fit options")] = None,
    background: Annotated[bool, Form(description="Always fit in a background job")] = False,
    space: Annotated[str | None, Form(max_length=64, description="Signature space to store "
                                      "(default: the fit's own, or the version of it the library "
                                      "holds; GET /spaces)")] = None,
) -> Any:
    """Fit the uploaded file and store it: 201 with ``specimen_id`` and ``fit_id``, or 202 with
    a ``job_id`` for large or extended fits.  A rejected upload stores nothing."""
    meta_d = fitting.parse_json_object(meta, "meta")
    chosen_space = fitting.check_space(space)
    req = fitting.fit_request(model=model, control_points=control_points, seed=seed,
                              options=options)
    s = svc.settings
    points, info, filename = await read_points(svc, file, seed)
    stem = PurePath(filename).stem
    spec_name = (name or "").strip() or stem
    if not spec_name:
        raise Invalid("name: give a specimen name (the file name has none)")
    req.update(name=spec_name, label=label or None, meta=meta_d, filename=filename,
               info=info, space=chosen_space)
    await run_in_threadpool(fitting.check_points_for_fit, points, req)
    if background or req["model"] == "extended" or len(points) > s.sync_max_points:
        return job_accepted(svc.jobs.submit("ingest", points, req))
    out = await run_in_threadpool(fitting.ingest, svc.library, points, req)
    return JSONResponse(out, status_code=201 if out["status"] == "stored" else 200)


@router.get("", dependencies=ReadAuth, summary="List specimens (keyset pagination)",
            response_model=SpecimensPage, response_model_exclude_unset=True, responses=ERRORS)
async def list_specimens(
    svc: ServicesDep,
    after: Annotated[int | None, Query(
        ge=0, le=MAX_INT,
        description="Return specimens with id > after (the previous page's next_after)")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    label: Annotated[str | None, Query(max_length=255)] = None,
) -> dict[str, Any]:
    """``{"specimens": [...], "next_after": id or null}``; pass ``next_after`` as ``after``."""
    page = await run_in_threadpool(svc.library.list_specimens, label=label, after=after,
                                   limit=limit)
    nxt = page["next_after"]
    return {**page, "limit": limit,
            "next": None if nxt is None else f"/specimens?after={nxt}&limit={limit}"
            + (f"&label={label}" if label else "")}


@router.get("/{specimen_id}", dependencies=ReadAuth, summary="One specimen with its fits",
            response_model=SpecimenPublic, response_model_exclude_unset=True, responses=ERRORS)
async def get_specimen(svc: ServicesDep, specimen_id: SpecimenId) -> dict[str, Any]:
    return await run_in_threadpool(svc.library.get_specimen, specimen_id)


class LabelUpdate(BaseModel):
    """Body of ``PATCH /specimens/{specimen_id}``."""

    model_config = ConfigDict(extra="forbid")
    label: str | None = Field(min_length=1, max_length=255,
                              description="The new label; null removes it")


@router.patch("/{specimen_id}", dependencies=WriteAuth, summary="Relabel a specimen",
              response_model=LabelChanged, response_model_exclude_unset=True, responses=ERRORS)
async def patch_specimen(svc: ServicesDep, specimen_id: SpecimenId,
                         body: LabelUpdate) -> dict[str, Any]:
    """``{"specimen_id", "name", "label", "previous"}``; searches filtered by label see the
    new label at once."""
    return await run_in_threadpool(svc.library.set_label, specimen_id, body.label)


@router.delete("/{specimen_id}", dependencies=WriteAuth,
               summary="Delete a specimen with its scans, fits and index vectors",
               response_model=SpecimenDeleted, response_model_exclude_unset=True, responses=ERRORS)
async def delete_specimen(svc: ServicesDep, specimen_id: SpecimenId) -> dict[str, Any]:
    out = await run_in_threadpool(svc.library.delete_specimen, specimen_id)
    ids = set(out.get("fit_ids", []))
    svc.cache.drop(lambda key: key[1] in ids)
    return {"deleted": True, **out}
