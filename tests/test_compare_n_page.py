"""The compare pages in a real browser (Playwright + Debian's Chromium) against a live server:
/compare/laps picks three laps of two runs, changes the reference, shows the theoretical best,
colours the delta map green and red inside the track's edges, draws the histograms, plots a
channel-math expression and says why a bad one is refused; /compare says there is nothing to
compare for a run without a lap, shows the runs' off-track events and deadline misses, puts B
before A in the bins table and marks the unstable bins. Screenshot: compare_laps.png."""

from __future__ import annotations

import httpx
import pytest

from browser import (HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, app_server, assert_cells_equal, pixels,
                     wait_until)
from support import finished_runs

pytestmark = [pytest.mark.browser, pytest.mark.realtime, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "compare-n-page-token"

# Pixel census of a map: green (gain), red (loss) and the track-edge grey (#6b7785).
CENSUS_JS = """(sel) => {
  const c = document.querySelector(sel);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let green = 0, red = 0, edge = 0;
  for (let i = 0; i < d.length; i += 4) {
    const [r, g, b] = [d[i], d[i + 1], d[i + 2]];
    if (g > r + 40 && g > b + 20) green++;
    if (r > g + 60 && r > b + 60) red++;
    if (Math.abs(r - 107) < 14 && Math.abs(g - 119) < 14 && Math.abs(b - 133) < 14) edge++;
  }
  return {green, red, edge};
}"""


# A table's last heading, its right edge against its panel's content edge, its sideways scroll.
FIT_JS = """(sel) => {
  const t = document.querySelector(sel), ths = t.querySelectorAll('thead th');
  const panel = t.closest('.panel'), pr = panel.getBoundingClientRect();
  return {head: ths[ths.length - 1].textContent, last: ths[ths.length - 1].getBoundingClientRect().right,
          edge: pr.right - parseFloat(getComputedStyle(panel).paddingRight),
          scroll: t.parentElement.scrollWidth - t.parentElement.clientWidth};
}"""

# The run palette (colors.js): its colours, the smallest CIELAB distance of any two, the first
# colour picked for a roll ON and a roll OFF run, and the product's A and B colours.
PALETTE_JS = """async () => {
  const m = await import('/static/js/colors.js');
  const colors = [...m.RUN_PALETTE.on, ...m.RUN_PALETTE.off];
  let min = Infinity;
  for (let i = 0; i < colors.length; i++) for (let j = i + 1; j < colors.length; j++) min = Math.min(min, m.deltaE(colors[i], colors[j]));
  const pick = m.shadePicker();
  return {colors, min, need: m.MIN_DELTA_E, first: [pick(true), pick(false)], a: m.COLORS.a, b: m.COLORS.b};
}"""

# laps.js bestShown on a column of sector times: 3.844 s shown in three laps, all three the best.
TIES_JS = """async () => {
  const m = await import('/static/js/laps.js');
  const col = [3.8441, 3.8436, 3.8442, 3.8446, 3.9];
  return col.map(m.bestShown(col));
}"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("compare-n-page"), TOKEN) as (url, _app):
        api = httpx.Client(base_url=url, timeout=30, headers={"Authorization": f"Bearer {TOKEN}"})
        runs = finished_runs(api, plants=("bicycle", "fourwheel"), laps=2)
        # A realtime run stopped before its first lap: samples, no completed lap.
        tid = next(t["id"] for t in api.get("/api/tracks").json() if t["name"] == "L-track")
        rid = api.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "laps": 5, "realtime": True}).json()["id"]
        wait_until(lambda: (api.get(f"/api/runs/{rid}").json().get("live") or {}).get("sim_time_s", 0) > 2.0,
                   timeout=60, what="the realtime run to drive 2 s", step=0.1)
        assert api.post(f"/api/runs/{rid}/stop").json()["status"] == "stopped"
        runs["no_lap"] = rid
        yield url, api, runs


def _api_of_page(page, api):
    """The API's answer to the page's own query (its address holds the whole state)."""
    return api.get("/api/compare/laps?" + page.evaluate("location.search.slice(1)")).json()


def test_laps_of_two_runs_against_a_reference(server, browser):
    url, api, runs = server
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{url}/compare/laps?runs={on},{off}")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    page.wait_for_selector("#cl-body:not([hidden])")
    laps = {rid: api.get(f"/api/runs/{rid}/laps").json() for rid in (on, off)}
    fastest = {rid: min(ls, key=lambda l: l["time_s"])["lap"] for rid, ls in laps.items()}
    # Each run's laps to pick from; the fastest of each picked to start with.
    boxes = page.eval_on_selector_all("#cl-picker input[type=checkbox]", "els => els.map(e => [e.dataset.key, e.checked])")
    assert sorted(boxes) == sorted([f"{rid}:{l['lap']}", l["lap"] == fastest[rid]] for rid in (on, off) for l in laps[rid])

    # Pick a third lap: roll ON's other lap.
    other = next(l["lap"] for l in laps[on] if l["lap"] != fastest[on])
    page.check(f"#cl-picker input[data-key='{on}:{other}']")
    page.wait_for_function("document.querySelectorAll('#cl-laps-table tbody tr[data-lap]').length === 3")
    d = _api_of_page(page, api)
    assert sorted(l["key"] for l in d["laps"]) == sorted([f"{on}:{fastest[on]}", f"{off}:{fastest[off]}", f"{on}:{other}"])
    # Every number of the lap table is the API's: 3 laps x (time, delta, 3 sectors, 2 LTR) and
    # the theoretical bests (of the picks, of each run) x (total, delta, 3 sectors).
    assert assert_cells_equal(page, "#cl-laps-table", d) == 3 * 7 + 3 * 5
    ref = min(d["laps"], key=lambda l: l["time_s"])
    assert page.get_attribute("#cl-laps-table tr.chosen", "data-lap") == ref["key"] == d["ref"]["key"]

    # The theoretical best: a row per scope, each sector naming the lap it came from, and one
    # more (dashed) trace in both plots.
    best_rows = page.eval_on_selector_all("#cl-laps-table tr.best-row", "els => els.map(e => e.dataset.best)")
    assert best_rows == ["picked", str(on), str(off)]
    srcs = page.eval_on_selector_all("#cl-laps-table tr[data-best=picked] .src", "els => els.map(e => e.dataset.src)")
    assert srcs == [f"{s['run_id']}:{s['lap']}" for s in d["best"][0]["sectors"]]
    legend = page.locator("#cl-plot-value .u-legend").inner_text()
    assert "theoretical best of the picked laps" in legend and page.get_attribute("#cl-plot-value", "data-series") == "4"

    # Traces: roll ON laps blue, roll OFF orange; the delta time drawn.
    px = pixels(page, "#cl-plot-value canvas")
    assert px["blue"] > 200 and px["orange"] > 100, px
    assert pixels(page, "#cl-plot-dt canvas")["colored"] > 300

    # The map: a lap slower than the reference, red where it loses, inside both track edges.
    page.select_option("#cl-map-lap", f"{off}:{fastest[off]}")
    page.wait_for_function("(k) => document.querySelector('#cl-map').dataset.lap === k", arg=f"{off}:{fastest[off]}")
    census = page.evaluate(CENSUS_JS, "#cl-map")
    assert census["red"] > 300 and census["edge"] > 500, census
    assert float(page.get_attribute("#cl-map", "data-dt-end")) > 0.2  # roll OFF loses over its lap
    leg = page.evaluate(CENSUS_JS, "#cl-map-legend")
    assert leg["green"] > 100 and leg["red"] > 100, leg  # the diverging legend, both ends

    # Change the reference to the roll OFF lap: roll ON laps now gain on it, green on the map.
    page.check(f"#cl-laps-table input[type=radio][value='{off}:{fastest[off]}']")
    page.wait_for_function("(k) => document.querySelector('#cl-plot-dt').dataset.ref === k", arg=f"{off}:{fastest[off]}")
    d = _api_of_page(page, api)
    assert d["ref"]["key"] == f"{off}:{fastest[off]}" and "ref=" in page.url
    assert assert_cells_equal(page, "#cl-laps-table", d) == 3 * 7 + 3 * 5
    deltas = page.eval_on_selector_all("#cl-laps-table tr[data-lap] td.gain", "els => els.length")
    assert deltas == 2  # both roll ON laps ahead of it
    map_lap = page.get_attribute("#cl-map", "data-lap")
    assert map_lap.startswith(f"{on}:")  # the map shows a lap other than the reference
    census = page.evaluate(CENSUS_JS, "#cl-map")
    assert census["green"] > 300 and census["edge"] > 500, census

    # The linked cursor: hovering the map puts the plots' cursor at the nearest point of the
    # mapped lap, shown as a ring on the map's marker layer with that lap's delta time there;
    # hovering a plot moves the ring.
    size = page.evaluate("() => { const c = document.querySelector('#cl-map'); return [c.clientWidth, c.clientHeight]; }")
    page.locator("#cl-map").hover(position={"x": size[0] / 2, "y": size[1] * 0.85})
    page.wait_for_function("document.querySelector('#cl-cursor').dataset.s !== ''")
    s_map = float(page.get_attribute("#cl-cursor", "data-s"))
    assert 0 <= s_map <= d["ref_length_m"] and page.get_attribute("#cl-map-overlay", "data-cursor")
    assert "s to the reference" in page.locator("#cl-cursor").inner_text()
    ring = page.evaluate("() => { const c = document.querySelector('#cl-map-overlay');"
                         " return c.getContext('2d').getImageData(0, 0, c.width, c.height).data.filter((v, i) => i % 4 === 3 && v > 0).length; }")
    assert ring > 30, ring
    over = page.locator("#cl-plot-dt .u-over")
    over.scroll_into_view_if_needed()
    plot = over.bounding_box()
    over.hover(position={"x": plot["width"] * 0.25, "y": plot["height"] / 2})
    page.wait_for_function("(s) => document.querySelector('#cl-cursor').dataset.s !== '' && "
                           "Math.abs(+document.querySelector('#cl-cursor').dataset.s - s) > 0.5", arg=s_map)
    s_plot = float(page.get_attribute("#cl-cursor", "data-s"))
    assert s_plot == pytest.approx(0.25 * d["ref_length_m"], abs=0.1 * d["ref_length_m"])

    # Histograms per run, one colour each (roll ON blue, roll OFF orange), on shared bins.
    hist = pixels(page, "#cl-hist-canvas")
    assert hist["blue"] > 300 and hist["orange"] > 300, hist
    assert page.get_attribute("#cl-hist-canvas", "data-runs") == "2"

    # Issue 23: at 1366 px the lap table shows its last column (Peak |LTR|) inside its panel,
    # six sectors included (the widest table the page makes; it stood 20 px out).
    page.set_viewport_size({"width": 1366, "height": 900})
    page.select_option("#cl-sectors", "6")
    page.wait_for_function("document.querySelectorAll('#cl-laps-table thead th').length === 14")
    fit = page.evaluate(FIT_JS, "#cl-laps-table")
    assert fit["head"] == "Peak |LTR|" and fit["last"] <= fit["edge"] + 0.5 and fit["scroll"] <= 0, fit
    # Runs of one roll are told apart: every pair of the palette's colours far apart in CIELAB,
    # one ON and one OFF run still the product's blue and orange; ties of a sector column (as
    # shown, 3 decimals) are all the best.
    pal = page.evaluate(PALETTE_JS)
    assert pal["first"] == [pal["a"], pal["b"]] and len(pal["colors"]) >= 12, pal
    assert pal["min"] >= pal["need"] >= 20, pal
    assert page.evaluate(TIES_JS) == [True, True, True, False, False]
    page.screenshot(path=str(SHOTS / "compare_laps.png"), full_page=True)
    console.check("compare laps page")
    page.close()


def test_channel_math_is_plotted_and_a_bad_expression_is_explained(server, browser):
    url, api, runs = server
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{url}/compare/laps?laps={on}:1,{off}:1")
    page.wait_for_selector("#cl-body:not([hidden])", timeout=30_000)
    before = pixels(page, "#cl-plot-value canvas")["hash"]

    # A preset in the view's units: roll in degrees.
    page.fill("#cl-channel", "deg(theta)")
    page.press("#cl-channel", "Enter")
    page.wait_for_function("document.querySelector('#cl-plot-value').dataset.channel === 'deg(theta)'")
    assert page.locator("#cl-value-title").inner_text() == "Roll θ [deg]"
    # An expression of two channels: plotted, its text the axis label, kept in the address.
    page.fill("#cl-channel", "ltr * a_y")
    page.click("#cl-channel-form button")
    page.wait_for_function("document.querySelector('#cl-plot-value').dataset.channel === 'ltr * a_y'")
    assert pixels(page, "#cl-plot-value canvas")["hash"] != before
    assert "channel=ltr+*+a_y" in page.url
    d = _api_of_page(page, api)
    assert d["channel"] == "ltr * a_y" and len(d["laps"][0]["value"]) == len(d["s_m"])

    # An expression cut short: the column where it ends, not "?" (issue 23); the hint's channels
    # are the server's one list, the one its errors name.
    page.fill("#cl-channel", "v +")
    page.press("#cl-channel", "Enter")
    page.wait_for_selector("#cl-channel-msg.error")
    msg = page.locator("#cl-channel-msg").inner_text()
    assert "bad syntax at column 4" in msg and "?" not in msg, msg
    console.take_expected("status of 422", 1)
    config = _api_of_page(page, api)["math"]  # the page's last answer's list
    hint = page.locator("#cl-channel-names").inner_text()
    plain, wheels = hint.split("; where the plant measures wheel loads, ")
    assert plain.split(", ") + wheels.split(", ") == config["channels"] and len(config["channels"]) >= 19, hint
    assert page.locator("#cl-functions").inner_text() == ", ".join(config["functions"])
    page.fill("#cl-channel", "speed")
    page.press("#cl-channel", "Enter")
    page.wait_for_function("document.querySelector('#cl-channel-msg').textContent.includes('unknown channel')")
    named = page.locator("#cl-channel-msg").inner_text().split("(channels: ")[1].split(")")[0].split(", ")
    assert named == [c for c in config["channels"] if c not in config["wheel_channels"]], named  # a bicycle run
    console.take_expected("status of 422", 1)

    # A hostile expression: the server's one line beside the field; the last plot stays.
    page.fill("#cl-channel", "__import__('os').system('true')")
    page.press("#cl-channel", "Enter")
    page.wait_for_selector("#cl-channel-msg.error")
    msg = page.locator("#cl-channel-msg").inner_text()
    assert "only the functions" in msg and "abs" in msg, msg
    assert page.get_attribute("#cl-plot-value", "data-channel") == "ltr * a_y"
    console.take_expected("status of 422", 1)
    # An unknown channel in the histogram's field: its own message.
    page.fill("#cl-hist", "abs(roll)")
    page.press("#cl-hist", "Enter")
    page.wait_for_selector("#cl-hist-msg.error")
    assert "unknown channel 'roll'" in page.locator("#cl-hist-msg").inner_text()
    console.take_expected("status of 422", 1)
    # Fixed: the message goes, the histogram of the new expression is drawn.
    page.fill("#cl-hist", "deg(theta)")
    page.press("#cl-hist", "Enter")
    page.wait_for_function("document.querySelector('#cl-hist-canvas').dataset.expr === 'deg(theta)'")
    assert page.locator("#cl-hist-msg").inner_text() == ""
    assert pixels(page, "#cl-hist-canvas")["blue"] > 200
    console.check("compare laps page, channel math")
    page.close()


def test_a_run_without_a_lap_has_nothing_to_compare(server, browser):
    url, api, runs = server
    on, no_lap = runs[("bicycle", True)], runs["no_lap"]
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{url}/compare?a={on}&b={no_lap}")
    page.wait_for_selector("#cmp-msg.warn", timeout=30_000)
    msg = page.locator("#cmp-msg").inner_text()
    assert f"run {no_lap} (B) completed no lap" in msg and "Nothing to compare" in msg, msg
    assert page.locator("#cmp-body").is_hidden()
    # No metric and no green delta anywhere a user could see.
    assert page.eval_on_selector_all("td.better:not([hidden])", "els => els.filter(e => e.offsetParent).length") == 0
    assert page.eval_on_selector_all("#results-table tbody tr", "els => els.length") == 0
    # The laps page lists the run with nothing to pick.
    page.goto(f"{url}/compare/laps?runs={on},{no_lap}")
    page.wait_for_selector("#cl-body:not([hidden])", timeout=30_000)
    assert "completed no lap: nothing to compare" in page.locator(f"#cl-picker fieldset[data-run='{no_lap}']").inner_text()
    console.check("compare pages with a run of no lap")
    page.close()


def test_ab_page_events_bins_order_and_track_edges(server, browser):
    url, api, runs = server
    a, b = runs[("fourwheel", True)], runs[("fourwheel", False)]
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{url}/compare?a={a}&b={b}")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    cmp = api.get("/api/compare", params={"a": a, "b": b}).json()

    # Off-track events and deadline misses of both runs, B before A, the API's counts.
    rows = page.eval_on_selector_all("#events-table tbody tr", "els => els.map(e => [e.dataset.event, e.querySelector('th').textContent])")
    assert [r[0] for r in rows][:2] == ["off_tracks", "deadline_misses"]
    assert dict(rows)["off_tracks"] == "Off-track events" and dict(rows)["deadline_misses"] == "MPC deadline misses"
    assert assert_cells_equal(page, "#events-table", cmp) == 2 * len(cmp["events"])
    heads = page.eval_on_selector_all("#events-table thead th", "els => els.map(e => e.textContent)")
    assert heads[1:3] == ["Roll OFF (B)", "Roll ON (A)"]

    # The bins table: B before A, then the reduction; unstable bins marked, out of the headline.
    heads = page.eval_on_selector_all("#bins-table thead th", "els => els.map(e => e.textContent)")
    assert heads == ["|ay| [m/s²]", "n B", "n A", "|LTR| B", "|LTR| A", "Reduction", "In headline"]
    keys = page.eval_on_selector_all("#bins-table tbody tr", "els => els.map(e => [...e.querySelectorAll('[data-key]')].map(c => c.dataset.key.split('.').pop()))")
    assert keys and all(k == ["n_b", "n_a", "ltr_b", "ltr_a", "reduction_pct"] for k in keys)
    assert assert_cells_equal(page, "#bins-table", cmp) == 5 * len(cmp["ltr_bins"])
    marked = page.eval_on_selector_all("#bins-table tbody tr", "els => els.map(e => e.dataset.unstable === 'true')")
    assert marked == [x["unstable"] for x in cmp["ltr_bins"]] and any(marked)
    assert "unstable" in page.locator("#bins-table tbody tr.unstable").first.inner_text()
    assert assert_cells_equal(page, "#bins-best", cmp) == 1
    assert "stable" in page.locator("#bins-best").inner_text() and "left out" in page.locator("#bins-note").inner_text()
    heads = page.eval_on_selector_all("#results-table thead th", "els => els.map(e => e.textContent)")
    assert heads[1:4] == ["Roll OFF (B)", "Roll ON (A)", "Delta %"]

    # Both maps draw the track's edges (and the lap coloured on top).
    for s in ("a", "b"):
        census = page.evaluate(CENSUS_JS, f"#map-{s}")
        assert census["edge"] > 500, (s, census)
        assert pixels(page, f"#map-{s}")["colored"] > 300
    # The linked cursor: hovering a plot puts a ring on both maps at that distance; B's map left.
    order = page.eval_on_selector_all(".maps canvas.map", "els => els.map(e => e.id)")
    assert order == ["map-b", "map-a"]
    over = page.locator("#plot-v .u-over")
    over.scroll_into_view_if_needed()
    pb = over.bounding_box()
    over.hover(position={"x": pb["width"] * 0.5, "y": pb["height"] / 2})
    page.wait_for_function("document.querySelector('#map-a-overlay').dataset.cursor !== ''")
    ends = [page.get_attribute(f"#map-{s}-overlay", "data-cursor") for s in ("a", "b")]
    assert all(ends) and ends[0] != ends[1]  # two laps, two places at one distance
    # The link to the laps page carries both runs.
    assert page.get_attribute("#cmp-laps-link", "href") == f"/compare/laps?runs={b},{a}"
    console.check("compare page, fourwheel pair")
    page.close()


def test_runs_are_added_and_removed_from_the_page(server, browser):
    url, api, runs = server
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    page = browser.new_page(viewport={"width": 1360, "height": 900})
    console = Console(page)
    page.goto(f"{url}/compare/laps")
    page.wait_for_selector("#cl-msg.info", timeout=30_000)
    assert page.locator("#cl-body").is_hidden()
    # The select lists the runs with a completed lap (not the one stopped before its first).
    page.wait_for_function("document.querySelectorAll('#cl-add-run option').length > 1")
    listed = page.eval_on_selector_all("#cl-add-run option", "els => els.map(e => e.value).filter(Boolean)")
    assert str(on) in listed and str(off) in listed and str(runs["no_lap"]) not in listed
    page.select_option("#cl-add-run", str(on))
    page.click("#cl-add-btn")
    page.wait_for_selector("#cl-body:not([hidden])")
    fastest = {rid: min(api.get(f"/api/runs/{rid}/laps").json(), key=lambda l: l["time_s"])["lap"] for rid in (on, off)}
    assert page.eval_on_selector_all("#cl-laps-table tr[data-lap]", "els => els.map(e => e.dataset.lap)") == [f"{on}:{fastest[on]}"]
    # A typed id: that run comes with its fastest lap picked.
    page.fill("#cl-run-ids", str(off))
    page.click("#cl-add-btn")
    page.wait_for_function("document.querySelectorAll('#cl-laps-table tr[data-lap]').length === 2")
    assert sorted(page.eval_on_selector_all("#cl-laps-table tr[data-lap]", "els => els.map(e => e.dataset.lap)")) == \
        sorted([f"{on}:{fastest[on]}", f"{off}:{fastest[off]}"])
    # A typo is said, not sent.
    page.fill("#cl-run-ids", "7x")
    page.click("#cl-add-btn")
    page.wait_for_selector("#cl-msg.error")
    assert "Not a run id: 7x" in page.locator("#cl-msg").inner_text()
    # Removing a run drops its laps; the address keeps the state.
    page.click(f"#cl-picker button[data-remove='{on}']")
    page.wait_for_function("document.querySelectorAll('#cl-laps-table tr[data-lap]').length === 1")
    assert page.get_attribute("#cl-laps-table tr[data-lap]", "data-lap") == f"{off}:{fastest[off]}"
    assert f"runs={off}&" in page.url and "laps=" in page.url
    console.check("compare laps page, adding runs")  # the typo's message gone with the next answer
    page.close()
