"""The operator token from the pages' side (server/api/operator.py): a typed token is checked
against the server, and every refusal says where the token comes from."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from support import api_client

TOKEN = "operator-check-token"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=1)


def test_the_right_token_passes_and_a_wrong_one_is_refused_with_where_to_find_it(client):
    assert client.post("/api/operator/check", headers={"Authorization": f"Bearer {TOKEN}"}).json() == {"ok": True}
    wrong = client.post("/api/operator/check", headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401 and "ROLLRACE_OPERATOR_TOKEN" in wrong.json()["detail"]
    assert client.post("/api/operator/check").status_code == 401
    info = client.get("/api/operator").json()
    assert info["source"] == "environment" and TOKEN not in str(info)
    # The same hint on every write refused for the token.
    refused = client.post("/api/runs", json={"track_id": 1}, headers={"Authorization": "Bearer nope"})
    assert refused.status_code == 401 and "ROLLRACE_OPERATOR_TOKEN" in refused.json()["detail"]


def test_a_server_that_made_its_token_says_it_was_printed(tmp_path, capsys):
    from server.app import create_api
    from server.settings import Settings

    settings = Settings(database_url=f"sqlite:///{tmp_path / 'o.db'}", operator_token=None, data_dir=str(tmp_path))
    with TestClient(create_api(settings)) as c:
        printed = capsys.readouterr().err
        info = c.get("/api/operator").json()
        assert info["source"] == "printed" and "printed" in info["hint"]
        token = printed.strip().rsplit(" ", 1)[-1]
        assert c.post("/api/operator/check", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        detail = c.post("/api/operator/check", headers={"Authorization": "Bearer x"}).json()["detail"]
        assert "printed" in detail and token not in detail


def test_another_origin_may_read_the_runs_pages_headers(tmp_path):
    """With CORS origins set, a page on that origin can read X-Total-Count and Link (paging)."""
    from server.app import create_api
    from server.settings import Settings

    settings = Settings(database_url=f"sqlite:///{tmp_path / 'c.db'}", operator_token=TOKEN, data_dir=str(tmp_path),
                        cors_origins=["http://elsewhere:3000"])
    with TestClient(create_api(settings)) as c:
        r = c.get("/api/runs?limit=1", headers={"Origin": "http://elsewhere:3000"})
        exposed = {h.strip().lower() for h in r.headers["access-control-expose-headers"].split(",")}
        assert r.headers["access-control-allow-origin"] == "http://elsewhere:3000"
        assert {"x-total-count", "link"} <= exposed and "x-total-count" in r.headers
