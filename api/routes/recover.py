"""Recovery without storing: fit previews (always a job) and outlines from images."""

from __future__ import annotations

import os
import tempfile
from pathlib import PurePath
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, File, Form, UploadFile
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from .. import fitting
from ..deps import (
    MAX_INT,
    ServicesDep,
    UploadReadAuth,
    UploadWriteAuth,
    read_points,
    read_upload,
)
from ..errors import Invalid, NotAvailable
from ..schemas import ERRORS, JobAccepted, OutlinePublic
from .specimens import job_accepted

router = APIRouter(tags=["recovery"])


@router.post("/fit", dependencies=UploadWriteAuth, status_code=202,
             summary="Fit an uploaded file in a background job (nothing is stored)",
             response_model=JobAccepted, response_model_exclude_unset=True, responses=ERRORS)
async def fit_preview(
    svc: ServicesDep,
    file: Annotated[UploadFile, File(description="Mesh or point file")],
    model: Annotated[str | None, Form()] = None,
    control_points: Annotated[str | None, Form()] = None,
    seed: Annotated[int, Form(ge=0, le=MAX_INT)] = 0,
    options: Annotated[str | None, Form()] = None,
    name: Annotated[str | None, Form(max_length=255)] = None,
) -> JSONResponse:
    """Returns 202 with a ``job_id``; poll ``GET /jobs/{job_id}`` for progress (EOF per level,
    current control points) and the result (parameters, geometry, splines, data subsample).
    ``POST /jobs/{job_id}/save`` then stores it."""
    req = fitting.fit_request(model=model, control_points=control_points, seed=seed,
                              options=options)
    points, info, filename = await read_points(svc, file, seed)
    await run_in_threadpool(fitting.check_points_for_fit, points, req)
    stem = PurePath(filename).stem
    req.update(name=(name or "").strip() or stem, filename=filename, info=info)
    return job_accepted(svc.jobs.submit("fit", points, req))


@router.post("/outline", dependencies=UploadReadAuth,
             summary="Extract the outline of the main object in an image",
             response_model=OutlinePublic, response_model_exclude_unset=True, responses=ERRORS)
async def outline(
    svc: ServicesDep,
    file: Annotated[UploadFile, File(description="PNG, JPEG, TIFF or BMP image")],
    foreground: Annotated[str, Form(pattern="^(auto|dark|bright)$")] = "auto",
    threshold: Annotated[float | None, Form()] = None,
    scale: Annotated[float, Form(gt=0, description="World units per pixel")] = 1.0,
) -> dict[str, Any]:
    """``{"points": [[x, y], ...], "n_points"}`` (world y up); post them as a CSV file to
    ``/fit`` or ``/specimens``."""
    try:
        from shapelib.image import IMAGE_EXTENSIONS, outline_from_image
    except ImportError as exc:
        raise NotAvailable(f"outlines from images are not available ({exc})") from None
    data = await read_upload(file, svc.settings.max_upload_bytes)
    ext = os.path.splitext(file.filename or "")[1].lower()
    if ext not in IMAGE_EXTENSIONS:
        raise Invalid(f"file must be an image ({', '.join(IMAGE_EXTENSIONS)}), got "
                      f"{file.filename!r}")

    def work() -> np.ndarray:
        with tempfile.TemporaryDirectory(prefix="shapelib-img-") as d:
            p = os.path.join(d, "upload" + ext)
            with open(p, "wb") as fh:
                fh.write(data)
            try:
                return outline_from_image(p, foreground=foreground, threshold=threshold,
                                          calibration={"scale": scale})
            except ImportError as exc:
                raise NotAvailable(f"outlines need scikit-image ({exc})") from None

    pts = await run_in_threadpool(work)
    return {"n_points": int(len(pts)), "points": np.round(pts, 6).tolist()}
