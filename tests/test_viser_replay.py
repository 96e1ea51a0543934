"""Replay of a finished run in the live view (webui.replay), in Chromium through the app's relay.

A real lockstep run (bicycle, 1 lap) on the whole app; the live view opened as
/viser/?run=ID&t=T: the readout the page shows (data-value: the stored number, the text in
degrees for angles) and the robot pose sent to that browser are the stored sample at T; a
mouse click on the timeline scrubs to another time, checked the same way; Play (at 0.5x,
picked in the speed list) advances t. The stored samples are read from the store, not through the replay's own code.
"""

from __future__ import annotations

import math

import httpx
import numpy as np
import pytest

from browser import (HAVE_CHROMIUM, NO_CHROMIUM, PASSIVE_LISTENER, SHOTS, Console, app_server, assert_not_blank,
                     camera_ready, canvas_image, chromium, wait_until)
from server.reports.robot_view import quat_yaw_roll
from support import finished_runs
from webui.replay import heading_deg

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
TOKEN = "replay-operator-token"
COLS = ("t", "x", "y", "psi", "theta", "theta_star", "v", "ltr", "lap")
ANGLES = ("psi", "theta", "theta_star")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    pytest.importorskip("playwright.sync_api")
    with app_server(tmp_path_factory.mktemp("replay"), TOKEN) as (url, app):
        api = httpx.Client(base_url=url, timeout=60)
        runs = finished_runs(api, plants=("bicycle",), laps=1, headers={"Authorization": f"Bearer {TOKEN}"})
        yield url, app, runs[("bicycle", True)]


def stored(app, run_id) -> dict:
    raw = app.state.store.get_samples(run_id, columns=COLS)
    cols = {k: np.array([np.nan if v is None else v for v in raw[k]], float) for k in COLS}
    order = np.argsort(cols["t"], kind="stable")
    return {k: v[order] for k, v in cols.items()}


def sample_at(data: dict, t: float) -> dict:
    i = int(np.searchsorted(data["t"], t + 1e-9, side="right") - 1)
    return {k: float(v[max(i, 0)]) for k, v in data.items()}


def readout(page) -> dict[str, tuple[float | None, str]]:
    cells = page.eval_on_selector_all(".replay-readout [data-key]",
                                      "els => els.map(e => [e.dataset.key, e.dataset.value, e.textContent])")
    return {k: (float(v) if v else None, text) for k, v, text in cells}


def check_shown(page, replay, data, t_expected) -> float:
    """The page's readout and the pose sent to it are the stored sample at the shown t."""
    shown = readout(page)
    t = shown["t"][0]
    assert t is not None and t == pytest.approx(t_expected, abs=0.021)
    s = sample_at(data, t)
    assert s["t"] == t
    for key in COLS:
        value, text = shown[key]
        assert value == pytest.approx(s[key], abs=1e-9), f"{key}: page {value}, stored {s[key]}"
        if key == "psi":  # the heading in degrees wrapped to (-180, 180] (the stored psi is unwrapped)
            assert text == f"{heading_deg(s[key]):+.2f}" and -180.0 < float(text) <= 180.0, (key, text)
        elif key in ANGLES:  # degrees on the page, radians in the data
            assert text == f"{math.degrees(s[key]):+.2f}", (key, text)
    trunk = replay.client.scene.get_handle_by_name(replay.robot.trunk_name)
    assert trunk.position[:2] == pytest.approx((s["x"], s["y"]), abs=1e-9)
    assert np.allclose(trunk.wxyz, quat_yaw_roll(s["psi"], s["theta"]), atol=1e-6)
    return t


def test_a_finished_run_replays_in_the_live_view(app):
    url, application, run_id = app
    scene = application.state.viser
    data = stored(application, run_id)
    T = float(data["t"][-1])
    t0 = round(0.4 * T, 2)
    SHOTS.mkdir(parents=True, exist_ok=True)
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        console = Console(page, ignore=(PASSIVE_LISTENER,))
        before = set(scene.server.get_clients())
        page.goto(f"{url}/viser/?run={run_id}&t={t0}", wait_until="load", timeout=30_000)
        wait_until(lambda: set(scene.server.get_clients()) - before, timeout=90.0, what="the live view's WebSocket",
                   step=0.05)
        cid = max(set(scene.server.get_clients()) - before)
        client = scene.server.get_clients()[cid]
        wait_until(lambda: camera_ready(client) and cid in scene.replays and scene.replays[cid].samples is not None,
                   timeout=90.0, what="the replay opened from the URL", step=0.05)
        replay = scene.replays[cid]
        assert replay.run["id"] == run_id
        page.wait_for_selector(".replay-readout [data-key=t][data-value]", timeout=30_000)
        page.wait_for_function("(t) => { const c = document.querySelector('.replay-readout [data-key=t]');"
                               " return c && Math.abs(parseFloat(c.dataset.value) - t) < 0.021; }", arg=t0,
                               timeout=30_000)
        check_shown(page, replay, data, t0)
        page.wait_for_timeout(2000)
        canvas = canvas_image(page, SHOTS / "replay.png")
        assert_not_blank(canvas, "the replay's canvas")

        # scrub: a click at 80 % of the timeline
        label = page.get_by_text("t [s]", exact=True)
        track = label.locator("xpath=following::*[contains(@class, 'mantine-Slider-root')][1]")
        box = track.bounding_box()
        page.mouse.click(box["x"] + 0.8 * box["width"], box["y"] + 0.5 * box["height"])
        wait_until(lambda: abs(replay.t - t0) > 0.5, timeout=30.0, what="the scrub to reach the server", step=0.05)
        page.wait_for_function("(t) => { const c = document.querySelector('.replay-readout [data-key=t]');"
                               " return c && Math.abs(parseFloat(c.dataset.value) - t) < 0.021; }",
                               arg=round(replay.t, 2), timeout=30_000)
        t1 = check_shown(page, replay, data, replay.t)
        assert 0.6 * T < t1 < 0.95 * T, (t1, T)

        # back to the start, then Play at half speed (a lap is a few seconds): t advances
        replay.seek(0.05 * T)
        page.get_by_text("Speed", exact=True).locator("xpath=following::input[1]").click()
        page.get_by_role("option", name="0.5x").click()
        wait_until(lambda: replay.speed.value == "0.5x", timeout=30.0, what="speed 0.5x", step=0.05)
        page.get_by_role("button", name="Play", exact=True).click()
        wait_until(lambda: replay.playing, timeout=30.0, what="playing", step=0.05)
        ta = readout(page)["t"][0]
        page.wait_for_timeout(1500)
        tb = readout(page)["t"][0]
        print(f"\nreplay at 0.5x: page readout t {ta:.2f} -> {tb:.2f} s in 1.5 s of wall time (run: {T:.2f} s)")
        assert tb > ta + 0.2 and replay.playing, (ta, tb)
        page.get_by_role("button", name="Pause", exact=True).click()
        wait_until(lambda: not replay.playing, timeout=30.0, what="paused", step=0.05)
        page.wait_for_timeout(300)
        check_shown(page, replay, data, replay.t)
        # the live robot and trail are hidden for this browser only
        assert all(h.visible is False for h in replay.hidden_live)
        page.get_by_role("button", name="Back to live").click()
        wait_until(lambda: replay.samples is None, timeout=30.0, what="back to live", step=0.05)
        assert client.scene.get_handle_by_name("/replay/robot") is None
    console.check("live view replay", page_messages=False)


def test_a_bad_replay_query_is_one_line_in_the_panel(app):
    url, application, _ = app
    scene = application.state.viser
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"{url}/viser/?run=999999", wait_until="load", timeout=30_000)
        page.get_by_text("cannot replay 999999: no run 999999").wait_for(timeout=90_000)
    assert all(r.samples is None for r in scene.replays.values() if r.msg.content.startswith("**cannot"))
