"""The dashboard pages in a real browser (Playwright + Debian's Chromium) against a live server.

One walk through what an operator does: open the runs page, save the operator token (a
wrong one first: a readable 401), start a roll ON and a roll OFF 2-lap bicycle run from the
form, watch them complete, select both, open the comparison, and check that every number of
the results table is the API's, that the plots drew something, that the track map follows
the channel select, and that every report downloads. Any console error or page error fails.
Screenshots go to tests.browser.SHOTS (dashboard.png, run.png, compare.png).
"""

from __future__ import annotations

import math

import httpx
import pytest

from browser import (HAVE_CHROMIUM, MAGIC, NO_CHROMIUM, SHOTS, Console, app_server, assert_cells_equal, download,
                     pixels)

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "pages-test-token"


@pytest.fixture(scope="module")
def base_url(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("pages"), TOKEN) as (url, _app):
        yield url


def test_dashboard_run_compare_walkthrough(base_url, browser):
    SHOTS.mkdir(parents=True, exist_ok=True)
    api = httpx.Client(base_url=base_url, timeout=30)
    context = browser.new_context(viewport={"width": 1360, "height": 900}, accept_downloads=True)
    page = context.new_page()
    console = Console(page)

    # --- dashboard: the L-track is there, no runs yet --------------------------------------
    page.goto(base_url + "/")
    page.wait_for_function("document.querySelectorAll('#f-track option').length > 0")
    assert "L-track" in page.locator("#f-track").inner_text()
    page.wait_for_selector("#runs-empty:not([hidden])")
    assert "No runs yet" in page.locator("#runs-empty").inner_text()
    assert page.locator("#compare-btn").is_disabled()
    # The start form's ranges are the API's run-input limits; the status filter lists the store's statuses.
    page.wait_for_function("document.querySelector('#f-vmax').getAttribute('max') !== null")
    limits = page.evaluate("fetch('/api/limits').then((r) => r.json())")
    vmax_field = page.locator("#f-vmax")
    assert vmax_field.get_attribute("min") == str(limits["v_max"]["ui_min"]) == "0.4"
    assert float(vmax_field.get_attribute("max")) == limits["v_max"]["max"] == 6.0
    assert page.locator("#f-laps").get_attribute("max") == str(limits["laps"]["max"]) == "100"
    statuses = page.locator("#flt-status option").all_inner_texts()[1:]
    assert statuses == limits["run_statuses"] and "aborted" in statuses
    # The low level: its choices and the shipped policies are the API's; the policy select
    # applies to the policy low level only.
    page.wait_for_function("document.querySelectorAll('#f-lowlevel option').length > 1")
    assert page.locator("#f-lowlevel option").all_inner_texts() == limits["lowlevel"]["choices"]
    policies = [o.get_attribute("value") for o in page.locator("#f-policy option").all()]
    assert policies == ["", *limits["policies"]] and page.locator("#f-policy").is_disabled()
    page.select_option("#f-lowlevel", "policy")
    assert page.locator("#f-policy").is_enabled()

    # A wrong token is checked with the server and refused, saying where the token comes from;
    # nothing kept, and a start without a token says so before any request.
    page.fill("#token", "not-the-token")
    page.click("#token-save")
    page.wait_for_selector("#control-msg.error")
    msg = page.locator("#control-msg").inner_text()
    assert "not this server's operator token" in msg and "ROLLRACE_OPERATOR_TOKEN" in msg, msg
    assert page.evaluate("localStorage.getItem('rollrace.operatorToken')") is None
    console.take_expected("status of 401", 1)
    page.fill("#f-laps", "2")
    page.click("#start-btn")
    page.wait_for_function("document.querySelector('#control-msg.error')?.textContent.includes('Enter the operator token first')")
    assert api.get("/api/runs").json() == []

    # The right token, kept in localStorage; the policy low level on the bicycle: the API's
    # one line (422), no run started.
    page.fill("#token", TOKEN)
    page.click("#token-save")
    page.wait_for_function("(t) => localStorage.getItem('rollrace.operatorToken') === t", arg=TOKEN)
    assert "checked with the server" in page.locator("#control-msg").inner_text()
    page.select_option("#f-plant", "bicycle")
    page.click("#start-btn")
    page.wait_for_function("document.querySelector('#control-msg.error')?.textContent.includes('joint level')")
    assert api.get("/api/runs").json() == []
    console.take_expected("status of 422", 1)
    # a roll ON and a roll OFF 2-lap bicycle run on the model-based low level
    page.select_option("#f-lowlevel", "model")
    for roll in ("on", "off"):
        page.check(f"input[name=roll][value={roll}]")
        page.click("#start-btn")
        page.wait_for_function("(r) => document.querySelector('#control-msg.ok')?.textContent.includes(r)",
                               arg=f"roll {roll.upper()}")
    runs = {r["roll"]: r for r in api.get("/api/runs").json()}
    assert set(runs) == {True, False} and all(r["laps_requested"] == 2 and r["plant"] == "bicycle" for r in runs.values())
    on_id, off_id = runs[True]["id"], runs[False]["id"]

    # The table refreshes by itself until both runs have completed.
    page.wait_for_function("document.querySelectorAll('#runs-body tr[data-status=completed]').length === 2",
                           timeout=120_000)
    for rid in (on_id, off_id):
        row = page.locator(f"#runs-body tr[data-run-id='{rid}']")
        assert "2/2" in row.inner_text()
    # Filters: roll OFF only shows the OFF run; an empty filter result says so.
    page.select_option("#flt-roll", "false")
    page.wait_for_function("(id) => { const rows = document.querySelectorAll('#runs-body tr');"
                           " return rows.length === 1 && rows[0].dataset.runId === String(id); }", arg=off_id)
    page.select_option("#flt-status", "failed")
    page.wait_for_selector("#runs-empty:not([hidden])")
    assert "No runs match" in page.locator("#runs-empty").inner_text()
    page.select_option("#flt-roll", "")
    page.select_option("#flt-status", "")
    page.wait_for_function("document.querySelectorAll('#runs-body tr').length === 2")

    # Select OFF first, then ON: A is still the roll ON run.
    page.check(f"#runs-body tr[data-run-id='{off_id}'] input.pick")
    assert page.locator("#compare-btn").is_disabled()
    page.check(f"#runs-body tr[data-run-id='{on_id}'] input.pick")
    assert page.locator("#compare-btn").is_enabled()
    page.screenshot(path=str(SHOTS / "dashboard.png"), full_page=True)
    console.check("dashboard")

    # --- run page (B): summary and laps from the API, plots, reports ----------------------
    run_page = context.new_page()
    run_console = Console(run_page)
    run_page.goto(f"{base_url}/runs/{off_id}")
    run_page.wait_for_selector("body[data-ready=true]")
    assert run_page.locator("#run-status").inner_text() == "completed"
    run_json = api.get(f"/api/runs/{off_id}").json()
    laps_json = api.get(f"/api/runs/{off_id}/laps").json()
    assert len(laps_json) == 2
    assert assert_cells_equal(run_page, "#summary-table", run_json) == 11
    assert assert_cells_equal(run_page, "#laps-table", {"laps": laps_json}) == 2 * 9
    delivery = api.get(f"/api/runs/{off_id}/delivery").json()
    assert run_page.locator("#delivery-panel").is_visible()
    assert assert_cells_equal(run_page, "#delivery-table", {"delivery": delivery["inputs"]}) == 3 * 2
    # issue 23: a gain the run cannot identify says so, with the API's reason (here roll OFF: no M_theta)
    assert not delivery["inputs"]["m_theta"]["identifiable"]
    assert run_page.locator("#delivery-table tr[data-identifiable=false]").count() == 1
    assert run_page.locator("#delivery-why li[data-input=m_theta]").inner_text() == \
        f"M_theta: {delivery['inputs']['m_theta']['why_not']}"
    for ch in ("v", "ltr", "theta", "a_y"):
        px = pixels(run_page, f"#plot-{ch} canvas")
        assert px["colored"] > 200, f"run page plot {ch} is blank: {px}"
    before = pixels(run_page, "#track-map")
    assert before["colored"] > 300, before
    run_page.select_option("#map-channel", "v")
    run_page.wait_for_function("document.querySelector('#track-map').dataset.channel === 'v'")
    assert pixels(run_page, "#track-map")["hash"] != before["hash"]
    for fmt in MAGIC:
        download(run_page, f"#downloads a[data-fmt={fmt}]", fmt)
    run_page.screenshot(path=str(SHOTS / "run.png"), full_page=True)
    run_console.check("run page")
    run_page.close()

    # --- compare page ---------------------------------------------------------------------
    page.click("#compare-btn")
    page.wait_for_url(f"**/compare?a={on_id}&b={off_id}")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    cmp = api.get("/api/compare", params={"a": on_id, "b": off_id}).json()

    # The paper's table: its rows in compare order with their labels, every number the API's.
    from controller.laps import METRIC_LABELS

    rows = page.eval_on_selector_all("#results-table tbody tr[data-metric]",
                                     "els => els.map(e => [e.dataset.metric, e.querySelector('th').textContent])")
    assert rows == [[k, METRIC_LABELS[k]] for k in cmp["metrics"]]
    assert page.locator("#col-b").inner_text() == "Roll OFF (B)" and page.locator("#col-a").inner_text() == "Roll ON (A)"
    assert assert_cells_equal(page, "#results-table", cmp) == 3 * len(cmp["metrics"]) + 2
    assert cmp["ltr_bins"], "the runs share no |a_y| bin"
    assert assert_cells_equal(page, "#bins-table", cmp) == 5 * len(cmp["ltr_bins"])
    assert assert_cells_equal(page, "#bins-best", cmp) == 1

    # Plots drew their series: both runs in the overlays, the delta time, the scatter.
    for ch in ("v", "ltr", "theta", "a_y"):
        px = pixels(page, f"#plot-{ch} canvas")
        assert px["blue"] > 100 and px["orange"] > 100, f"overlay {ch}: {px}"
    assert pixels(page, "#plot-dt canvas")["colored"] > 200
    px = pixels(page, "#scatter")
    assert px["blue"] > 300 and px["orange"] > 300, f"scatter: {px}"

    # Lap selectors default to each run's fastest lap; the delta time ends at their difference.
    laps_a = api.get(f"/api/runs/{on_id}/laps").json()
    laps_b = api.get(f"/api/runs/{off_id}/laps").json()
    fastest = {s: min(laps, key=lambda l: l["time_s"]) for s, laps in (("a", laps_a), ("b", laps_b))}
    for s in ("a", "b"):
        assert page.input_value(f"#lap-{s}") == str(fastest[s]["lap"])
    dt_end = float(page.get_attribute("#plot-dt", "data-end"))
    assert math.isclose(dt_end, fastest["a"]["time_s"] - fastest["b"]["time_s"], abs_tol=0.02), dt_end

    # Sector times add up to each lap's time.
    sector_rows = page.eval_on_selector_all(
        "#sectors-table tbody tr[data-lap]",
        "els => els.map(e => [e.dataset.side, +e.dataset.lap, [...e.querySelectorAll('td.num')].map(td => +td.textContent)])")
    assert len(sector_rows) == len(laps_a) + len(laps_b)
    lap_time = {("a", l["lap"]): l["time_s"] for l in laps_a} | {("b", l["lap"]): l["time_s"] for l in laps_b}
    for s, lap, cells in sector_rows:
        *sectors, total = cells
        assert len(sectors) == 3 and all(x > 0 for x in sectors)
        assert math.isclose(sum(sectors), total, abs_tol=3e-3) and math.isclose(total, lap_time[(s, lap)], abs_tol=1e-3)

    # Track maps follow the channel select; another A lap redraws the overlays.
    maps = {s: pixels(page, f"#map-{s}") for s in ("a", "b")}
    assert all(m["colored"] > 300 for m in maps.values()), maps
    page.select_option("#map-channel", "v")
    page.wait_for_function("document.querySelector('#map-a').dataset.channel === 'v'")
    assert pixels(page, "#map-a")["hash"] != maps["a"]["hash"]
    assert pixels(page, "#map-b")["hash"] != maps["b"]["hash"]
    other = next(l["lap"] for l in laps_a if l["lap"] != fastest["a"]["lap"])
    before = pixels(page, "#plot-v canvas")["hash"]
    page.select_option("#lap-a", str(other))
    page.wait_for_function("(lap) => document.querySelector('#sectors-table tr.chosen[data-side=a]')?.dataset.lap === String(lap)",
                           arg=other)
    assert pixels(page, "#plot-v canvas")["hash"] != before
    page.select_option("#map-channel", "ltr")
    page.select_option("#lap-a", str(fastest["a"]["lap"]))
    page.wait_for_function("document.querySelector('#map-a').dataset.channel === 'ltr'")
    page.screenshot(path=str(SHOTS / "compare.png"), full_page=True)

    # Every report from the compare page: the comparison's and run A's.
    sizes = {"compare." + fmt: download(page, f"#dl-cmp-{fmt}", fmt) for fmt in ("html", "pdf")}
    for fmt in MAGIC:
        sizes[f"run A.{fmt}"] = download(page, f"#run-downloads a[data-side=a][data-fmt={fmt}]", fmt)
    assert all(n > 0 for n in sizes.values()), sizes
    console.check("compare page")

    # A comparison the API refuses is a readable message, not a blank page.
    page.goto(f"{base_url}/compare?a={on_id}&b=999")
    page.wait_for_selector("#cmp-msg.error")
    assert "999" in page.locator("#cmp-msg").inner_text()
    console.take_expected("status of 404", 1)
    page.goto(f"{base_url}/compare")
    page.wait_for_selector("#cmp-msg.info")
    console.check("compare page without runs")

    # --- live: a real-time run streams to its page and stops there; E-STOP on the dashboard --
    page.goto(base_url + "/")
    page.wait_for_function("document.querySelectorAll('#runs-body tr').length === 2")
    page.fill("#f-laps", "5")
    page.check("#f-realtime")
    page.click("#start-btn")
    page.wait_for_selector("#control-msg.ok")
    live_id = max(r["id"] for r in api.get("/api/runs").json())
    live_page = context.new_page()
    live_console = Console(live_page)
    live_page.goto(f"{base_url}/runs/{live_id}")
    live_page.wait_for_selector("#live-panel:not([hidden])")
    live_page.wait_for_function("document.querySelector('#run-live').textContent.includes('v =')", timeout=30_000)
    for _ in range(100):  # the plot's first frames; a busy machine can take seconds (the bound only catches a hang)
        if pixels(live_page, "#live-plot canvas")["colored"] > 50:
            break
        live_page.wait_for_timeout(300)
    assert pixels(live_page, "#live-plot canvas")["colored"] > 50
    live_console.check("live run page, running")
    live_page.click("#stop-btn")
    live_page.wait_for_function("document.querySelector('#run-status').textContent === 'stopped'", timeout=15_000)
    assert api.get(f"/api/runs/{live_id}").json()["status"] == "stopped"
    live_console.check("live run page")
    live_page.close()

    page.click("#start-btn")
    page.wait_for_function("(n) => document.querySelectorAll('#runs-body tr').length === n", arg=4)
    estop_id = max(r["id"] for r in api.get("/api/runs").json())
    page.wait_for_selector(f"#runs-body tr[data-run-id='{estop_id}'][data-status=running]", timeout=30_000)
    # The e-stop from a fresh browser that never saw the token: stopping is always allowed.
    fresh_context = browser.new_context(viewport={"width": 1360, "height": 900})
    fresh = fresh_context.new_page()
    fresh_console = Console(fresh)
    fresh.goto(base_url + "/")
    assert fresh.evaluate("localStorage.length") == 0
    fresh.click("#estop-btn")
    fresh.wait_for_function("(id) => document.querySelector('#control-msg.warn')?.textContent.includes(`stopped run(s) ${id}`)",
                            arg=estop_id)
    page.wait_for_selector(f"#runs-body tr[data-run-id='{estop_id}'][data-status=stopped]", timeout=15_000)
    fresh_console.check("dashboard in a fresh browser, e-stop")
    fresh_context.close()
    console.check("dashboard, e-stop")
    context.close()
