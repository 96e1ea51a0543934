"""The API's documentation pages, offline: /docs (Swagger UI) and /redoc (ReDoc) load their
JavaScript, CSS and icon from this server, never from a CDN (FastAPI's own pages load them from
jsDelivr, so on a machine without the internet /docs was blank).

The assets are the files the pinned `fastapi-offline` package ships in its `static` directory
(Swagger UI's bundle and CSS, ReDoc's standalone bundle, a favicon); only those files are
served, under DOCS_ASSETS, by our own routes; none of that package's code runs. ReDoc's Google
fonts are left out (the system fonts stand in).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from starlette.requests import Request
from starlette.responses import PlainTextResponse
from starlette.staticfiles import StaticFiles

DOCS_ASSETS = "/docs/assets"
ASSETS = ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js", "favicon.png")


class DocsAssetsMissing(RuntimeError):
    """The package with the docs' assets is not installed (it is a pinned dependency)."""


def assets_dir() -> Path:
    """fastapi-offline's static directory, found without importing the package."""
    spec = importlib.util.find_spec("fastapi_offline")
    if spec is None or not spec.submodule_search_locations:
        raise DocsAssetsMissing("the API docs' assets come from the fastapi-offline package: pip install -e .")
    folder = Path(next(iter(spec.submodule_search_locations))) / "static"
    missing = [name for name in ASSETS if not (folder / name).is_file()]
    if missing:
        raise DocsAssetsMissing(f"fastapi-offline's static files lack {', '.join(missing)} ({folder})")
    return folder


def add_docs(app: FastAPI) -> None:
    """/docs, /docs/oauth2-redirect and /redoc on `app` (built with docs_url=None, redoc_url=None),
    their assets under DOCS_ASSETS. Plain routes, outside /openapi.json, as FastAPI's own. Without
    the assets (a broken install) the pages answer 503 saying so; the API itself runs."""
    try:
        app.mount(DOCS_ASSETS, StaticFiles(directory=assets_dir()), name="docs-assets")
        missing = None
    except DocsAssetsMissing as exc:
        missing = str(exc)
    oauth2 = "/docs/oauth2-redirect"

    def base(request: Request) -> str:
        return request.scope.get("root_path", "").rstrip("/")

    async def swagger(request: Request):
        if missing:
            return PlainTextResponse(missing, status_code=503)
        root = base(request)
        return get_swagger_ui_html(openapi_url=root + app.openapi_url, title=f"{app.title} - Swagger UI",
                                   swagger_js_url=f"{root}{DOCS_ASSETS}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{root}{DOCS_ASSETS}/swagger-ui.css",
                                   swagger_favicon_url=f"{root}{DOCS_ASSETS}/favicon.png",
                                   oauth2_redirect_url=root + oauth2)

    async def redirect(request: Request):
        return get_swagger_ui_oauth2_redirect_html()

    async def redoc(request: Request):
        if missing:
            return PlainTextResponse(missing, status_code=503)
        root = base(request)
        return get_redoc_html(openapi_url=root + app.openapi_url, title=f"{app.title} - ReDoc",
                              redoc_js_url=f"{root}{DOCS_ASSETS}/redoc.standalone.js",
                              redoc_favicon_url=f"{root}{DOCS_ASSETS}/favicon.png", with_google_fonts=False)

    app.add_route("/docs", swagger, include_in_schema=False)
    app.add_route(oauth2, redirect, include_in_schema=False)
    app.add_route("/redoc", redoc, include_in_schema=False)
