"""Dependencies of the routes: the services of one app, API-key checks, upload reading, and the
ASGI middleware that enforces the upload size limit while the body streams in."""

from __future__ import annotations

import asyncio
import hmac
import threading
from collections import OrderedDict
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Annotated, Any

from fastapi import Depends, Request, Security, UploadFile
from fastapi.security import APIKeyHeader

from .errors import BodyTimeout, Invalid, Unauthorized, UploadTooLarge, error_body
from .jobs import JobRunner, JobStore
from .settings import ApiSettings
from .storage import Library

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class LRU:
    """A small thread-safe least-recently-used cache (rendered plots and thumbnails)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._d: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Any) -> Any:
        with self._lock:
            if key in self._d:
                self._d.move_to_end(key)
                return self._d[key]
        return None

    def put(self, key: Any, value: Any) -> None:
        if self.size <= 0:
            return
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)

    def drop(self, pred: Callable[[Any], bool]) -> None:
        with self._lock:
            for k in [k for k in self._d if pred(k)]:
                del self._d[k]


#: Largest integer the stores take (SQL BIGINT): ids, cursors and seeds above it get a 422.
MAX_INT = 2**63 - 1


def clean_filename(filename: str | None) -> str:
    """The base name of an uploaded file, without directories or control characters (NUL...).

    Client file names are untrusted: ``../../etc/passwd.ply`` becomes ``passwd.ply`` and
    ``scan\x00.ply`` becomes ``scan.ply``; nothing is ever written under that name.
    """
    base = PurePath((filename or "").replace("\\", "/")).name
    return "".join(ch for ch in base if ch.isprintable())


@dataclass
class Services:
    """What one app instance works with (built by :func:`api.app.create_app`)."""

    settings: ApiSettings
    library: Library
    job_store: JobStore
    jobs: JobRunner
    cache: LRU = field(default_factory=lambda: LRU(64))


# The dependencies below are ``async def`` although they never await: FastAPI runs a plain
# ``def`` dependency in a worker thread, and two thread hops per request made up most of the
# cost of a search under 16 concurrent clients (threads queueing on the GIL).
async def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]

api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="Needed for writes when SHAPELIB_API_KEY is set "
                                          "(and for reads with SHAPELIB_API_KEY_READS=1).")


def _check(settings: ApiSettings, given: str | None) -> None:
    expected = settings.key()
    if expected is None:
        return
    if not given or not hmac.compare_digest(given.encode(), expected.encode()):
        raise Unauthorized("missing or wrong API key: send it in the X-API-Key header")


async def require_write(request: Request, key: str | None = Security(api_key_header)) -> None:
    """Writes need the API key whenever one is configured."""
    _check(request.app.state.services.settings, key)


async def require_read(request: Request, key: str | None = Security(api_key_header)) -> None:
    """Reads of stored data need the key only with ``api_key_reads``."""
    settings = request.app.state.services.settings
    if settings.api_key_reads:
        _check(settings, key)


WriteAuth = [Depends(require_write)]
ReadAuth = [Depends(require_read)]


async def one_value_per_field(request: Request) -> None:
    """A multipart form that repeats a field (two files under ``file``) is a 422, not "the
    last one wins".  Reads the form FastAPI has already parsed (Starlette caches it)."""
    if not request.headers.get("content-type", "").startswith("multipart/"):
        return
    form = await request.form()
    seen: set[str] = set()
    for key, _ in form.multi_items():
        if key in seen:
            raise Invalid(f"{key}: the form gives this field more than once; send one")
        seen.add(key)


#: Dependencies of the upload routes: the key check, then one value per form field.
UploadWriteAuth = [*WriteAuth, Depends(one_value_per_field)]
UploadReadAuth = [*ReadAuth, Depends(one_value_per_field)]


async def read_upload(file: UploadFile, limit: int) -> bytes:
    """The content of an uploaded file, refused (413) past ``limit`` bytes."""
    chunks = []
    total = 0
    while True:
        chunk = await file.read(1 << 20)
        if not chunk:
            break
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(limit)
        chunks.append(chunk)
    data = b"".join(chunks)
    if not data:
        raise Invalid(f"file {file.filename or '(unnamed)'} is empty")
    return data


class BodyLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` with 413, counting bytes as they arrive, and
    bodies that stall for ``idle_s`` seconds between two chunks with 408.

    A ``Content-Length`` over the limit is refused before any byte is read; otherwise (chunked
    uploads, or a lying header) the wrapped ``receive`` raises :class:`UploadTooLarge` as soon
    as the running total passes the limit, which FastAPI's body parser re-raises unchanged.
    """

    def __init__(self, app: ASGIApp, max_bytes: int, idle_s: float = 30.0) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.idle_s = idle_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > limit:
                    await _send_json(send, 413, error_body(413, str(UploadTooLarge(limit)
                                                                     .detail)))
                    return
        seen = 0
        complete = False

        async def limited() -> Message:
            nonlocal seen, complete
            if complete:  # after the body: waits for a disconnect, however long the work
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), self.idle_s)
            except TimeoutError:
                raise BodyTimeout(self.idle_s) from None
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise UploadTooLarge(limit)
                complete = not message.get("more_body", False)
            return message

        await self.app(scope, limited, send)


class KeyFirstMiddleware:
    """Check the API key of a write route before its body is read (401 and the connection
    closed), so that a client without the key cannot make the server receive and parse an
    upload.  ``routes`` are the app's API routes (of its routers); a route needs the key when
    it depends on :func:`require_write` (or :func:`require_read` with ``api_key_reads``).
    The dependency check on the route stays: this only answers earlier."""

    def __init__(self, app: ASGIApp, fastapi_app: Any, routes: list[Any]) -> None:
        self.app = app
        self.fastapi_app = fastapi_app
        self.routes = routes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope.get("method") not in ("GET", "HEAD", "OPTIONS"):
            settings: ApiSettings = self.fastapi_app.state.services.settings
            if settings.key() is not None and self._needs_key(scope, settings):
                given = next((v.decode("latin-1") for k, v in scope.get("headers", ())
                              if k == b"x-api-key"), None)
                try:
                    _check(settings, given)
                except Unauthorized as exc:
                    await _send_json(send, 401, error_body(401, str(exc)),
                                     {"www-authenticate": "X-API-Key"})
                    return
        await self.app(scope, receive, send)

    def _needs_key(self, scope: Scope, settings: ApiSettings) -> bool:
        from starlette.routing import Match

        guards = (require_write, require_read) if settings.api_key_reads else (require_write,)
        for route in self.routes:
            match, _ = route.matches(scope)
            if match == Match.FULL:
                deps = getattr(route, "dependencies", ()) or ()
                return any(getattr(d, "dependency", None) in guards for d in deps)
        return False


async def _send_json(send: Send, status: int, body: dict[str, Any],
                     headers: dict[str, str] | None = None) -> None:
    import json

    data = json.dumps(body).encode()
    extra = [(k.encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(data)).encode()),
                            (b"connection", b"close"), *extra]})
    await send({"type": "http.response.body", "body": data})


__all__ = ["LRU", "BodyLimitMiddleware", "KeyFirstMiddleware", "ReadAuth", "Services",
           "ServicesDep", "UploadReadAuth", "UploadWriteAuth", "WriteAuth", "get_services",
           "one_value_per_field", "read_upload", "require_read", "require_write"]


async def read_points(svc: Services, file: UploadFile, seed: int
                      ) -> tuple[Any, dict[str, Any], str]:
    """Read an upload within the size limit and parse it off the event loop.

    Returns ``(points (N, d), provenance info, cleaned file name)``; a bad file raises the
    core's one-line error before anything is stored.
    """
    from starlette.concurrency import run_in_threadpool

    from . import fitting

    s = svc.settings
    data = await read_upload(file, s.max_upload_bytes)
    filename = clean_filename(file.filename)
    points, info = await run_in_threadpool(fitting.load_upload, data, filename,
                                           n_samples=s.mesh_samples, seed=seed,
                                           max_bytes=s.max_upload_bytes)
    return points, info, filename
