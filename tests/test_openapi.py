"""/openapi.json of the real app: every route's request body and 2xx answer has a named schema.

Named: a `$ref` to a model in the components (or a list of one); a file answer names its
binary schema per media type. The WebSocket (/api/live/{run_id}) is outside OpenAPI; it is the
only route that may be, and tests/test_api.py reads its messages."""

from __future__ import annotations

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts
from fastapi.testclient import TestClient

from server.app import create_api
from server.settings import Settings

METHODS = ("get", "post", "put", "patch", "delete")


def routes(app):
    """(route, path with the routers' prefixes, methods) of every route of the app."""
    return [(c.route, c.path, c.methods or ()) for c in iter_route_contexts(app.router.routes)]


@pytest.fixture(scope="module")
def app():
    return create_api(Settings(database_url="sqlite://", operator_token="openapi-token"))


@pytest.fixture(scope="module")
def spec(app):
    with TestClient(app) as client:
        r = client.get("/openapi.json")
    assert r.status_code == 200
    return r.json()


def _named(schema: dict, components: dict) -> str | None:
    """The model a schema names, or None when it is anonymous."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return name if name in components else None
    if schema.get("type") == "array":
        return _named(schema.get("items") or {}, components)
    if schema.get("type") == "string" and schema.get("format") == "binary":
        return schema.get("title")
    return None


def unnamed(spec: dict) -> list[str]:
    """Every route whose request body or 2xx answer has no named schema."""
    components = spec.get("components", {}).get("schemas", {})
    bad = []
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            where = f"{method.upper()} {path}"
            body = (op.get("requestBody") or {}).get("content", {})
            for media, entry in body.items():
                if "json" in media and not _named(entry.get("schema") or {}, components):
                    bad.append(f"{where}: request body ({media})")
            answers = {code: r for code, r in op["responses"].items() if code.startswith("2")}
            if not answers:
                bad.append(f"{where}: no 2xx answer")
            for code, answer in answers.items():
                content = answer.get("content") or {}
                if code == "204":
                    if content:
                        bad.append(f"{where}: 204 with a body")
                    continue
                if not content:
                    bad.append(f"{where}: {code} without content")
                for media, entry in content.items():
                    if not _named(entry.get("schema") or {}, components):
                        bad.append(f"{where}: {code} {media}")
    return bad


def test_every_route_has_named_request_and_response_schemas(app, spec):
    assert unnamed(spec) == []
    documented = {(m, p) for p, ops in spec["paths"].items() for m in ops}
    served = {(m.lower(), path) for r, path, methods in routes(app) if isinstance(r, APIRoute) and r.include_in_schema
              for m in methods if m.lower() in METHODS}
    assert served == documented and len(served) >= 30


def test_bodies_are_documented_as_models(spec):
    paths, components = spec["paths"], spec["components"]["schemas"]
    body = lambda method, path: paths[path][method]["requestBody"]["content"]["application/json"]["schema"]  # noqa: E731
    assert body("post", "/api/tracks") == {"$ref": "#/components/schemas/TrackIn"}
    assert body("put", "/api/tracks/{track_id}") == {"$ref": "#/components/schemas/TrackIn"}
    assert body("post", "/api/runs") == {"$ref": "#/components/schemas/RunIn"}
    assert body("patch", "/api/runs/{run_id}") == {"$ref": "#/components/schemas/RunPatch"}
    # a study spec is read raw (JSON or TOML): its model is still in the components
    assert body("post", "/api/studies") == {"$ref": "#/components/schemas/StudySpec"}
    assert {"name", "track", "axes"} <= set(components["StudySpec"]["properties"])
    assert set(paths["/api/studies"]["post"]["requestBody"]["content"]) >= {"application/toml", "text/plain"}
    assert {"segments", "points", "width_m"} <= set(components["TrackIn"]["properties"])


def test_the_websocket_is_the_only_route_outside_openapi(app):
    assert [path for r, path, _ in routes(app) if isinstance(r, APIWebSocketRoute)] == ["/api/live/{run_id}"]
    assert [path for r, path, _ in routes(app) if isinstance(r, APIRoute) and not r.include_in_schema] == []


def test_file_answers_name_the_media_types_the_reports_make(spec):
    """The media types written out in schemas_reports are server.reports' own."""
    from server.reports import COMPARE_FORMATS, MEDIA_TYPES, REPORT_FORMATS
    from server.services.schemas_reports import COMPARE_REPORT_MEDIA, RUN_REPORT_MEDIA

    assert set(RUN_REPORT_MEDIA) == set(REPORT_FORMATS) and set(COMPARE_REPORT_MEDIA) == set(COMPARE_FORMATS)
    assert RUN_REPORT_MEDIA == {f: MEDIA_TYPES[f].split(";")[0] for f in REPORT_FORMATS}
    report = spec["paths"]["/api/runs/{run_id}/report.{fmt}"]["get"]["responses"]["200"]["content"]
    assert set(report) == set(RUN_REPORT_MEDIA.values())
    parquet = spec["paths"]["/api/studies/{study_id}/results.parquet"]["get"]["responses"]["200"]["content"]
    assert list(parquet) == [MEDIA_TYPES["parquet"]]


def test_the_check_fails_on_an_unnamed_schema(spec):
    """Planted: a route answering a plain dict, and one taking an anonymous body."""
    planted = {"paths": {
        "/x": {"get": {"responses": {"200": {"content": {"application/json": {"schema": {
            "type": "object", "additionalProperties": True, "title": "Response X"}}}}}}},
        "/y": {"post": {"requestBody": {"content": {"application/json": {"schema": {"title": "Body"}}}},
                        "responses": {"200": {"content": {"application/json": {"schema": {
                            "$ref": "#/components/schemas/TokenOk"}}}}}}},
    }, "components": spec["components"]}
    assert unnamed(planted) == ["GET /x: 200 application/json", "POST /y: request body (application/json)"]
