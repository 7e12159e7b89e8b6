"""Similarity search: by a stored fit (``GET``) or by an uploaded file (``POST``)."""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import parse_qsl

from fastapi import APIRouter, File, Form, Query, UploadFile
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.routing import Match, Route
from starlette.types import Scope

import shapelib
from index.errors import BadRequest
from index.records import signature_in

from .. import fitting
from ..deps import MAX_INT, ReadAuth, Services, ServicesDep, read_upload
from ..responses import FastJSONResponse

router = APIRouter(prefix="/search", tags=["search"])

#: The largest ``k`` a search takes, and the longest label it filters on.
K_MAX = 1000
LABEL_MAX = 255


def _decorate(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for r in results:
        r["thumb_url"] = f"/fits/{r['fit_id']}/thumb.svg"
    return results


@router.get("", dependencies=ReadAuth, summary="Specimens most similar to a stored fit")
async def search_by_fit(
    svc: ServicesDep,
    fit_id: Annotated[int, Query(ge=1, le=MAX_INT, description="Query with this stored fit")],
    k: Annotated[int, Query(ge=1, le=K_MAX)] = 10,
    label: Annotated[str | None, Query(max_length=LABEL_MAX)] = None,
) -> FastJSONResponse:
    """``{"space", "query": {"fit_id"}, "results": [{"fit_id", "specimen_id", "name",
    "label", "distance", "rank", ...}]}``; the query fit itself is left out."""
    return await _search_response(svc.library, fit_id, k, label)


async def _search_response(lib: Any, fit_id: int, k: int, label: str | None
                           ) -> FastJSONResponse:
    """The body of ``GET /search`` (both routes)."""
    # The hot path: answered on the event loop when the index is current (a fraction of a
    # millisecond), else in a thread (it may have to catch up with SQL first).
    body = lib.search_by_fit_now(fit_id, k=k, label=label)
    if body is None:
        body = await run_in_threadpool(lib.search_by_fit, fit_id, k=k, label=label)
    _decorate(body["results"])
    # plain JSON types already, so skip FastAPI's response encoding
    return FastJSONResponse(body)


# ----------------------------------------------------------------------------- lean path
_SCOPE_KEY = "shapelib.search_by_fit"


def _plain_query(scope: Scope) -> tuple[int, int, str | None] | None:
    """``(fit_id, k, label)`` when the request is a plain ``GET /search``, else None.

    Plain: method GET; the query string holds ``fit_id`` and optionally ``k`` and ``label``,
    each once, the numbers as unsigned ASCII decimals within the route's bounds and the label
    1 to 255 characters (decoded as Starlette decodes it), and nothing else; reads need no key
    and no dependency is overridden (``app.dependency_overrides``).
    Every such request is one that :func:`search_by_fit` accepts, with the same values; any
    other (an empty label, a bad number, a key to check...) is left to it, so its validation
    and errors stay FastAPI's.
    """
    if scope["method"] != "GET":
        return None
    app = scope.get("app")
    svc = getattr(getattr(app, "state", None), "services", None)
    if svc is None or svc.settings.api_key_reads or getattr(app, "dependency_overrides", None):
        return None  # a key to check, or dependencies replaced (auth among them): FastAPI's
    try:  # as starlette.datastructures.QueryParams parses it, but refusing malformed fields
        pairs = parse_qsl(scope.get("query_string", b"").decode("latin-1"),
                          keep_blank_values=True, strict_parsing=True)
    except ValueError:
        return None
    got: dict[str, str] = {}
    for key, value in pairs:
        if key not in ("fit_id", "k", "label") or key in got:
            return None
        if key != "label" and not (value.isascii() and value.isdigit()):
            return None
        got[key] = value
    if "fit_id" not in got or len(got["fit_id"]) > 19 or len(got.get("k", "")) > 4:
        return None
    fit_id, k = int(got["fit_id"]), int(got.get("k", "10"))
    label = got.get("label")
    if not (1 <= fit_id <= MAX_INT and 1 <= k <= K_MAX):
        return None
    if label is not None and not 1 <= len(label) <= LABEL_MAX:
        return None
    return fit_id, k, label


class LeanSearchRoute(Route):
    """``GET /search?fit_id=&k=&label=`` without FastAPI's per-request dependency and parameter
    machinery (about 0.2 ms of the ~1 ms a search costs the server; the benchmark's 16
    clients queue on it).

    It matches only the plain requests of :func:`_plain_query` and answers them exactly as
    :func:`search_by_fit` would (same body, same response class); every other request
    falls through to that route.  Not in the OpenAPI schema: the documented route is the
    one it stands in for.
    """

    def __init__(self) -> None:
        super().__init__("/search", self._endpoint, methods=["GET"], include_in_schema=False)

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        match, child = super().matches(scope)
        if match is not Match.FULL:
            return Match.NONE, {}
        plain = _plain_query(scope)
        if plain is None:
            return Match.NONE, {}
        return Match.FULL, {**child, _SCOPE_KEY: plain}

    @staticmethod
    async def _endpoint(request: Request) -> FastJSONResponse:
        fit_id, k, label = request.scope[_SCOPE_KEY]
        return await _search_response(request.app.state.services.library, fit_id, k, label)


def query_upload(svc: Services, data: bytes, filename: str, *, k: int, label: str | None,
                 space: str | None) -> dict[str, Any]:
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
    res = shapelib.fit(pts, **ref["fit_kwargs"])
    try:  # in the stored fits' space, which need not be the core's default
        qsig, _ = signature_in(shapelib, res, chosen)
    except (shapelib.ShapelibError, ValueError) as exc:
        raise BadRequest(f"the query fit: {str(exc).splitlines()[0]}") from None
    results = lib.search(qsig, space=chosen, k=k, label=label)
    return {"space": chosen,
            "query": {"source": info.get("source"), "n_points": int(len(pts)),
                      "fit_kwargs": ref["fit_kwargs"], "eof": float(res.eof),
                      "params": res.params.to_dict()},
            "results": _decorate(results)}


@router.post("", dependencies=ReadAuth, summary="Specimens most similar to an uploaded file")
async def search_by_file(
    svc: ServicesDep,
    file: Annotated[UploadFile, File(description="Mesh or point file")],
    k: Annotated[int, Form(ge=1, le=K_MAX)] = 10,
    label: Annotated[str | None, Form(max_length=LABEL_MAX)] = None,
    space: Annotated[str | None, Form(max_length=64)] = None,
) -> dict[str, Any]:
    """The file is fitted with the configuration of the stored fits (nothing is stored)."""
    data = await read_upload(file, svc.settings.max_upload_bytes)
    return await run_in_threadpool(query_upload, svc, data, file.filename or "", k=k,
                                   label=label or None, space=space or None)
