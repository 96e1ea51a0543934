"""The compare page's "LTR by kind" table in a real browser (Playwright + Debian's Chromium)
against a live server: a fourwheel pair shows both kinds' rows with the API's numbers and the
headline named contact; a bicycle pair shows the formula and "not measured by this plant"."""

from __future__ import annotations

import httpx
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, Console, app_server, assert_cells_equal, sideways_overflow_px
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


# Every delta cell of the page with its number, its text and its colour class.
DELTAS_JS = """() => [...document.querySelectorAll('#results-table td[data-key$=".delta_pct"], #kinds-table td[data-key$=".delta_pct"],'
  + ' #kinds-table td[data-key$=".ltr_reduction_max_pct"], #bins-table tr[data-unstable=false] td.reduction')]
  .map((td) => ({key: td.dataset.key, value: td.dataset.value === 'null' ? null : +td.dataset.value, text: td.textContent,
                 cls: ['better', 'worse', 'same'].filter((c) => td.classList.contains(c))}))"""


def test_every_delta_cell_is_coloured_by_one_rule_and_the_page_fits_800_px(browser, base_url, runs):
    page, console, cmp, rows = _open(browser, base_url, runs[("fourwheel", True)], runs[("fourwheel", False)])
    deltas = page.evaluate(DELTAS_JS)
    assert len(deltas) >= len(cmp["metrics"]) + 4, deltas
    higher = ("speed", "lateral_accel", "reduction")  # deltas.js: higher is better for these, lower for the rest
    for d in deltas:
        if d["value"] is None:
            assert d["cls"] == [], d
            continue
        sign = 1 if any(h in d["key"] for h in higher) else -1
        want = "same" if round(d["value"], 1) == 0 else "better" if d["value"] * sign > 0 else "worse"
        assert d["cls"] == [want], d
    # The bins' last column says whether the bin counts toward the headline, not "counts".
    status = page.eval_on_selector_all("#bins-table td.bin-status", "els => els.map(e => e.textContent)")
    assert status and all(t == "yes" or t.startswith("no: unstable") for t in status), status
    # The sector caption says what green and bold mean; at 800 px nothing scrolls sideways.
    note = page.locator("#sectors-note").inner_text()
    assert "Green" in note and "ties" in note and "bold" in note
    page.set_viewport_size({"width": 800, "height": 900})
    assert sideways_overflow_px(page) <= 0
    console.check("compare page, deltas and 800 px")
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
