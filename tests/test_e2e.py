"""The user's whole path in one browser session (Playwright + Debian's Chromium), live server.

The whole app (API, dashboard pages, Viser live view and track editor through the relay) on
uvicorn, a temporary SQLite database and an operator token. In the browser, as a user:

1. the dashboard, then the links to the track editor (the dashboard's own link when it has
   one; today it has none, so the live view's "track editor" link, with a warning);
2. a track made of 8 real mouse clicks on the ground of the editor's 3D canvas (the screen
   positions projected through the camera the browser reports; where each point landed is
   read back from the editor's scene state), named, saved with the GUI button, its raceline
   computed with the progress bar followed to the end; /api/tracks and the raceline agree;
3. on the dashboard, that track: a lockstep roll OFF run and a real-time (watchable) roll ON
   run of 2 laps from the form;
4. the live view in two browsers (two contexts) while the real-time run drives: both receive
   robot-pose updates (WebSocket frames decoded), both 3D canvases change between two captures
   (2-3 s apart: with software WebGL on 2 cores one capture takes ~1 s while the scene
   streams), the readout's time advances, neither canvas is blank;
5. both runs completed: the comparison opened from the runs table, every number of its
   tables equal to /api/compare, and every report format downloaded.

Any console error or page error fails (except Chromium's notice about Viser's passive
pointer listeners). Screenshots: tests.browser.SHOTS/e2e_*.png (data/screenshots by default).
"""

from __future__ import annotations

import math
import re
import time
import warnings

import httpx
import pytest

from browser import (HAVE_CHROMIUM, MAGIC, NO_CHROMIUM, PASSIVE_LISTENER, SHOTS, Console, app_server,
                     assert_cells_equal, assert_not_blank, camera_ready, canvas_image, changed_fraction, download,
                     project, wait_until)

pytestmark = [pytest.mark.browser, pytest.mark.realtime, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "e2e-operator-token"
TRACK_NAME = "e2e octagon"
# An ellipse of 3 m x 2 m through 8 clicked points: 15.9 m, tightest radius 1.06 m at the
# editor's default width of 1.1 m (the robot needs ~1 m radii and >= 0.5 m of width).
CLICKS = [(3.0 * math.cos(k * math.pi / 4), 2.0 * math.sin(k * math.pi / 4)) for k in range(8)]
VIEWPORT = {"width": 1360, "height": 900}
VMAX = 1.2  # m/s: the real-time run's 2 laps take ~26 s, time enough to watch it on a 2-core machine
LIVE_VIEWPORT = {"width": 1100, "height": 720}


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("e2e"), TOKEN) as (url, app):
        yield url, app


def _new_viser_client(server, before: set, timeout: float = 30.0):
    """The Viser client a page just opened (a client id not in `before`), once it reported its camera."""
    wait_until(lambda: set(server.get_clients()) - before, timeout=timeout, what="the page's WebSocket through the relay",
               step=0.05)
    client = server.get_clients()[max(set(server.get_clients()) - before)]
    wait_until(lambda: camera_ready(client), timeout=timeout, what="the browser's camera", step=0.05)
    return client


def _open_editor(page, base_url: str) -> None:
    """Follow the links: the dashboard's to the editor, or to the live view and the live view's
    'track editor' link."""
    direct = page.locator("a[href*='/viser/editor']")
    live_link = page.locator("a[href*='/viser']")
    if direct.count():
        direct.first.click()
    else:
        if live_link.count():
            live_link.first.click()
        else:
            warnings.warn("the dashboard links neither the track editor nor the live view: opened /viser/ by URL")
            page.goto(base_url + "/viser/")
        page.wait_for_url("**/viser/")
        page.get_by_role("link", name="track editor").click(timeout=30_000)
    page.wait_for_url("**/viser/editor/")


def _pump_until(page, predicate, timeout: float, what: str) -> None:
    """wait_until for conditions fed by Playwright events, which arrive while the page waits."""
    t0 = time.perf_counter()
    while not predicate():
        assert time.perf_counter() - t0 < timeout, f"timed out after {timeout} s waiting for {what}"
        page.wait_for_timeout(50)


def _readout_t(page) -> float | None:
    """The simulated time the live view's readout shows ('t 12.34 s'), None if not shown yet."""
    readout = page.locator("table", has_text="lean target").first
    m = re.search(r"(?m)^\s*t\s+(\d+(?:\.\d+)?) s", readout.inner_text()) if readout.count() else None
    return float(m.group(1)) if m else None


def test_user_path_editor_runs_live_view_compare_reports(live, browser):
    from rollrace.bench.live import FrameCounter

    base_url, app = live
    scene, editor = app.state.viser, app.state.viser.editor
    SHOTS.mkdir(parents=True, exist_ok=True)
    api = httpx.Client(base_url=base_url, timeout=60)
    t_start = time.perf_counter()
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    page = context.new_page()
    console = Console(page, ignore=(PASSIVE_LISTENER,))

    # --- 1. the dashboard, then the track editor ---------------------------------------------
    page.goto(base_url + "/")
    page.wait_for_function("document.querySelectorAll('#f-track option').length > 0")
    page.wait_for_selector("#runs-empty:not([hidden])")
    page.screenshot(path=str(SHOTS / "e2e_dashboard.png"), full_page=True)
    console.check("dashboard")
    before = set(editor.server.get_clients())
    _open_editor(page, base_url)
    client = _new_viser_client(editor.server, before)
    wait_until(lambda: client.client_id in editor.sessions, timeout=30.0, what="the editor session", step=0.05)
    session = editor.sessions[client.client_id]  # this browser's own unsaved track
    page.get_by_role("button", name="Save to database").wait_for(timeout=30_000)
    page.wait_for_timeout(1500)  # the first software-WebGL frames
    assert session.points == []

    # --- 2. a track by mouse clicks on the ground ----------------------------------------------
    box = page.locator("canvas").first.bounding_box()
    for k, (x, y) in enumerate(CLICKS):
        u, v = project(client.camera, (x, y, 0.0))
        assert 0 < u < 0.68 * box["width"] and 0 < v < box["height"], f"point {k} off the free canvas at {(u, v)}"
        page.mouse.click(box["x"] + u, box["y"] + v)
        wait_until(lambda: len(session.points) == k + 1, timeout=30.0, what=f"click {k} added a point", step=0.02)
        px, py = session.points[k]
        assert math.hypot(px - x, py - y) < 0.1, f"click {k} aimed at {(x, y)} landed at {(px, py)}"
    page.get_by_text(re.compile(r"\d+\.\d+ m, 8 points, width 1\.10 m")).wait_for(timeout=30_000)
    assert session.analysis.ok, session.analysis.message

    # The GUI's text field has no accessible name: the input after its "Name" label.
    name_box = page.get_by_text("Name", exact=True).locator("xpath=following::input[1]")
    assert name_box.input_value() == "new track"
    name_box.fill(TRACK_NAME)
    name_box.press("Enter")
    wait_until(lambda: session.name == TRACK_NAME, timeout=30.0, what="the name typed", step=0.02)
    # Saving is a write: the operator token, typed into the editor's own field.
    token_box = page.get_by_text("Operator token", exact=True).locator("xpath=following::input[1]")
    token_box.fill(TOKEN)
    token_box.press("Enter")
    wait_until(lambda: session.panel.token.value == TOKEN, timeout=30.0, what="the token typed", step=0.02)
    page.get_by_role("button", name="Save to database").click()
    page.get_by_text(re.compile(rf"saved as '{TRACK_NAME}' \(#\d+\)")).wait_for(timeout=30_000)
    rl_button = page.get_by_role("button", name="Compute raceline")
    wait_until(rl_button.is_enabled, timeout=30.0, what="Compute raceline enabled", step=0.05)
    rl_button.click()
    progress = page.get_by_role("progressbar").first
    page.get_by_text(re.compile(r"raceline: lap \d+\.\d+ s, \d+ points")).wait_for(timeout=90_000)
    assert progress.get_attribute("aria-valuenow") == "100", progress.get_attribute("aria-valuenow")
    page.wait_for_timeout(1000)
    assert_not_blank(canvas_image(page, SHOTS / "e2e_editor.png"), "the editor's canvas")
    console.check("track editor", page_messages=False)

    tracks = {t["name"]: t for t in api.get("/api/tracks").json()}
    assert TRACK_NAME in tracks, list(tracks)
    track_id = tracks[TRACK_NAME]["id"]
    stored = api.get(f"/api/tracks/{track_id}").json()
    assert stored["data"]["width_m"] == pytest.approx(1.1) and len(stored["data"]["points"]) == 8
    assert stored["data"]["points"] == [[round(x, 4), round(y, 4)] for x, y in session.points]
    r = api.get(f"/api/tracks/{track_id}/raceline")
    assert r.status_code == 200, r.text
    rl = r.json()
    assert len(rl["x"]) == len(rl["y"]) == len(rl["v"]) > 100 and min(rl["v"]) > 0
    assert max(map(abs, rl["x"])) < 3.6 and max(map(abs, rl["y"])) < 2.6  # within the track

    # --- 3. the dashboard: a lockstep roll OFF run on that track --------------------------------
    page.goto(base_url + "/")
    page.wait_for_function("(n) => [...document.querySelectorAll('#f-track option')].some(o => o.textContent === n)",
                           arg=TRACK_NAME)
    page.fill("#token", TOKEN)
    page.click("#token-save")  # checked with the server, then kept
    page.wait_for_function("(t) => localStorage.getItem('rollrace.operatorToken') === t", arg=TOKEN)
    page.select_option("#f-track", label=TRACK_NAME)
    page.select_option("#f-plant", "bicycle")
    page.fill("#f-laps", "2")
    page.fill("#f-vmax", str(VMAX))

    def start(roll: str, realtime: bool, laps: int = 2) -> dict:
        page.fill("#f-laps", str(laps))
        page.check(f"input[name=roll][value={roll}]")
        page.set_checked("#f-realtime", realtime)
        page.click("#start-btn")
        page.wait_for_function("(r) => document.querySelector('#control-msg.ok')?.textContent.includes(r)",
                               arg=f"roll {roll.upper()}")
        run = max(api.get("/api/runs").json(), key=lambda r: r["id"])
        assert (run["roll"], run["realtime"], run["track_id"], run["laps_requested"], run["plant"]) == \
            (roll == "on", realtime, track_id, laps, "bicycle"), run
        assert run["v_max"] == pytest.approx(VMAX)
        return run

    off_id = start("off", realtime=False)["id"]

    # --- 4. the live view in two browsers (two contexts); a real-time roll ON run to watch ------
    # Opened before the 2-lap real-time run starts (it drives ~25 s): the view follows the newest
    # running run, so it switches to the roll ON run when it starts. The lockstep run is done by
    # then (seconds of CPU); the dashboard's table says so.
    viewers = []
    for n in (1, 2):
        ctx = browser.new_context(viewport=LIVE_VIEWPORT)
        p = ctx.new_page()
        viewers.append((ctx, p, Console(p, ignore=(PASSIVE_LISTENER,)), FrameCounter(p, scene.robot.trunk_name)))
        before = set(scene.server.get_clients())
        p.goto(base_url + "/viser/", wait_until="load", timeout=30_000)
        _new_viser_client(scene.server, before)
    boxes = {}
    for n, (_, p, _, _) in enumerate(viewers, start=1):  # a page's first capture is slow: before the run
        boxes[p] = p.locator("canvas").first.bounding_box()
        assert_not_blank(canvas_image(p, box=boxes[p]), f"live view {n} before the run")
    page.wait_for_selector(f"#runs-body tr[data-run-id='{off_id}'][data-status=completed]", timeout=60_000)
    # Five real-time laps (~50 s): the live views are checked while it drives, and on a busy
    # machine each page capture alone can take several seconds.
    on_id = start("on", realtime=True, laps=5)["id"]
    t_on = time.perf_counter()
    console.check("dashboard, runs started")
    # Wait without asking the pages (a page busy with the streaming scene answers slowly).
    n0 = [counter.snapshot()[1] for *_, counter in viewers]
    _pump_until(page, lambda: scene.run_id == on_id and (scene.latest or {}).get("t", 0) > 0.5
                and all(counter.snapshot()[1] - k > 10 for (*_, counter), k in zip(viewers, n0)),
                60.0, "the roll ON run's poses in both live views")
    assert api.get(f"/api/runs/{on_id}").json()["status"] == "running", "the real-time run ended before it was watched"

    def view(p, counter, shot=None) -> tuple:
        img = canvas_image(p, shot, box=boxes[p])
        w = time.perf_counter()
        return img[:, : int(0.68 * img.shape[1])], w, _readout_t(p), counter.snapshot()[1]

    # Each page twice, ~1 s apart (a capture itself takes ~1 s here while the scene streams).
    totals = [counter.snapshot()[1] for *_, counter in viewers]
    for n, (_, p, _, counter) in enumerate(viewers, start=1):
        img0, w0, t0, c0 = view(p, counter)
        p.wait_for_timeout(500)
        img1, w1, t1, c1 = view(p, counter, SHOTS / f"e2e_live_{n}.png")
        assert_not_blank(img1, f"live view {n}")
        changed = changed_fraction(img0, img1)  # the 3D canvas left of the GUI panel
        print(f"\nlive view {n}: {changed:.2%} of the 3D canvas changed between captures {w1 - w0:.1f} s apart, "
              f"readout t {t0} -> {t1} s, {c1 - c0} robot-pose updates received (the rate: `rollrace bench live`)")
        assert changed > 2e-4, f"live view {n}: the canvas did not change in {w1 - w0:.1f} s ({changed:.3%} of pixels)"
        assert t1 > t0, f"live view {n}: the readout's t went {t0} -> {t1}"
        assert c1 > c0, f"live view {n}: no robot pose received in {w1 - w0:.1f} s"
    for n, (_, p, _, _) in enumerate(viewers, start=1):
        assert p.get_by_text(f"run #{on_id} · bicycle · roll ON").count(), f"live view {n} does not show run {on_id}"
    # Both browsers kept receiving poses all along (each was idle while the other was captured).
    assert all(counter.snapshot()[1] - n0 > 20 for (*_, counter), n0 in zip(viewers, totals))
    assert api.get(f"/api/runs/{on_id}").json()["status"] == "running", "the run ended while it was watched"
    print(f"live views checked {time.perf_counter() - t_on:.1f} s after the roll ON run was started")
    for n, (ctx, p, c, counter) in enumerate(viewers, start=1):
        assert counter.decode_errors == 0
        c.check(f"live view {n}", page_messages=False)
        ctx.close()

    # --- 5. both runs done: the comparison from the runs table, the reports -----------------
    page.wait_for_function("document.querySelectorAll('#runs-body tr[data-status=completed]').length === 2",
                           timeout=90_000)
    page.check(f"#runs-body tr[data-run-id='{off_id}'] input.pick")
    page.check(f"#runs-body tr[data-run-id='{on_id}'] input.pick")
    page.click("#compare-btn")
    page.wait_for_url(f"**/compare?a={on_id}&b={off_id}")
    page.wait_for_selector("body[data-ready=true]", timeout=30_000)
    cmp = api.get("/api/compare", params={"a": on_id, "b": off_id}).json()
    assert assert_cells_equal(page, "#results-table", cmp) == 3 * len(cmp["metrics"]) + 2
    assert assert_cells_equal(page, "#bins-table", cmp) == 5 * len(cmp["ltr_bins"])
    if cmp["ltr_bins"]:
        assert assert_cells_equal(page, "#bins-best", cmp) == 1
    page.screenshot(path=str(SHOTS / "e2e_compare.png"), full_page=True)
    sizes = {f"compare.{fmt}": download(page, f"#dl-cmp-{fmt}", fmt) for fmt in ("html", "pdf")}
    for side in ("a", "b"):
        for fmt in MAGIC:
            sizes[f"run {side.upper()}.{fmt}"] = download(page, f"#run-downloads a[data-side={side}][data-fmt={fmt}]", fmt)
    assert len(sizes) == 2 + 2 * len(MAGIC) and all(n > 0 for n in sizes.values()), sizes
    console.check("compare page")
    context.close()
    print(f"e2e: the whole path in {time.perf_counter() - t_start:.1f} s")
