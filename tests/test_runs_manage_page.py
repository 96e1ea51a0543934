"""The dashboard's runs table as an operator uses it, in Chromium against the live app: pages
of 103 runs, the tag filter (a run's tag clicked, a tag typed), notes and tags edited in place,
a wrong token's message, delete behind a confirmation, and the table fitting an 800 px window.
Every check reads what the page shows and compares it with the API. The runs are stored
directly (labels and pages need no simulation). Screenshot: SHOTS/dashboard.png."""

from __future__ import annotations

import httpx
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, app_server

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "runs-page-token"
N_RUNS = 103
ROW_IDS = "[...document.querySelectorAll('#runs-body tr[data-run-id]:not(.edit-row)')].map(e => +e.dataset.runId)"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("runs_page"), TOKEN) as (url, app):
        store = app.state.store
        tid = store.get_track_by_name("L-track")["id"]
        for i in range(N_RUNS):
            rid = store.create_run(tid, "bicycle", i % 2 == 0, 2, 1.8, i, {"mpc": {"N": 20}}, "test")["id"]
            store.set_run_status(rid, "completed", summary={"fastest_lap_s": 7.0 + i / 100, "mean_abs_ltr": 0.2})
            tags = [t for t, every in (("wind", 3), ("tyres:new", 5)) if i % every == 0]
            store.update_run(rid, notes=f"seeded run {i}" if i % 4 == 0 else "", tags=tags)
        yield url, httpx.Client(base_url=url, timeout=30)


def _ids(api, query: str = "") -> tuple[list[int], int]:
    r = api.get(f"/api/runs{query}")
    assert r.status_code == 200, r.text
    return [x["id"] for x in r.json()], int(r.headers["X-Total-Count"])


def _wait_range(page, text: str) -> None:
    page.wait_for_function("(t) => document.querySelector('#runs-range').textContent === t", arg=text)


def _save_token(page, token: str) -> None:
    """The server's token through the form; a wrong one straight into localStorage, as a token
    kept from before the server restarted with another would be (the form checks a typed token
    with the server and refuses a wrong one: test_pages)."""
    if token == TOKEN:
        page.fill("#token", token)
        page.click("#token-save")
    else:
        page.evaluate("(t) => localStorage.setItem('rollrace.operatorToken', t)", token)
    page.wait_for_function("(t) => localStorage.getItem('rollrace.operatorToken') === t", arg=token)


def test_pages_tags_edit_and_delete(served, browser):
    url, api = served
    SHOTS.mkdir(parents=True, exist_ok=True)
    context = browser.new_context(viewport={"width": 1360, "height": 900})
    page = context.new_page()
    console = Console(page)
    page.goto(url + "/")

    # --- pages: the API's pages, newest first, "runs a-b of n" -----------------------------
    _wait_range(page, f"runs 1-50 of {N_RUNS}")
    first, total = _ids(api)
    assert total == N_RUNS and page.evaluate(ROW_IDS) == first
    assert page.locator("#page-prev").is_disabled()
    page.click("#page-next")
    _wait_range(page, f"runs 51-100 of {N_RUNS}")
    assert page.evaluate(ROW_IDS) == _ids(api, "?offset=50")[0]
    page.click("#page-next")
    _wait_range(page, f"runs 101-103 of {N_RUNS}")
    assert page.evaluate(ROW_IDS) == _ids(api, "?offset=100")[0] and page.locator("#page-next").is_disabled()
    page.click("#page-prev")
    _wait_range(page, f"runs 51-100 of {N_RUNS}")
    page.click("#page-prev")
    _wait_range(page, f"runs 1-50 of {N_RUNS}")

    # --- the tag filter: a run's tag clicked, then one typed: runs having both --------------
    wind, n_wind = _ids(api, "?tag=wind")
    page.locator("#runs-body td.tags .chip[data-tag=wind]").first.click()
    _wait_range(page, f"runs 1-{n_wind} of {n_wind}")
    assert page.evaluate(ROW_IDS) == wind and "tag=wind" in page.url
    assert page.eval_on_selector_all("#tag-filter .chip", "els => els.map(e => e.dataset.tag)") == ["wind"]
    both, n_both = _ids(api, "?tag=wind&tag=tyres:new")
    assert 0 < n_both < n_wind
    page.fill("#flt-tag", "tyres:new")
    page.press("#flt-tag", "Enter")
    _wait_range(page, f"runs 1-{n_both} of {n_both}")
    assert page.evaluate(ROW_IDS) == both
    for rid in both:  # every row shows both tags
        chips = page.locator(f"#runs-body tr[data-run-id='{rid}']:not(.edit-row) td.tags .chip").all_inner_texts()
        assert {"wind", "tyres:new"} <= set(chips), (rid, chips)
    page.fill("#flt-tag", "two words")  # not a tag: said so, the filter unchanged
    page.press("#flt-tag", "Enter")
    page.wait_for_selector("#runs-msg.error")
    assert "not a tag" in page.locator("#runs-msg").inner_text()
    page.fill("#flt-tag", "")
    page.click("#tag-filter [aria-label='remove tag filter wind']")
    n_tyres = _ids(api, "?tag=tyres:new")[1]
    _wait_range(page, f"runs 1-{n_tyres} of {n_tyres}")
    page.click("#tag-clear")
    _wait_range(page, f"runs 1-50 of {N_RUNS}")
    assert page.locator("#tag-filter").is_hidden()

    # --- edit notes and tags: a wrong token first, then the right one -----------------------
    rid = first[1]
    before = api.get(f"/api/runs/{rid}").json()
    _save_token(page, "not-the-token")
    row = f"#runs-body tr[data-run-id='{rid}']:not(.edit-row)"
    page.click(f"{row} .edit-btn")
    edit = f"#runs-body tr.edit-row[data-run-id='{rid}']"
    page.fill(f"{edit} textarea", "gusty; new tyres on the front")
    page.fill(f"{edit} input[name=tags]", "calm, track:wet  wind")
    page.click(f"{edit} button[type=submit]")
    page.wait_for_selector(f"{edit} .msg.error")
    msg = page.locator(f"{edit} .msg").inner_text()
    assert "Not authorized" in msg and "operator token" in msg, msg
    console.take_expected("status of 401", 1)
    after = api.get(f"/api/runs/{rid}").json()
    assert (after["notes"], after["tags"]) == (before["notes"], before["tags"])

    _save_token(page, TOKEN)
    page.fill(f"{edit} input[name=tags]", "calm, bad/tag")  # refused in the page, before any request
    page.click(f"{edit} button[type=submit]")
    page.wait_for_function("(s) => document.querySelector(s)?.textContent.includes('bad/tag')", arg=f"{edit} .msg.error")
    page.fill(f"{edit} input[name=tags]", "calm, track:wet  wind")
    page.click(f"{edit} button[type=submit]")
    page.wait_for_selector("#runs-msg.ok")
    page.wait_for_selector(edit, state="detached")
    got = api.get(f"/api/runs/{rid}").json()
    assert got["notes"] == "gusty; new tyres on the front" and got["tags"] == ["calm", "track:wet", "wind"]
    page.wait_for_function("(s) => document.querySelector(s + ' td.notes').textContent === 'gusty; new tyres on the front'",
                           arg=row)
    assert page.locator(f"{row} td.tags .chip").all_inner_texts() == ["calm", "track:wet", "wind"]

    # An open edit form for the screenshot: the page as an operator labels a run.
    page.click(f"#runs-body tr[data-run-id='{first[0]}'] .edit-btn")
    page.screenshot(path=str(SHOTS / "dashboard.png"), full_page=True)
    page.click(f"#runs-body tr.edit-row[data-run-id='{first[0]}'] button[type=button]")
    page.wait_for_selector("#runs-body tr.edit-row", state="detached")

    # --- delete: the confirmation dismissed keeps the run; a wrong token says so; accepted deletes
    victim = first[0]
    vrow = f"#runs-body tr[data-run-id='{victim}']"
    dialogs = []

    def answer(accept: bool):
        def handler(d):
            dialogs.append(d.message)
            d.accept() if accept else d.dismiss()
        page.once("dialog", handler)

    answer(False)
    page.click(f"{vrow} .delete-btn")
    assert dialogs and f"Delete run {victim}" in dialogs[-1] and "cannot be undone" in dialogs[-1]
    assert api.get(f"/api/runs/{victim}").status_code == 200 and page.locator(vrow).count() == 1

    _save_token(page, "still-wrong")
    answer(True)
    page.click(f"{vrow} .delete-btn")
    page.wait_for_selector("#runs-msg.error")
    assert "Not authorized" in page.locator("#runs-msg").inner_text()
    console.take_expected("status of 401", 1)
    assert api.get(f"/api/runs/{victim}").status_code == 200

    _save_token(page, TOKEN)
    answer(True)
    page.click(f"{vrow} .delete-btn")
    page.wait_for_function("(t) => document.querySelector('#runs-msg.ok')?.textContent.includes(t)",
                           arg=f"Run {victim} deleted")
    _wait_range(page, f"runs 1-50 of {N_RUNS - 1}")
    assert page.locator(vrow).count() == 0 and len(dialogs) == 3
    assert api.get(f"/api/runs/{victim}").status_code == 404
    assert page.evaluate(ROW_IDS) == _ids(api)[0]
    console.check("dashboard: pages, tags, edit, delete")
    context.close()


def test_the_runs_table_fits_an_800_px_window(served, browser):
    url, api = served
    context = browser.new_context(viewport={"width": 800, "height": 900})
    page = context.new_page()
    console = Console(page)
    page.goto(url + "/")
    total = _ids(api)[1]
    _wait_range(page, f"runs 1-50 of {total}")
    fits = "document.documentElement.scrollWidth <= window.innerWidth"
    assert page.evaluate(fits), page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
    # Fewer columns here, and what is left scrolls inside its panel, never the page.
    assert page.locator("#runs-table th.col-created").is_hidden()
    box = page.locator("#runs").bounding_box()
    assert box["x"] >= 0 and box["x"] + box["width"] <= 800
    page.locator("#runs-body .delete-btn").first.scroll_into_view_if_needed()
    assert page.locator("#runs-body .delete-btn").first.is_visible()
    assert page.evaluate(fits)
    # The edit form fits too.
    page.locator("#runs-body .edit-btn").first.click()
    page.wait_for_selector("#runs-body tr.edit-row")
    assert page.evaluate(fits), page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
    console.check("dashboard at 800 px")
    context.close()
