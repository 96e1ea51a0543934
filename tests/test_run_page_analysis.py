"""The run page's analysis tools in a real browser (Playwright + Debian's Chromium).

A roll ON and a roll OFF 2-lap bicycle run (lockstep) on a live app. Hovering one plot puts
the cursor of all four plots at the same distance, the map's marker where the fastest lap is
at that distance (pixels of the marker layer against our own projection of the samples), and
the readout at each lap's values there; hovering the map moves the plots' cursor; a drag zooms
all plots to one x range, Reset zoom and a double-click undo it. The replay: a scrubbed time
shows the API's sample in force at that time, play advances it and stops at the end. Defects
of issue 14: a roll OFF run's roll axis spans a few degrees (uPlot gave 0 to 100 for data all
0), roll is plotted in degrees, and the laps table shows all its columns at 1366 px.
Screenshots: run.png (cursor on a roll ON run), run_replay.png (a replay mid-lap).
"""

from __future__ import annotations

import math

import httpx
import numpy as np
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, app_server
from support import finished_runs

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "run-analysis-token"
CURSOR_COLOR = (0x1F, 0x29, 0x33)  # run_cursor.js CURSOR_COLOR: the reference lap at the cursor
ROBOT_COLOR = (0xC2, 0x18, 0x5B)   # run_cursor.js ROBOT_COLOR: the replay's robot
CHANNELS = ("v", "ltr", "theta", "a_y")

# Each plot of the run page's link group as the page has it: its cursor (uPlot's state and the
# DOM line's pixel), its x and y scales.
GROUP_JS = """async () => {
  const m = await import('/static/js/charts.js');
  return m.linkGroup('run').plots.map((u) => {
    const over = u.over.getBoundingClientRect(), line = u.root.querySelector('.u-cursor-x').getBoundingClientRect();
    const left = u.cursor.left;
    return {id: u.root.parentElement.id, left, x: left >= 0 ? u.posToVal(left, 'x') : null, dom: line.left - over.left,
            width: over.width, xmin: u.scales.x.min, xmax: u.scales.x.max, ymin: u.scales.y.min, ymax: u.scales.y.max,
            ydata: u.data.slice(1).flat().filter((v) => v !== null && v !== undefined)};
  });
}"""

# Each plot's legend as shown: plot id -> {series label: value text}.
LEGEND_JS = """() => Object.fromEntries([...document.querySelectorAll('.plots-grid .plot')].map((p) => [p.id,
  Object.fromEntries([...p.querySelectorAll('.u-legend .u-series')].map((tr) =>
    [tr.querySelector('.u-label').textContent, tr.querySelector('.u-value').textContent]))]))"""

# Each plot's y-axis label, its drawn width and the height of the plot it runs along (CSS px).
YLABELS_JS = """async () => {
  const m = await import('/static/js/charts.js');
  return m.linkGroup('run').plots.map((u) => ({id: u.root.parentElement.id, label: u.axes[1].label,
    width: m.labelWidth(u.axes[1].label), room: u.bbox.height / (window.devicePixelRatio || 1)}));
}"""

# Centroid (CSS px) of the marker layer's pixels of one colour, and how many there are.
CENTROID_JS = """([sel, rgb]) => {
  const c = document.querySelector(sel), r = window.devicePixelRatio || 1;
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0, sx = 0, sy = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] < 200 || Math.abs(d[i] - rgb[0]) > 24 || Math.abs(d[i + 1] - rgb[1]) > 24 || Math.abs(d[i + 2] - rgb[2]) > 24) continue;
    const p = i / 4; n++; sx += p % c.width; sy += Math.floor(p / c.width);
  }
  return n ? {n, x: (sx / n + 0.5) / r, y: (sy / n + 0.5) / r} : {n};
}"""

# The map canvas's drawing box (content box) in page pixels, and the marker layer's.
BOXES_JS = """() => {
  const box = (c) => { const r = c.getBoundingClientRect();
    return {left: r.left + c.clientLeft, top: r.top + c.clientTop, w: c.clientWidth, h: c.clientHeight}; };
  return {map: box(document.querySelector('#track-map')), overlay: box(document.querySelector('#map-overlay'))};
}"""


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("run_analysis"), TOKEN) as (url, _app):
        api = httpx.Client(base_url=url, timeout=60)
        runs = finished_runs(api, plants=("bicycle",), laps=2, headers={"Authorization": f"Bearer {TOKEN}"})
        yield url, api, {roll: rid for (_plant, roll), rid in runs.items()}


class Run:
    """A run's API data and the geometry the page should show (our own computation of it)."""

    def __init__(self, api, rid: int):
        self.id = rid
        self.json = api.get(f"/api/runs/{rid}").json()
        self.laps = api.get(f"/api/runs/{rid}/laps").json()
        self.samples = {k: np.asarray(v, dtype=float) for k, v in api.get(f"/api/runs/{rid}/samples").json().items()}
        self.length = self.json["summary"]["track_length_m"]
        self.fastest = min(self.laps, key=lambda l: l["time_s"])["lap"]

    def lap(self, k: int) -> dict:
        """Lap k's columns against the distance into the lap (as laps.js RunTrace.lap)."""
        sel = self.samples["lap"] == k
        cols = {c: self.samples[c][sel] for c in ("t", "x", "y", *CHANNELS)}
        cols["s"] = self.samples["progress_m"][sel] - (k - 1) * self.length
        return cols

    def projection(self, w: float, h: float, pad: float = 18):
        """World (x, y) to map pixels: the completed laps' bounding box fitted, equal aspect, y up."""
        laps = [self.lap(l["lap"]) for l in self.laps]
        x0, x1 = min(l["x"].min() for l in laps), max(l["x"].max() for l in laps)
        y0, y1 = min(l["y"].min() for l in laps), max(l["y"].max() for l in laps)
        k = min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0))
        ox, oy = (w - k * (x1 - x0)) / 2, (h - k * (y1 - y0)) / 2
        return lambda x, y: (ox + (x - x0) * k, h - oy - (y - y0) * k)


def open_run(browser, base_url: str, rid: int, width: int = 1366):
    # tall enough for the plots, the map and the replay at once (mouse positions are the viewport's)
    page = browser.new_page(viewport={"width": width, "height": 2800})
    console = Console(page)
    page.goto(f"{base_url}/runs/{rid}")
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_function("document.querySelectorAll('.plot .uplot').length === 4")
    return page, console


def screenshot(page, name: str) -> None:
    """The page down to its content's end (the tall test viewport would pad it with blank; a
    smaller one would move the mouse off the plot it hovers)."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    bottom = page.evaluate("Math.ceil(document.querySelector('main').getBoundingClientRect().bottom)")
    page.screenshot(path=str(SHOTS / name), clip={"x": 0, "y": 0, "width": page.viewport_size["width"], "height": bottom})


def group(page) -> dict:
    return {p["id"]: p for p in page.evaluate(GROUP_JS)}


def over_box(page, ch: str) -> dict:
    return page.locator(f"#plot-{ch} .u-over").bounding_box()


def assert_marker_at(page, color, expected_px, what: str) -> None:
    got = page.evaluate(CENTROID_JS, ["#map-overlay", list(color)])
    assert got["n"] > 20, f"no {what} marker on the map: {got}"
    assert math.hypot(got["x"] - expected_px[0], got["y"] - expected_px[1]) < 2.0, f"{what} marker at {got}, expected {expected_px}"


def test_linked_cursor_map_marker_and_readout(app, browser):
    base_url, api, ids = app
    run = Run(api, ids[True])
    page, console = open_run(browser, base_url, run.id)
    boxes = page.evaluate(BOXES_JS)
    assert boxes["overlay"] == boxes["map"], boxes  # the marker layer lies exactly on the map
    project = run.projection(boxes["map"]["w"], boxes["map"]["h"])

    # Hover plot 1 at 40 % of its width: every plot's cursor at the same distance.
    box = over_box(page, "v")
    page.mouse.move(box["x"] + 0.4 * box["width"], box["y"] + 0.5 * box["height"])
    page.wait_for_function("document.querySelector('#cursor-s').dataset.s !== ''")
    plots = group(page)
    assert set(plots) == {f"plot-{c}" for c in CHANNELS}
    s = plots["plot-v"]["x"]
    assert 0.3 * run.length < s < 0.5 * run.length, s
    for p in plots.values():
        px_m = (p["xmax"] - p["xmin"]) / p["width"]  # one pixel in metres
        assert p["x"] is not None and abs(p["x"] - s) <= px_m, (p["id"], p["x"], s)
        assert abs(p["dom"] - p["left"]) <= 1.5, p  # the drawn line is where uPlot's cursor is
    assert abs(float(page.get_attribute("#cursor-s", "data-s")) - s) <= 1e-9

    # The readout: each lap's values at that distance, from the API's samples.
    rows = page.eval_on_selector_all("#readout-table tbody tr", """els => els.map((r) => [+r.dataset.lap,
        Object.fromEntries([...r.querySelectorAll('td[data-ch]')].map((td) => [td.dataset.ch, +td.dataset.value]))])""")
    assert sorted(k for k, _ in rows) == [l["lap"] for l in run.laps]
    for k, values in rows:
        lap = run.lap(k)
        for ch in CHANNELS:
            want = np.interp(s, lap["s"], lap[ch]) * (180 / math.pi if ch == "theta" else 1)
            assert values[ch] == pytest.approx(want, abs=1e-9), (k, ch)

    # Each plot's legend says what the readout says, lap by lap: one value at the cursor's
    # distance (not the nearest sample's) and one rounding (issue 23: -7.566 beside -7.65).
    texts = page.eval_on_selector_all("#readout-table tbody tr", """els => els.map((r) => [r.dataset.lap,
        Object.fromEntries([...r.querySelectorAll('td[data-ch]')].map((td) => [td.dataset.ch, td.textContent]))])""")
    legends = page.evaluate(LEGEND_JS)
    for k, shown in texts:
        for ch in CHANNELS:
            assert legends[f"plot-{ch}"][f"lap {k}"] == shown[ch], (ch, k, legends[f"plot-{ch}"], shown)

    # The map's marker: the fastest lap at s, where our projection puts it.
    ref = run.lap(run.fastest)
    xy = np.interp(s, ref["s"], ref["x"]), np.interp(s, ref["s"], ref["y"])
    marked = [float(v) for v in page.get_attribute("#map-overlay", "data-cursor").split(",")]
    assert marked == pytest.approx(xy, abs=1e-9)
    assert_marker_at(page, CURSOR_COLOR, project(*xy), "cursor")
    screenshot(page, "run.png")

    # Hovering the map: the plots' cursor goes to the distance of the nearest point of the lap.
    j = int(0.7 * len(ref["s"]))
    u, v = project(ref["x"][j], ref["y"][j])
    page.mouse.move(boxes["map"]["left"] + u, boxes["map"]["top"] + v)
    page.wait_for_function("(s) => Math.abs(+document.querySelector('#cursor-s').dataset.s - s) < 0.2", arg=float(ref["s"][j]))
    plots = group(page)
    for p in plots.values():
        assert abs(p["x"] - ref["s"][j]) < 0.2, (p["id"], p["x"], ref["s"][j])
    # Leaving the map hides every cursor.
    page.mouse.move(5, 5)
    page.wait_for_function("document.querySelector('#cursor-s').dataset.s === ''")
    assert all(p["left"] < 0 for p in group(page).values())
    console.check("run page, linked cursor")
    page.close()


def new_plot_range(page, xs) -> list:
    """The x range of a plot added to the page's link group (as a live run's page redraws its
    plots per lap), after its first draw; the plot is removed again."""
    return page.evaluate("""async (xs) => {
      const m = await import('/static/js/charts.js');
      const div = document.createElement('div');
      document.querySelector('#plots-panel').append(div);
      const u = m.overlayPlot(div, [{x: xs, y: xs.map((x) => x * x), label: 'extra', color: '#2ca02c'}], {sync: 'run'});
      await new Promise((res) => requestAnimationFrame(() => setTimeout(res, 50)));
      const r = [u.scales.x.min, u.scales.x.max];
      u.destroy(); div.remove();
      return r;
    }""", xs)


def zoom_shade(page, px) -> bool:
    """Whether the marker layer has the zoom's translucent yellow at map pixel px."""
    rgba = page.evaluate("""([x, y]) => { const c = document.querySelector('#map-overlay'), r = window.devicePixelRatio || 1;
      return [...c.getContext('2d').getImageData(Math.round(x * r), Math.round(y * r), 1, 1).data]; }""", [px[0], px[1]])
    r, g, b, a = rgba
    return 60 < a < 200 and r > 200 and g > 150 and b < 60


def test_zoom_one_plot_zooms_all_and_resets(app, browser):
    base_url, api, ids = app
    run = Run(api, ids[True])
    page, console = open_run(browser, base_url, run.id)
    boxes = page.evaluate(BOXES_JS)
    project = run.projection(boxes["map"]["w"], boxes["map"]["h"])
    full = group(page)["plot-v"]
    assert page.locator("#reset-zoom").is_disabled()
    # A new plot with less distance than the others, not zoomed: it shows the group's whole
    # range, and its own first autoscale zooms nobody.
    assert new_plot_range(page, [2, 5, 10]) == [full["xmin"], full["xmax"]]
    assert page.locator("#reset-zoom").is_disabled()
    for p in group(page).values():
        assert (p["xmin"], p["xmax"]) == (full["xmin"], full["xmax"]), p["id"]

    def drag(ch, f0, f1):
        b = over_box(page, ch)
        y = b["y"] + 0.5 * b["height"]
        page.mouse.move(b["x"] + f0 * b["width"], y)
        page.mouse.down()
        page.mouse.move(b["x"] + f1 * b["width"], y, steps=8)
        page.mouse.up()

    drag("v", 0.2, 0.5)
    page.wait_for_function("!document.querySelector('#reset-zoom').disabled")
    plots = group(page)
    lo, hi = plots["plot-v"]["xmin"], plots["plot-v"]["xmax"]
    assert full["xmin"] < lo < hi < full["xmax"] and hi - lo < 0.5 * (full["xmax"] - full["xmin"]), (lo, hi, full)
    for p in plots.values():
        assert (p["xmin"], p["xmax"]) == (lo, hi), p["id"]
    # The map highlights the zoomed part of the fastest lap: its points between lo and hi.
    ref = run.lap(run.fastest)
    inside = (ref["s"] >= lo) & (ref["s"] <= hi)
    mid = np.flatnonzero(inside)[inside.sum() // 2]
    assert zoom_shade(page, project(ref["x"][mid], ref["y"][mid])), "the zoomed part is not highlighted"
    far = np.flatnonzero(ref["s"] > hi + 3)[0]
    assert not zoom_shade(page, project(ref["x"][far], ref["y"][far]))

    # A plot drawn anew while zoomed (as a live run's page does per lap) starts at the group's
    # range, and leaves the others' alone (its own first autoscale is not a user's zoom).
    assert new_plot_range(page, [2, 5, 10]) == [lo, hi]
    for p in group(page).values():
        assert (p["xmin"], p["xmax"]) == (lo, hi), p["id"]

    page.click("#reset-zoom")
    page.wait_for_function("document.querySelector('#reset-zoom').disabled")
    for p in group(page).values():
        assert (p["xmin"], p["xmax"]) == (full["xmin"], full["xmax"]), p["id"]
    assert not zoom_shade(page, project(ref["x"][mid], ref["y"][mid]))

    # Zoom on another plot, undo with a double-click on a third.
    drag("ltr", 0.6, 0.9)
    page.wait_for_function("!document.querySelector('#reset-zoom').disabled")
    zoomed = group(page)
    assert len({(p["xmin"], p["xmax"]) for p in zoomed.values()}) == 1 and zoomed["plot-a_y"]["xmin"] > full["xmin"]
    b = over_box(page, "theta")
    page.mouse.dblclick(b["x"] + 0.5 * b["width"], b["y"] + 0.5 * b["height"])
    page.wait_for_function("document.querySelector('#reset-zoom').disabled")
    for p in group(page).values():
        assert (p["xmin"], p["xmax"]) == (full["xmin"], full["xmax"]), p["id"]
    console.check("run page, zoom")
    page.close()


def replay_state(page) -> dict:
    return page.evaluate("""() => { const r = document.querySelector('#replay-readout');
      return {t: +r.dataset.t, index: +r.dataset.index, playing: document.querySelector('#replay-box').dataset.playing,
              cells: Object.fromEntries([...r.querySelectorAll('td[data-ch]')].map((td) => [td.dataset.ch, [+td.dataset.value, td.textContent]]))}; }""")


def test_replay_scrub_play_and_stop_at_the_end(app, browser):
    base_url, api, ids = app
    run = Run(api, ids[True])
    page, console = open_run(browser, base_url, run.id)
    assert page.locator("#replay-box").is_visible()
    t = run.samples["t"]
    assert float(page.get_attribute("#replay-scrub", "min")) == t[0] and float(page.get_attribute("#replay-scrub", "max")) == t[-1]
    boxes = page.evaluate(BOXES_JS)
    project = run.projection(boxes["map"]["w"], boxes["map"]["h"])

    # Click the scrubber at 60 % of its width: the readout is the API's sample in force then.
    sb = page.locator("#replay-scrub").bounding_box()
    page.mouse.click(sb["x"] + 0.6 * sb["width"], sb["y"] + sb["height"] / 2)
    page.wait_for_function("+document.querySelector('#replay-readout').dataset.t > 0")
    st = replay_state(page)
    ts = float(page.input_value("#replay-scrub"))
    assert st["t"] == pytest.approx(ts) and 0.4 * t[-1] < ts < 0.8 * t[-1], (st, ts)
    i = int(np.searchsorted(t, ts, side="right") - 1)
    assert st["index"] == i
    for ch in ("t", "lap", "v", "ltr", "theta"):
        assert st["cells"][ch][0] == run.samples[ch][i], ch
    assert st["cells"]["theta"][1] == f"{math.degrees(run.samples['theta'][i]):.2f}"  # roll shown in degrees
    assert st["cells"]["lap"][1] == str(int(run.samples["lap"][i]))
    # The Viser live view's replay of this run at this time (webui.replay): a page that is there.
    href = page.get_attribute("#replay-3d", "href")
    assert href == f"/viser/?run={run.id}&t={t[i]:.2f}"
    assert api.get(href).status_code == 200
    # The robot's marker at that sample's position; every plot's cursor at its distance in its lap.
    xy = run.samples["x"][i], run.samples["y"][i]
    assert [float(v) for v in page.get_attribute("#map-overlay", "data-robot").split(",")] == pytest.approx(xy, abs=1e-9)
    assert_marker_at(page, ROBOT_COLOR, project(*xy), "robot")
    s = run.samples["progress_m"][i] - (run.samples["lap"][i] - 1) * run.length
    for p in group(page).values():
        assert abs(p["x"] - s) <= (p["xmax"] - p["xmin"]) / p["width"], (p["id"], p["x"], s)
    screenshot(page, "run_replay.png")

    # Play at 4x for a while: t advances; pause: it stays.
    page.select_option("#replay-speed", "4")
    page.click("#replay-play")
    page.wait_for_function("(t) => +document.querySelector('#replay-readout').dataset.t > t + 0.5", arg=ts)
    page.click("#replay-play")
    paused = replay_state(page)
    assert paused["playing"] == "false" and page.inner_text("#replay-play") == "Play"
    page.wait_for_timeout(300)
    assert replay_state(page)["t"] == paused["t"]

    # From near the end, play runs to the last sample and stops there.
    page.fill("#replay-scrub", str(t[-1] - 0.5))
    page.click("#replay-play")
    page.wait_for_function("document.querySelector('#replay-box').dataset.playing === 'false'", timeout=30_000)
    end = replay_state(page)
    assert end["t"] == t[-1] and end["index"] == len(t) - 1 and page.inner_text("#replay-play") == "Play"
    console.check("run page, replay")
    page.close()


# The compare-with order (compare_choice.js) on runs made up to hold each rule apart: the twin
# outside a study before a newer twin of a study, then the other roll's other runs (newest
# first), then the same roll; params equal whatever the order of their keys.
CHOICES_JS = """async () => {
  const m = await import('/static/js/compare_choice.js');
  const laps = await import('/static/js/laps.js');
  const base = {track_id: 1, plant: 'bicycle', laps_requested: 2, study_id: null};
  const run = {...base, id: 10, roll: false, params: {mpc: {v_max: 3, q: [1, 2]}, plant: {h: 0.2}}};
  const others = [
    {...base, id: 40, roll: true, params: {mpc: {v_max: 2.5, q: [1, 2]}, plant: {h: 0.2}}},     // other params
    {...base, id: 30, roll: true, study_id: 7, params: {plant: {h: 0.2}, mpc: {q: [1, 2], v_max: 3}}}, // a study's twin
    {...base, id: 20, roll: true, params: {plant: {h: 0.2}, mpc: {v_max: 3, q: [1, 2]}}},         // the twin
    {...base, id: 50, roll: false, params: run.params},                                           // same roll
    {...base, id: 60, roll: true, plant: 'fourwheel', params: run.params},                         // another plant
    {...base, id: 70, roll: true, laps_requested: 5, params: run.params},                          // other laps
    run,
  ];
  return {order: m.compareChoices(run, others).map((r) => [r.id, r.twin]),
          laps: [0, 1, 2].map(laps.lapsText)};
}"""


def test_compare_with_defaults_to_the_runs_twin(app, browser):
    base_url, api, ids = app
    page, console = open_run(browser, base_url, ids[False])
    got = page.evaluate(CHOICES_JS)
    assert got["order"] == [[20, True], [30, True], [70, False], [60, False], [40, False], [50, False]], got
    assert got["laps"] == ["0 laps", "1 lap", "2 laps"]
    # On the page: the roll ON run of the same track, plant, laps and params is the default.
    page.wait_for_selector("#compare-with:not([hidden])")
    assert page.input_value("#compare-other") == str(ids[True])
    text = page.locator("#compare-other option").first.inner_text()
    assert text == f"#{ids[True]}: roll ON, bicycle, 2 laps (twin)", text
    # Every plot's y-axis label fits along its plot (uPlot cuts a longer one: "Lateral acceleration a_y [m").
    for p in page.evaluate(YLABELS_JS):
        assert p["label"] and p["width"] <= p["room"], p
    console.check("run page, compare with")
    # A page address that names no run: a page saying so with a way back, not the API's JSON.
    resp = page.goto(f"{base_url}/runs/abc")
    assert resp.status == 404 and "text/html" in resp.headers["content-type"]
    assert "'abc' is not a run id" in page.locator("#page-error-msg").inner_text()
    page.click("#page-error-back")
    page.wait_for_url(f"{base_url}/")
    page.close()


def test_a_run_page_opened_as_its_run_ends_shows_the_finished_run(app, browser):
    """Issue 23: a page opened while its run drove its last metres threw "Invalid array length",
    drew its first plot 12.9 s later and kept an empty "Live telemetry" panel on the completed run."""
    base_url, api, ids = app
    tid = api.get(f"/api/runs/{ids[True]}").json()["track_id"]
    rid = api.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": True, "laps": 1},
                   headers={"Authorization": f"Bearer {TOKEN}"}).json()["id"]
    page = browser.new_page(viewport={"width": 1366, "height": 1400})
    console = Console(page)
    page.goto(f"{base_url}/runs/{rid}")
    page.wait_for_function("document.querySelector('#run-status').textContent === 'completed'", timeout=120_000)
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    page.wait_for_function("document.querySelectorAll('.plots-grid .plot .uplot').length === 4")
    assert page.locator("#live-panel").is_hidden()
    assert page.locator("#replay-box").is_visible()
    console.check("run page opened as its run ended")
    page.close()


def test_roll_in_degrees_and_a_flat_roll_axis(app, browser):
    base_url, api, ids = app
    # roll ON: the roll plot's data are the API's radians in degrees
    on = Run(api, ids[True])
    page, console = open_run(browser, base_url, on.id)
    theta = group(page)["plot-theta"]
    want = max(np.abs(on.lap(l["lap"])["theta"]).max() for l in on.laps) * 180 / math.pi
    assert want > 5 and max(abs(v) for v in theta["ydata"]) == pytest.approx(want, rel=1e-12)
    assert page.inner_text("#plot-theta >> xpath=preceding-sibling::h3") == "Roll θ [deg]"
    assert "Roll θ [deg]" in page.locator("#map-channel option").all_inner_texts()
    console.check("roll ON run page")
    page.close()

    # roll OFF on the bicycle: roll is exactly 0; its axis spans a few degrees around 0, not 0-100.
    off = Run(api, ids[False])
    assert not off.samples["theta"].any()
    page, console = open_run(browser, base_url, off.id)
    theta = group(page)["plot-theta"]
    assert theta["ymin"] < 0 < theta["ymax"] and theta["ymax"] - theta["ymin"] <= 6, theta
    console.check("roll OFF run page")
    page.close()


def test_laps_table_fits_at_1366(app, browser):
    base_url, api, ids = app
    page, console = open_run(browser, base_url, ids[False], width=1366)
    fit = page.evaluate("""() => {
      const t = document.querySelector('#laps-table'), ths = t.querySelectorAll('thead th');
      const panel = t.closest('.panel'), pr = panel.getBoundingClientRect();
      return {n: ths.length, last: ths[ths.length - 1].getBoundingClientRect().right,
              edge: pr.right - parseFloat(getComputedStyle(panel).paddingRight),
              scroll: t.parentElement.scrollWidth - t.parentElement.clientWidth};
    }""")
    assert fit["n"] >= 9, fit
    assert fit["last"] <= fit["edge"] + 0.5 and fit["scroll"] <= 0, fit
    console.check("run page at 1366 px")
    page.close()
