"""The pages' own answers, without a browser: an address that names no run or study is an HTML
page with the reason and a link back (not the API's JSON 422) (issue 23)."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

import webui.pages as pages


@pytest.fixture(scope="module")
def client():
    app = FastAPI()
    app.include_router(pages.router)
    with TestClient(app) as c:
        yield c


@pytest.mark.parametrize("path, back", [("/runs/abc", "/"), ("/runs/0", "/"), ("/runs/1e3", "/"),
                                        ("/studies/abc", "/studies")])
def test_a_page_address_with_no_id_answers_an_html_page_with_a_way_back(client, path, back):
    r = client.get(path)
    assert r.status_code == 404 and r.headers["content-type"].startswith("text/html"), (r.status_code, r.headers)
    text = r.text
    assert text.lstrip().startswith("<!doctype html>") and '"detail"' not in text
    assert 'id="page-error-msg"' in text and "is not a" in text
    assert f'<a href="{back}" id="page-error-back">' in text
    assert "/static/js/" not in text  # no page script to run against an id there is not


def test_an_id_page_is_still_the_page(client):
    r = client.get("/runs/12")
    assert r.status_code == 200 and "rollrace: run 12" in r.text and "/static/js/run.js" in r.text
    assert client.get("/studies/3").status_code == 200


def test_the_address_is_escaped_on_the_error_page(client):
    r = client.get("/runs/<b>x")
    assert r.status_code == 404 and "<b>x" not in r.text and "&lt;b&gt;x" in r.text
