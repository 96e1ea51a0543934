"""The compare page's "LTR by kind" table in a real browser (Playwright + Debian's Chromium)
against a live server: a fourwheel pair shows both kinds' rows with the API's numbers and the
headline named contact; a bicycle pair shows the formula and "not measured by this plant"."""

from __future__ import annotations

import httpx
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, Console, app_server, assert_cells_equal
from support import finished_runs

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "ltr-kinds-page-token"


@pytest.fixture(scope="module")
def base_url(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("kinds-page"), TOKEN) as (url, _app):
        yield url


@pytest.fixture(scope="module")
def runs(base_url):
    """{(plant, roll): run id} of completed 1-lap runs on the L-track, started through the API."""
    api = httpx.Client(base_url=base_url, timeout=30, headers={"Authorization": f"Bearer {TOKEN}"})
    return finished_runs(api)


def _open(browser, base_url, a, b):
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{base_url}/compare?a={a}&b={b}")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    cmp = httpx.get(f"{base_url}/api/compare", params={"a": a, "b": b}, timeout=30).json()
    rows = page.eval_on_selector_all("#kinds-table tbody tr",
                                     "els => els.map(e => [e.dataset.kind, e.querySelector('th').textContent,"
                                     " e.querySelectorAll('td[data-key]').length, e.textContent])")
    return page, console, cmp, rows


def test_a_fourwheel_pair_shows_both_kinds_and_names_the_headline(browser, base_url, runs):
    page, console, cmp, rows = _open(browser, base_url, runs[("fourwheel", True)], runs[("fourwheel", False)])
    assert [r[:3] for r in rows] == [["formula", "formula", 7], ["contact", "contact (headline)", 7]]
    assert assert_cells_equal(page, "#kinds-table", cmp) == 2 * 7
    assert "contact LTR" in page.locator("#ltr-kind-note").inner_text()
    assert "(contact LTR)" in page.locator("#bins-best").inner_text()
    console.check("compare page, fourwheel pair")
    page.close()


def test_a_bicycle_pair_shows_the_formula_and_no_contact(browser, base_url, runs):
    page, console, cmp, rows = _open(browser, base_url, runs[("bicycle", True)], runs[("bicycle", False)])
    assert [r[:3] for r in rows] == [["formula", "formula (headline)", 7], ["contact", "contact", 0]]
    assert "not measured by this plant" in rows[1][3]
    assert assert_cells_equal(page, "#kinds-table", cmp) == 7
    assert "formula LTR" in page.locator("#ltr-kind-note").inner_text()
    console.check("compare page, bicycle pair")
    page.close()


def test_a_mixed_pair_says_which_plant_lacks_the_contact_ltr(browser, base_url, runs):
    page, console, cmp, rows = _open(browser, base_url, runs[("fourwheel", True)], runs[("bicycle", False)])
    assert [r[:3] for r in rows] == [["formula", "formula", 7], ["contact", "contact", 0]]
    assert "not measured by B's plant (bicycle)" in rows[1][3]
    assert "mixed: A contact, B formula" in page.locator("#bins-best").inner_text()
    console.check("compare page, mixed pair")
    page.close()
