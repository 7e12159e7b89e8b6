"""The web interface and offline documentation: the single-page UI, plotly.js from the
installed plotly package, and ``/docs`` (Swagger UI from the ``swagger-ui-bundle`` package when
installed, else a plain local page listing the routes of the OpenAPI schema)."""

from __future__ import annotations

import html
from functools import lru_cache
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

import shapelib

from ..errors import NotFound

router = APIRouter(include_in_schema=False)

HERE = Path(__file__).resolve().parent.parent
TEMPLATES = HERE / "templates"
STATIC = HERE / "static"


def plotly_js() -> Path | None:
    """``plotly.min.js`` shipped inside the installed plotly Python package."""
    try:
        import plotly
    except ImportError:
        return None
    p = Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"
    return p if p.is_file() else None


def swagger_dir() -> Path | None:
    """Swagger UI assets of the ``swagger-ui-bundle`` package, when installed."""
    try:
        import swagger_ui_bundle
    except ImportError:
        return None
    p = Path(str(swagger_ui_bundle.swagger_ui_path))
    return p if (p / "swagger-ui-bundle.js").is_file() else None


@lru_cache(maxsize=1)
def _index_html() -> str:
    return (TEMPLATES / "index.html").read_text(encoding="utf-8").replace(
        "{{VERSION}}", html.escape(shapelib.__version__))


@router.get("/")
def root() -> RedirectResponse:
    """Redirect to the web interface."""
    return RedirectResponse("/ui", status_code=307)


@router.get("/ui")
def ui() -> HTMLResponse:
    """The single-page web interface (generate, recover, search, library, specimen)."""
    return HTMLResponse(_index_html(), headers={"Cache-Control": "no-cache"})


@router.get("/vendor/plotly.min.js")
def plotly_route() -> Response:
    """Plotly for the web interface, from the installed plotly package."""
    p = plotly_js()
    if p is None:
        raise NotFound("plotly.min.js not found: install the plotly Python package")
    return FileResponse(p, media_type="text/javascript",
                        headers={"Cache-Control": "max-age=86400"})


@router.get("/docs")
def docs(request: Request) -> HTMLResponse:
    """Swagger UI served from local assets, or the plain route list."""
    if swagger_dir() is None:
        return docs_routes(request)
    return get_swagger_ui_html(openapi_url="/openapi.json", title="shapelib API",
                               swagger_js_url="/docs/assets/swagger-ui-bundle.js",
                               swagger_css_url="/docs/assets/swagger-ui.css",
                               swagger_favicon_url="/static/favicon.svg")


#: ReDoc's standalone bundle (no Python package ships it); offline, the page falls back to
#: the plain route list.
REDOC_JS = "https://cdn.jsdelivr.net/npm/redoc@2/bundles/redoc.standalone.js"


@router.get("/redoc")
def redoc() -> HTMLResponse:
    """ReDoc reference of the OpenAPI schema (the plain route list when ReDoc cannot load)."""
    body = ("<!doctype html><html><head><meta charset='utf-8'><title>shapelib API (ReDoc)"
            "</title><meta name='viewport' content='width=device-width, initial-scale=1'>"
            "<link rel='icon' href='/static/favicon.svg'></head><body>"
            "<noscript>ReDoc needs JavaScript: see <a href='/docs/routes'>the route list"
            "</a>.</noscript><redoc spec-url='/openapi.json'></redoc>"
            f"<script src='{REDOC_JS}' onerror=\"location.replace('/docs/routes')\">"
            "</script></body></html>")
    return HTMLResponse(body)


@router.get("/docs/routes")
def docs_routes(request: Request) -> HTMLResponse:
    """Every route of the OpenAPI schema with its summary (no JavaScript, no network)."""
    schema: dict[str, Any] = request.app.openapi()
    rows = []
    for path, ops in sorted(schema.get("paths", {}).items()):
        for method, op in ops.items():
            params = ", ".join(p["name"] for p in op.get("parameters", []))
            rows.append(f"<tr><td><code>{method.upper()}</code></td><td><code>"
                        f"{html.escape(path)}</code></td><td>{html.escape(op.get('summary', ''))}"
                        f"</td><td>{html.escape(params)}</td></tr>")
    body = (f"<!doctype html><html><head><meta charset='utf-8'><title>shapelib API routes"
            f"</title><link rel='stylesheet' href='/static/app.css'></head><body class='doc'>"
            f"<h1>shapelib API {html.escape(schema['info']['version'])}</h1><p>Schema: "
            f"<a href='/openapi.json'>/openapi.json</a>. Errors are "
            f"<code>{{\"error\": {{\"code\", \"message\", \"status\"}}}}</code>.</p>"
            f"<table><tr><th>method</th><th>path</th><th>summary</th><th>parameters</th></tr>"
            f"{''.join(rows)}</table></body></html>")
    return HTMLResponse(body)
