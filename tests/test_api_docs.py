"""The API docs offline (issue 23, item 10): /docs (Swagger UI) and /redoc (ReDoc) reference
only this server's URLs, and those answer with the JavaScript, CSS and icon the pages need."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from browser import HAVE_CHROMIUM, NO_CHROMIUM, Console, app_server
from server.api.docs import DOCS_ASSETS
from server.app import create_api
from server.settings import Settings

URL = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']|url:\s*['"]([^'"]+)['"]|spec-url=["']([^"']+)["']""")
KINDS = {".js": "javascript", ".css": "text/css", ".png": "image/png"}


@pytest.fixture(scope="module")
def client():
    with TestClient(create_api(Settings(database_url="sqlite://", operator_token="docs-token"))) as c:
        yield c


def urls(html: str) -> list[str]:
    return [next(g for g in m.groups() if g) for m in URL.finditer(html)]


@pytest.mark.parametrize("page, needs", [
    ("/docs", {"swagger-ui-bundle.js", "swagger-ui.css", "favicon.png"}),
    ("/redoc", {"redoc.standalone.js", "favicon.png"}),
])
def test_the_docs_pages_load_everything_from_this_server(client, page, needs):
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    found = urls(r.text)
    assert "/openapi.json" in found, found
    away = [u for u in found if re.match(r"^(https?:)?//", u)]
    assert away == [], f"{page} loads from elsewhere: {away}"
    assert "googleapis" not in r.text and "cdn.jsdelivr" not in r.text
    assets = [u for u in found if u.startswith(DOCS_ASSETS + "/")]
    assert {u.rsplit("/", 1)[-1] for u in assets} == needs
    for u in assets:
        got = client.get(u)
        kind = KINDS[u[u.rindex("."):]]
        assert got.status_code == 200 and kind in got.headers["content-type"], (u, got.headers.get("content-type"))
        assert len(got.content) > 1000, u  # the real bundle, not an empty file


def test_the_assets_are_the_real_bundles_and_the_spec_is_there(client):
    swagger = client.get(f"{DOCS_ASSETS}/swagger-ui-bundle.js").text
    assert "SwaggerUIBundle" in swagger
    assert "redoc" in client.get(f"{DOCS_ASSETS}/redoc.standalone.js").text.lower()
    assert ".swagger-ui" in client.get(f"{DOCS_ASSETS}/swagger-ui.css").text
    assert client.get("/openapi.json").json()["info"]["title"] == "rollrace mission control"
    assert client.get("/docs/oauth2-redirect").status_code == 200
    assert client.get(f"{DOCS_ASSETS}/nothing.js").status_code == 404


@pytest.mark.browser
@pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)
def test_swagger_ui_renders_the_operations_in_chromium_with_no_network_beyond_the_server(tmp_path, browser):
    with app_server(tmp_path, "docs-token") as (url, _app):
        page = browser.new_page()
        console = Console(page)
        elsewhere: list[str] = []
        page.on("request", lambda req: None if req.url.startswith(url) else elsewhere.append(req.url))
        page.goto(f"{url}/docs")
        page.wait_for_selector(".opblock-summary-path", timeout=60_000)
        paths = page.eval_on_selector_all(".opblock-summary-path", "els => els.map(e => e.textContent)")
        assert "/api/runs" in " ".join(paths) and len(paths) >= 30, paths
        assert elsewhere == [], elsewhere
        console.check("/docs", page_messages=False)
