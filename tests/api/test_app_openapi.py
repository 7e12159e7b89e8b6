"""Issue 15 item 8: every JSON route declares a response schema in the OpenAPI document, errors
have the common shape, and /redoc serves a reference page."""

from __future__ import annotations

from typing import Any

#: Routes whose answer is not JSON (files, pages, redirects).
NOT_JSON = {"/", "/ui", "/docs", "/docs/routes", "/redoc", "/vendor/plotly.min.js",
            "/fits/{fit_id}/mesh", "/fits/{fit_id}/plot.png", "/fits/{fit_id}/thumb.svg"}


def test_every_json_route_has_a_response_model(client: Any) -> None:
    schema = client.get("/openapi.json").json()
    comps = schema["components"]["schemas"]
    missing = []
    for path, ops in schema["paths"].items():
        if path in NOT_JSON:
            continue
        for method, op in ops.items():
            ok = [code for code, resp in op["responses"].items() if code.startswith("2")
                  and "$ref" in resp.get("content", {}).get("application/json", {})
                  .get("schema", {})]
            if not ok:
                missing.append(f"{method.upper()} {path}")
            else:
                for code in ok:
                    ref = op["responses"][code]["content"]["application/json"]["schema"]["$ref"]
                    assert comps[ref.rsplit("/", 1)[1]]["properties"], (path, code)
            if "4XX" not in op["responses"] and path != "/health":  # health cannot fail
                missing.append(f"{method.upper()} {path} (errors)")
    assert missing == []


def test_upload_documents_stored_exists_and_queued(client: Any) -> None:
    op = client.get("/openapi.json").json()["paths"]["/specimens"]["post"]["responses"]
    refs = {code: op[code]["content"]["application/json"]["schema"]["$ref"].rsplit("/", 1)[1]
            for code in ("200", "201", "202")}
    assert refs == {"200": "Stored", "201": "Stored", "202": "JobAccepted"}


def test_search_hit_distance_is_explained(client: Any) -> None:
    hit = client.get("/openapi.json").json()["components"]["schemas"]["SearchHit"]
    assert "Euclidean" in hit["properties"]["distance"]["description"]


def test_redoc_page(client: Any) -> None:
    r = client.get("/redoc")
    assert r.status_code == 200 and "<redoc spec-url='/openapi.json'>" in r.text
    assert "/docs/routes" in r.text  # the fallback without network or JavaScript
