"""The track designer (/tracks/design) in a real browser (Playwright + Debian's Chromium).

From the dashboard's link: 8 quick clicks on a slowed page (CPU throttled, the main thread busy
for 0.8 s as they come) make 8 control points, in order; undo and redo by the keys. Then the
stored L-track opened as its 9 exact segments (not spline points), two straights lengthened in
the table (the live check says 'not closed' between them), saved as a new track through the
API with the dashboard's stored token, and read back from /api/tracks. Any console error fails.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import httpx
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, app_server

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "designer-token"
L_TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
ROWS = "#items tbody tr"


@pytest.fixture(scope="module")
def base_url(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("designer"), TOKEN) as (url, _app):
        yield url


def _values(page, field):
    return page.eval_on_selector_all(f"{ROWS} input[data-field={field}]", "els => els.map(e => Number(e.value))")


def test_designer_keeps_every_click_and_edits_the_l_track_exactly(base_url, browser):
    page = browser.new_context(viewport={"width": 1360, "height": 1000}).new_page()
    console = Console(page)
    page.add_init_script(f"localStorage.setItem('rollrace.operatorToken', {json.dumps(TOKEN)})")
    page.goto(base_url + "/")
    page.click("a[href='/tracks/design']")
    page.wait_for_url("**/tracks/design")
    page.wait_for_selector("body[data-ready=true]")
    assert page.locator(ROWS).count() == 0

    # 8 quick clicks round a circle on a slow page: every one lands, in order.
    cdp = page.context.new_cdp_session(page)
    cdp.send("Emulation.setCPUThrottlingRate", {"rate": 4})
    box = page.locator("#design-svg").bounding_box()
    cx, cy, r = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, 0.35 * box["height"]
    page.evaluate("() => setTimeout(() => { const t = performance.now(); while (performance.now() - t < 800) {} }, 0)")
    for k in range(8):
        a = 2 * math.pi * k / 8
        page.mouse.click(cx + r * math.cos(a), cy - r * math.sin(a))
    page.wait_for_function("n => document.querySelectorAll('#items tbody tr').length >= n"
                           " && document.getElementById('design-svg').dataset.pending === '0'", arg=8)
    cdp.send("Emulation.setCPUThrottlingRate", {"rate": 1})
    assert page.locator(ROWS).count() == 8
    xs, ys = _values(page, "x"), _values(page, "y")
    mx, my = sum(xs) / 8, sum(ys) / 8
    angles = [math.atan2(y - my, x - mx) for x, y in zip(xs, ys)]
    turns = [(angles[(k + 1) % 8] - angles[k]) % (2 * math.pi) for k in range(8)]
    assert all(abs(t - math.pi / 4) < 0.1 for t in turns), f"not in click order: {list(zip(xs, ys))}"
    page.wait_for_selector("#validity[data-state=ok]")

    page.keyboard.press("Control+z")
    page.wait_for_function("() => document.querySelectorAll('#items tbody tr').length === 7")
    page.keyboard.press("Control+Shift+z")
    page.wait_for_function("() => document.querySelectorAll('#items tbody tr').length === 8")
    assert (_values(page, "x"), _values(page, "y")) == (xs, ys)

    # The L-track: its 9 exact segments; two opposite straights lengthened in the table.
    tracks = httpx.get(base_url + "/api/tracks").json()
    lid = next(t["id"] for t in tracks if t["name"] == "L-track")
    page.goto(f"{base_url}/tracks/design?id={lid}")
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector("#validity[data-state=ok]")
    assert page.locator(ROWS).count() == 9
    assert list(zip(_values(page, "length"), _values(page, "radius"))) == [tuple(s) for s in L_TRACK["segments"]]
    page.fill(f"{ROWS}[data-index='4'] input[data-field=length]", "0.65")
    page.press(f"{ROWS}[data-index='4'] input[data-field=length]", "Enter")
    page.wait_for_selector("#validity[data-state=bad]")
    assert "not closed" in page.locator("#validity").inner_text()
    page.fill(f"{ROWS}[data-index='6'] input[data-field=length]", "2.75454")
    page.press(f"{ROWS}[data-index='6'] input[data-field=length]", "Enter")
    page.wait_for_selector("#validity[data-state=ok]")
    page.fill("#track-name", "L-track long")
    page.press("#track-name", "Tab")
    page.click("#save-new")
    page.wait_for_selector("#save-msg.ok")
    page.keyboard.press("f")  # fit the longer track in view
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "track_designer.png"), full_page=False)

    saved = {t["name"]: t for t in httpx.get(base_url + "/api/tracks").json()}
    new = saved["L-track long"]
    expected = [list(s) for s in L_TRACK["segments"]]
    expected[4][0], expected[6][0] = 0.65, 2.75454
    assert new["data"]["segments"] == expected and new["data"]["width_m"] == L_TRACK["width_m"]
    assert saved["L-track"]["data"]["segments"] == L_TRACK["segments"]  # the original is untouched
    assert page.url.endswith(f"/tracks/design?id={new['id']}")
    console.check("the track designer")
