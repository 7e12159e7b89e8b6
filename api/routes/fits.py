"""Fits: listing, one fit (parameters, signature, provenance), mesh download, plots,
thumbnails, drawing geometry and reruns."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from .. import geometry
from ..deps import MAX_INT, ReadAuth, Services, ServicesDep, WriteAuth
from ..errors import error_body
from ..schemas import ERRORS, FitGeometry, FitPublic, FitsPage, Rerun

router = APIRouter(prefix="/fits", tags=["fits"])

FitId = Annotated[int, Path(ge=1, le=MAX_INT, description="Fit (experiment) id")]


@router.get("", dependencies=ReadAuth, summary="List fits (keyset pagination)",
            response_model=FitsPage, response_model_exclude_unset=True, responses=ERRORS)
async def list_fits(
    svc: ServicesDep,
    after: Annotated[int | None, Query(ge=0, le=MAX_INT)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    label: Annotated[str | None, Query(max_length=255)] = None,
    specimen_id: Annotated[int | None, Query(ge=1, le=MAX_INT)] = None,
    all_fits: Annotated[bool, Query(description="Every stored fit, reruns included "
                                    "(default: each specimen's current fit)")] = False,
) -> dict[str, Any]:
    """``{"fits": [...], "next_after": id or null}``: each specimen's current fit (its newest)
    unless ``all_fits``."""
    rows = await run_in_threadpool(svc.library.list_fits, label=label, after=after,
                                   limit=limit + 1, specimen_id=specimen_id, all_fits=all_fits)
    page = rows[:limit]
    return {"fits": page, "limit": limit,
            "next_after": page[-1]["fit_id"] if len(rows) > limit else None}


@router.get("/{fit_id}", dependencies=ReadAuth,
            summary="One fit: parameters, signature and provenance",
            response_model=FitPublic, response_model_exclude_unset=True, responses=ERRORS)
async def get_fit(svc: ServicesDep, fit_id: FitId) -> dict[str, Any]:
    return await run_in_threadpool(svc.library.get_fit, fit_id)


def _params(svc: Services, fit_id: int) -> tuple[dict[str, Any], Any]:
    fit = svc.library.get_fit(fit_id)
    return fit, geometry.params_of_fit(fit)


@router.get("/{fit_id}/mesh", dependencies=ReadAuth, summary="The fitted model as a mesh file",
            response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}}}, **ERRORS})
async def get_mesh(
    svc: ServicesDep, fit_id: FitId,
    format: Annotated[Literal["ply", "obj", "stl", "glb"], Query()] = "ply",
    resolution: Annotated[int, Query(ge=4, le=256)] = 64,
) -> Response:
    """PLY, OBJ, STL or GLB of the model (2D outlines are extruded to a thin prism)."""
    def work() -> tuple[bytes, str]:
        _, params = _params(svc, fit_id)
        return geometry.mesh_file(params, format, resolution)

    data, media = await run_in_threadpool(work)
    return Response(data, media_type=media, headers={
        "Content-Disposition": f'attachment; filename="fit-{fit_id}.{format}"'})


@router.get("/{fit_id}/plot.png", dependencies=ReadAuth, summary="PNG plot of the fit",
            response_class=Response, responses={200: {"content": {"image/png": {}}}, **ERRORS})
async def get_plot(
    svc: ServicesDep, fit_id: FitId,
    kind: Annotated[Literal["fit", "controls", "history"], Query()] = "fit",
) -> Response:
    """``fit``: the model over the stored points; ``controls``: the exponent splines;
    ``history``: EOF per level of an extended fit."""
    key = ("plot", fit_id, kind)
    png = svc.cache.get(key)
    if png is None:
        def work() -> bytes:
            fit, params = _params(svc, fit_id)
            pts = svc.library.scan_points(fit["scan_id"]) if kind == "fit" else None
            title = f"fit {fit_id}: {fit['name']} ({fit['model']})"
            return geometry.plot_png(params, pts, kind, fit.get("metrics", {}).get("history"),
                                     title=title)

        png = await run_in_threadpool(work)
        svc.cache.put(key, png)
    return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=60"})


@router.get("/{fit_id}/thumb.svg", dependencies=ReadAuth, summary="Small SVG rendering",
            response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}, **ERRORS})
async def get_thumb(svc: ServicesDep, fit_id: FitId,
                    size: Annotated[int, Query(ge=16, le=512)] = 96) -> Response:
    key = ("thumb", fit_id, size)
    svg = svc.cache.get(key)
    if svg is None:
        def work() -> str:
            return geometry.thumbnail_svg(_params(svc, fit_id)[1], size)

        svg = await run_in_threadpool(work)
        svc.cache.put(key, svg)
    return Response(svg, media_type="image/svg+xml", headers={"Cache-Control": "max-age=60"})


@router.get("/{fit_id}/geometry", dependencies=ReadAuth,
            summary="Model geometry, exponent splines and a subsample of the data, as JSON",
            response_model=FitGeometry, response_model_exclude_unset=True, responses=ERRORS)
async def get_geometry(
    svc: ServicesDep, fit_id: FitId,
    resolution: Annotated[int, Query(ge=4, le=128)] = 32,
    points: Annotated[int, Query(ge=0, le=20000, description="Data points to include")] = 2000,
) -> dict[str, Any]:
    """What the web UI draws: ``geometry`` (mesh or polyline), ``splines``, ``points``."""
    def work() -> dict[str, Any]:
        fit, params = _params(svc, fit_id)
        out: dict[str, Any] = {"fit_id": fit_id, "model": fit["model"],
                               "geometry": geometry.geometry(params, resolution),
                               "splines": geometry.splines(params)}
        if points:
            pts = svc.library.scan_points(fit["scan_id"])
            out["points"] = geometry.subsample(pts, points).round(6).tolist()
        return out

    return await run_in_threadpool(work)


@router.post("/{fit_id}/rerun", dependencies=WriteAuth,
             summary="Re-execute a stored fit from its stored points and resolved recipe",
             response_model=Rerun, response_model_exclude_unset=True,
             responses={**ERRORS, 409: {"description": "strict=true and the rerun does not "
                                              "match: the error body with the report under "
                                              "\"rerun\""}})
async def rerun(
    svc: ServicesDep, fit_id: FitId,
    strict: Annotated[bool, Query(description="Answer 409 (with the report) when the rerun "
                                  "does not match")] = False,
) -> Any:
    """The rerun report: ``match`` (true when every parameter and signature entry agrees
    within the store's rerun tolerance), ``identical`` (bit for bit), ``fit_id``,
    ``new_fit_id``, ``max_param_diff``, ``max_signature_diff``, ``eof_diff`` and
    ``differences`` (in words).  The rerun is stored as a new fit with ``rerun_of`` set,
    whether it matches or not; with ``strict=true`` a mismatch answers 409, the common error
    body with the report under ``"rerun"``."""
    rows = await run_in_threadpool(svc.library.rerun, fit_id)
    report = rows[0]
    if strict and not report["match"]:
        body = error_body(409, f"rerun of fit {fit_id} does not match: "
                               + "; ".join(report["differences"]), "rerun_mismatch")
        return JSONResponse({**body, "rerun": report}, status_code=409)
    return report
