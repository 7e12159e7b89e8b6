"""Similarity search: by a stored fit (``GET``) or by an uploaded file (``POST``)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Query, UploadFile
from starlette.concurrency import run_in_threadpool

import shapelib
from index.errors import BadRequest
from index.worker import query_signature

from .. import fitting
from ..deps import (
    MAX_INT,
    ReadAuth,
    Services,
    ServicesDep,
    UploadReadAuth,
    read_upload,
)
from ..responses import FastJSONResponse
from ..schemas import ERRORS, SearchResults

router = APIRouter(prefix="/search", tags=["search"])

#: The largest ``k`` a search takes, and the longest label it filters on.
K_MAX = 1000
LABEL_MAX = 255
ALL_FITS_HELP = ("Every stored fit, reruns included (default: one result per specimen, its "
                 "nearest current fit)")


def _decorate(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for r in results:
        r["thumb_url"] = f"/fits/{r['fit_id']}/thumb.svg"
    return results


@router.get("", dependencies=ReadAuth, summary="Specimens most similar to a stored fit",
            response_model=SearchResults, response_model_exclude_unset=True, responses=ERRORS)
async def search_by_fit(
    svc: ServicesDep,
    fit_id: Annotated[int, Query(ge=1, le=MAX_INT, description="Query with this stored fit")],
    k: Annotated[int, Query(ge=1, le=K_MAX)] = 10,
    label: Annotated[str | None, Query(max_length=LABEL_MAX)] = None,
    all_fits: Annotated[bool, Query(description=ALL_FITS_HELP)] = False,
) -> FastJSONResponse:
    """``{"space", "query": {"fit_id"}, "results": [{"fit_id", "specimen_id", "name",
    "label", "distance", "rank", ...}]}``: one result per specimen (its nearest, current
    fit) unless ``all_fits``; the query fit, the original it reruns and that original's
    reruns are left out.

    Answered on the event loop when the index is current (a fraction of a millisecond), else
    in a thread (the index may first have to catch up with SQL)."""
    lib = svc.library
    body = lib.search_by_fit_now(fit_id, k=k, label=label, all_fits=all_fits)
    if body is None:
        body = await run_in_threadpool(lib.search_by_fit, fit_id, k=k, label=label,
                                       all_fits=all_fits)
    _decorate(body["results"])
    # plain JSON types already, so skip FastAPI's response encoding
    return FastJSONResponse(body)


def query_upload(svc: Services, data: bytes, filename: str, *, k: int, label: str | None,
                 space: str | None, all_fits: bool = False) -> dict[str, Any]:
    """Fit an uploaded file as the stored fits of the chosen space were, then search."""
    lib = svc.library
    limit = svc.settings.max_upload_bytes
    chosen, ref = lib.query_config(space=space, dim=None)
    samp = ref["sampling"] or {}
    load_kw = {"n_samples": int(samp.get("n_samples", svc.settings.mesh_samples)),
               "seed": int(samp.get("seed", 0))}
    pts, info = fitting.load_upload(data, filename, max_bytes=limit, **load_kw)
    if space is None and pts.shape[1] != ref["dim"]:  # e.g. a 2D outline in a 3D library
        chosen, ref = lib.query_config(space=None, dim=int(pts.shape[1]))
        samp = ref["sampling"] or {}
        pts, info = fitting.load_upload(
            data, filename, max_bytes=limit,
            n_samples=int(samp.get("n_samples", svc.settings.mesh_samples)),
            seed=int(samp.get("seed", 0)))
    try:  # in a time-limited child; in the stored fits' space (maybe not the core's default)
        qsig, fitted = lib.isolated(query_signature, lib.core, pts, ref["fit_kwargs"], chosen)
    except (shapelib.ShapelibError, ValueError) as exc:
        raise BadRequest(f"the query fit: {str(exc).splitlines()[0]}") from None
    results = lib.search(qsig, space=chosen, k=k, label=label, all_fits=all_fits)
    return {"space": chosen,
            "query": {"source": info.get("source"), "n_points": int(len(pts)),
                      "fit_kwargs": ref["fit_kwargs"], "eof": fitted["eof"],
                      "params": fitted["params"]},
            "results": _decorate(results)}


@router.post("", dependencies=UploadReadAuth, summary="Specimens most similar to an uploaded file",
             response_model=SearchResults, response_model_exclude_unset=True, responses=ERRORS)
async def search_by_file(
    svc: ServicesDep,
    file: Annotated[UploadFile, File(description="Mesh or point file")],
    k: Annotated[int, Form(ge=1, le=K_MAX)] = 10,
    label: Annotated[str | None, Form(max_length=LABEL_MAX)] = None,
    space: Annotated[str | None, Form(max_length=64, description="Signature space to search "
                                      "(default: the one with most fits of the file's "
                                      "dimension; GET /spaces)")] = None,
    all_fits: Annotated[bool, Form(description=ALL_FITS_HELP)] = False,
) -> dict[str, Any]:
    """The file is fitted with the configuration of the stored fits (nothing is stored);
    one result per specimen unless ``all_fits``."""
    data = await read_upload(file, svc.settings.max_upload_bytes)
    return await run_in_threadpool(query_upload, svc, data, file.filename or "", k=k,
                                   label=label or None, space=space or None,
                                   all_fits=all_fits)
