"""Errors of the HTTP layer and the handlers that render every error as one JSON shape::

    {"error": {"code": "not_found", "message": "no fit with id 7", "status": 404}}

Library errors keep their own ``status`` (:class:`shapelib.ShapelibError`,
:class:`index.StoreError`); request validation becomes 422 in the same shape; anything else is
a 500 whose message does not leak internals (the traceback goes to the server log).
"""

from __future__ import annotations

import logging
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from index.errors import ReadOnlyStorage, ShuttingDown, StorageFull, StoreError
from shapelib.errors import ShapelibError

log = logging.getLogger("shapelib.api")

_CODES = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
          405: "method_not_allowed", 408: "request_timeout", 409: "conflict",
          413: "payload_too_large",
          415: "unsupported_media_type", 422: "validation_error", 429: "too_many_requests",
          500: "internal_error", 501: "not_implemented", 503: "unavailable",
          507: "insufficient_storage"}


class ApiError(Exception):
    """Base class of the errors the HTTP layer raises itself; ``status`` is the HTTP status."""

    status: int = 400
    code: str | None = None

    def __init__(self, message: str, *, status: int | None = None) -> None:
        super().__init__(message)
        if status is not None:
            self.status = status


class Unauthorized(ApiError):
    """The request needs a valid ``X-API-Key`` header."""

    status = 401


class NotFound(ApiError):
    """No such resource."""

    status = 404


class Invalid(ApiError):
    """A request parameter is malformed or out of range (the message names it)."""

    status = 422


class UploadTooLarge(StarletteHTTPException):
    """The request body is larger than ``SHAPELIB_MAX_UPLOAD_MB``.

    An ``HTTPException`` so that FastAPI's body parser re-raises it unchanged when it comes out
    of the middle of a multipart stream.
    """

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body exceeds the upload limit of {limit:,} bytes "
                              f"({limit / 1e6:g} MB; set SHAPELIB_MAX_UPLOAD_MB)")


class BodyTimeout(StarletteHTTPException):
    """The client sent no part of the request body for too long (408; slow-body clients
    would otherwise hold connections open indefinitely)."""

    def __init__(self, idle_s: float) -> None:
        super().__init__(408, f"the request body stalled for {idle_s:g} s; send it faster",
                         headers={"Connection": "close"})


class NotAvailable(ApiError):
    """A feature whose optional module or dependency is not installed."""

    status = 501


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def error_body(status: int, message: str, code: str | None = None) -> dict[str, Any]:
    """The JSON body of every error response."""
    return {"error": {"code": code or _CODES.get(status, "error"), "message": message,
                      "status": status}}


def error_response(status: int, message: str, code: str | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    """A :class:`JSONResponse` in the common error shape."""
    return JSONResponse(error_body(status, message, code), status_code=status, headers=headers)


def _first_line(exc: BaseException) -> str:
    s = str(exc)
    return s.splitlines()[0] if s else type(exc).__name__


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ()) if p not in ("body",)]
        where = ".".join(loc) if loc else "request"
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def install_handlers(app: FastAPI) -> None:
    """Register the handlers that map every exception to the common JSON shape."""

    @app.exception_handler(ApiError)
    async def _api(_: Request, exc: ApiError) -> JSONResponse:
        headers = {"WWW-Authenticate": "X-API-Key"} if exc.status == 401 else None
        return error_response(exc.status, _first_line(exc), exc.code, headers)

    @app.exception_handler(ShapelibError)
    async def _core(_: Request, exc: ShapelibError) -> JSONResponse:
        return error_response(int(getattr(exc, "status", 400)), _first_line(exc),
                              _snake(type(exc).__name__.removesuffix("Error")))

    @app.exception_handler(StoreError)
    async def _store(_: Request, exc: StoreError) -> JSONResponse:
        status = int(getattr(exc, "status", 500))
        if isinstance(exc, StorageFull | ReadOnlyStorage | ShuttingDown):
            log.warning("store error: %s", _first_line(exc))  # a condition, not a bug
        elif status >= 500:
            log.error("store error: %s", exc, exc_info=exc)
        return error_response(status, _first_line(exc), _snake(type(exc).__name__))

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(422, _validation_message(exc), "validation_error")

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        msg = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return error_response(exc.status_code, msg, None, dict(exc.headers or {}) or None)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return error_response(500, f"internal error ({type(exc).__name__}); see the server log")


__all__ = ["ApiError", "BodyTimeout", "Invalid", "NotAvailable", "NotFound", "Unauthorized",
           "UploadTooLarge", "error_body", "error_response", "install_handlers"]
