"""The track editor's defects of issue 14 (item 2), fixed and held: per-browser unsaved state,
queued clicks, insertion into the nearest segment, the raceline button and colours, the job's
progress, the operator token (checked, masked, its source named), the dashboard back-link and
the panel at 800 px. The whole app on uvicorn (API, relay, editor), real Viser servers, real
Chromium pages; what the page shows is read from its DOM, what the scene holds from the
session's client-scoped handles.
"""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from browser import (HAVE_CHROMIUM, NO_CHROMIUM, PASSIVE_LISTENER, SHOTS, Console, app_server, camera_ready,
                     project, wait_until)
from test_scene import edit_session
from webui.editor_draw import draw_raceline
from webui.secret_field import DOT, SecretField, token_source, unmask
from webui.track_design import insertion_index, speed_range

TOKEN = "defects-operator-token"
OVAL = [(3.0 * math.cos(k * math.pi / 4), 2.0 * math.sin(k * math.pi / 4)) for k in range(8)]
browser_only = pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with app_server(tmp_path_factory.mktemp("defects"), TOKEN) as (url, app):
        yield SimpleNamespace(url=url, app=app, editor=app.state.viser.editor, store=app.state.store)


def ray_to(x, y):
    """A click ray from above onto ground point (x, y), as the browser sends it."""
    return SimpleNamespace(ray_origin=(x + 1.0, y - 2.0, 6.0), ray_direction=(-1.0, 2.0, -6.0))


def open_editor(browser, app, width=1280, height=800):
    """A fresh browser (its own context) on the editor: (context, page, console, session, client)."""
    ctx = browser.new_context(viewport={"width": width, "height": height})
    page = ctx.new_page()
    console = Console(page, ignore=(PASSIVE_LISTENER,))
    before = set(app.editor.server.get_clients())
    page.goto(app.url + "/viser/editor/", wait_until="load", timeout=30_000)
    wait_until(lambda: set(app.editor.server.get_clients()) - before, timeout=90.0, what="the editor's WebSocket",
               step=0.05)
    cid = max(set(app.editor.server.get_clients()) - before)
    client = app.editor.server.get_clients()[cid]
    wait_until(lambda: camera_ready(client) and cid in app.editor.sessions, timeout=90.0,
               what="the browser's camera and session", step=0.05)
    page.get_by_role("button", name="Save to database").wait_for(timeout=30_000)
    page.wait_for_timeout(1500)  # the first software-WebGL frames
    BOXES[page] = page.locator("canvas").first.bounding_box()  # asked once: a busy page answers slowly
    return ctx, page, console, app.editor.sessions[cid], client


BOXES: dict = {}  # page -> its 3D canvas's bounding box
TWO_FRAMES = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r())))"


def click_ground(page, client, x, y):
    box = BOXES[page]
    u, v = project(client.camera, (x, y, 0.0))
    page.mouse.click(box["x"] + u, box["y"] + v)


def input_after(page, label):
    """Viser's inputs have no accessible name: the input after the label's text."""
    return page.get_by_text(label, exact=True).locator("xpath=following::input[1]")


# --- pure parts ---------------------------------------------------------------------------------


def test_a_point_goes_into_the_nearest_segment_of_the_loop():
    square = [(0, 0), (4, 0), (4, 4), (0, 4)]
    assert insertion_index(square, 2.0, -0.3) == 1  # beside the bottom edge: between 0 and 1
    assert insertion_index(square, 4.4, 2.0) == 2  # right edge
    assert insertion_index(square, -0.2, 2.0) == 4  # the closing edge 3 -> 0: at the end
    assert insertion_index(square[:2], 9.0, 9.0) == 2  # fewer than 3 points: appended
    # building a loop in order by clicks puts each point at the end (no reordering)
    pts = []
    for x, y in OVAL:
        pts.insert(insertion_index(pts, x, y), (x, y))
    assert pts == OVAL


def test_the_speed_scale_never_spans_a_few_cm_per_s():
    assert speed_range([2.97, 2.99, 3.00]) == pytest.approx((2.485, 3.485))
    assert speed_range([0.8, 2.9]) == (0.8, 2.9)  # a real range is kept
    lo, hi = speed_range([0.2, 0.3])
    assert lo == 0.0 and hi == pytest.approx(1.0)  # never below 0 m/s


def test_a_nearly_constant_raceline_is_not_painted_over_the_whole_ramp():
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
        flat = {"x": list(3 * np.cos(th)), "y": list(2 * np.sin(th)), "v": list(2.97 + 0.03 * np.sin(th) ** 2),
                "lap_time_s": 5.3}
        _, legend = draw_raceline(server.scene, flat)
        c = server.scene.get_handle_by_name("/editor/raceline").colors.reshape(-1, 3).astype(int)
        spread = np.abs(c.max(axis=0) - c.min(axis=0)).max()
        assert spread < 60, f"3 cm/s of speed spread over {spread} levels of colour"
        assert "2.97-3.00 m/s" in legend and "scale 2.49-3.49" in legend
        wide = {**flat, "v": list(1.0 + 2.0 * np.sin(th) ** 2)}
        draw_raceline(server.scene, wide)
        c = server.scene.get_handle_by_name("/editor/raceline").colors.reshape(-1, 3).astype(int)
        assert np.abs(c.max(axis=0) - c.min(axis=0)).max() > 150  # 1-3 m/s uses the ramp
    finally:
        server.stop()


def test_the_masked_field_keeps_what_was_typed():
    assert unmask("", "abc") == "abc"  # pasted / filled
    assert unmask("abc", DOT * 3 + "d") == "abcd"  # typed at the end
    assert unmask("abcd", DOT * 3) == "abc"  # backspace
    assert unmask("abc", "xyz") == "xyz"  # selected all and typed over
    from server.settings import Settings  # the variable the settings really read

    assert token_source(Settings(operator_token="x")) == "set by the ROLLRACE_OPERATOR_TOKEN environment variable"
    assert "start-up" in token_source(Settings(operator_token=None))
    assert Settings.model_config["env_prefix"] + "operator_token".upper() == "ROLLRACE_OPERATOR_TOKEN"
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        seen = []
        f = SecretField(server.gui, "Operator token", "hint", on_change=seen.append)
        f.set("s3cret")
        assert f.handle.value == DOT * 6 and f.value == "s3cret" and seen == ["s3cret"]
    finally:
        server.stop()


# --- sessions without a browser -----------------------------------------------------------------


def test_clicks_sent_in_a_burst_all_land_in_order(app):
    """20 clicks sent back to back over the WebSocket: none dropped, in the order sent."""
    from viser import _messages

    ring = [(2.5 * math.cos(2 * math.pi * k / 20), 1.8 * math.sin(2 * math.pi * k / 20)) for k in range(20)]
    with edit_session(app.editor) as (s, send):
        for x, y in ring:
            r = ray_to(x, y)
            send(_messages.ScenePointerMessage(event_type="click", ray_origin=r.ray_origin,
                                               ray_direction=r.ray_direction, screen_pos=((0.5, 0.5),), modifier=None))
        wait_until(lambda: len(s.points) == 20, timeout=60.0, what=f"20 points, have {len(s.points)}")
        assert s.wait_idle()
        assert np.allclose(s.points, ring, atol=1e-6)
        assert s.analysis.ok, s.analysis.message
        # append mode: a point near the first segment goes to the end all the same
        s.append = True
        s._on_scene_click(ray_to(2.6, 0.3))
        assert s.points[-1] == pytest.approx([2.6, 0.3])


def test_the_token_refusal_goes_once_the_right_token_is_typed(app):
    """Issue 23: after the right token was typed, "not saved: type the operator token" stayed up
    until the next save. Save pressed and the token typed as the browser sends them (the WebSocket)."""
    from viser import _messages

    with edit_session(app.editor) as (s, send):
        for x, y in OVAL:
            s._on_scene_click(ray_to(x, y))
        p = s.panel

        def press_save():
            send(_messages.GuiUpdateMessage(p.save_btn._impl.uuid, {"value": True}))

        def type_token(text):
            send(_messages.GuiUpdateMessage(p.token.handle._impl.uuid, {"value": text}))

        press_save()
        wait_until(lambda: "not saved: type the operator token" in p.save_md.content, timeout=30.0,
                   what="the refusal without a token", step=0.02)
        type_token("not-the-token")
        wait_until(lambda: "wrong token" in p.token_md.content, timeout=30.0, what="the wrong token", step=0.02)
        assert "not saved: type the operator token" in p.save_md.content  # a wrong token answers nothing
        press_save()
        wait_until(lambda: "the operator token is wrong" in p.save_md.content, timeout=30.0,
                   what="the refusal of the wrong token", step=0.02)
        type_token(TOKEN)  # the browser sends the field's text: all new, no dots kept
        wait_until(lambda: p.token_md.content == "token accepted", timeout=30.0, what="token accepted", step=0.02)
        assert "operator token" not in p.save_md.content and "token accepted, press Save" in p.save_md.content
        assert s.track_id is None  # nothing saved by typing


def test_compute_raceline_waits_for_the_save_and_its_progress_moves(app):
    with edit_session(app.editor) as (s, _send):
        for x, y in OVAL:
            s._on_scene_click(ray_to(x, y))
        assert s.analysis.ok
        assert s.panel.rl_btn.disabled  # not saved yet
        with pytest.raises(Exception, match="save the track first"):
            s.compute_raceline(token=TOKEN)
        row = s.save("progress oval", token=TOKEN)
        assert not s.panel.rl_btn.disabled
        assert s.panel.stored.value == f"progress oval (#{row['id']})"  # the list selects the track just saved
        s.compute_raceline(wait=True, timeout=120.0, token=TOKEN)
        assert s.job["status"] == "done", s.job
        inner = sorted({p for p in s.progress_seen if 0.0 < p < 100.0})
        print(f"\nprogress bar values during the job: {s.progress_seen}")
        # the solver's stages (8 %, 10 %) and several IPOPT iterations, not 0 -> 10 -> 100
        assert len(inner) >= 4, s.progress_seen
        assert s.progress_seen[-1] == 100.0 and s.panel.progress.value == 100.0
        assert "IPOPT iterations" in s.panel.rl_md.content
        s.move_point(2, 0.1, 2.3)
        assert s.panel.rl_btn.disabled  # edited since the save


# --- browsers -----------------------------------------------------------------------------------


@browser_only
@pytest.mark.browser
def test_two_browsers_do_not_see_each_others_unsaved_points(app, browser):
    ctx_a, page_a, con_a, sa, client_a = open_editor(browser, app)
    ctx_b, page_b, con_b, sb, client_b = open_editor(browser, app)
    try:
        for k, (x, y) in enumerate(OVAL[:5]):
            click_ground(page_a, client_a, x, y)
            wait_until(lambda: len(sa.points) == k + 1, timeout=30.0, what=f"A's click {k}", step=0.02)
        page_a.get_by_text(re.compile(r"point 4 of 5: ")).wait_for(timeout=30_000)  # the last added is selected
        click_ground(page_b, client_b, -2.0, -1.0)
        wait_until(lambda: len(sb.points) == 1, timeout=30.0, what="B's click", step=0.02)
        assert len(sa.points) == 5 and len(sb.points) == 1
        # each page shows its own count; neither scene holds the other's points
        page_b.get_by_text(re.compile(r"point 0 of 1: \(-[12]\.\d\d, -[01]\.\d\d\) m")).wait_for(timeout=30_000)
        assert page_b.get_by_text(re.compile(r" of 5: ")).count() == 0
        assert sb.scene.get_handle_by_name("/editor/points/p1") is None
        assert sa.scene.get_handle_by_name("/editor/points/p4") is not None
        # a third, fresh browser starts empty
        ctx_c, page_c, con_c, sc, _ = open_editor(browser, app)
        try:
            assert sc.points == []
            page_c.get_by_text("0 points, none selected").wait_for(timeout=30_000)
            con_c.check("third editor", page_messages=False)
        finally:
            ctx_c.close()
        # quick clicks in one browser: each as soon as the page has drawn a frame (viser's client
        # keeps only the last of the clicks its main thread handles within 20 ms: with software
        # WebGL at 3-6 frames/s, pointer events queued behind one frame arrive together), not
        # waiting for the server, which is still checking and drawing the previous ones
        sb.new()
        box = BOXES[page_b]
        ring = [(2.4 * math.cos(2 * math.pi * k / 6), 1.6 * math.sin(2 * math.pi * k / 6)) for k in range(6)]
        uv = [project(client_b.camera, (x, y, 0.0)) for x, y in ring]
        for u, v in uv:
            page_b.mouse.click(box["x"] + u, box["y"] + v)
            page_b.evaluate(TWO_FRAMES)
        wait_until(lambda: len(sb.points) == 6, timeout=30.0, what=f"6 quick clicks, have {len(sb.points)}", step=0.02)
        assert sb.wait_idle()
        for (x, y), p in zip(ring, sb.points):
            assert math.hypot(p[0] - x, p[1] - y) < 0.1, (ring, sb.points)
        con_a.check("editor A", page_messages=False)
        con_b.check("editor B", page_messages=False)
    finally:
        ctx_a.close()
        ctx_b.close()


@browser_only
@pytest.mark.browser
def test_the_token_is_masked_checked_and_a_wrong_one_does_not_save(app, browser):
    ctx, page, console, s, client = open_editor(browser, app)
    try:
        for k, (x, y) in enumerate(OVAL):
            click_ground(page, client, x, y)
            wait_until(lambda: len(s.points) == k + 1, timeout=30.0, what=f"click {k}", step=0.02)
        name = input_after(page, "Name")
        name.fill("token oval")
        name.press("Enter")
        wait_until(lambda: s.name == "token oval", timeout=30.0, what="the name", step=0.02)
        token = input_after(page, "Operator token")
        token.fill("not-the-token")
        page.get_by_text("wrong token").wait_for(timeout=30_000)
        assert token.input_value() == DOT * len("not-the-token")  # the page holds dots only
        n_tracks = len(app.store.list_tracks())
        page.get_by_role("button", name="Save to database").click()
        page.get_by_text(re.compile(r"not saved: the operator token is wrong \(it is set by the "
                                    r"ROLLRACE_OPERATOR_TOKEN environment variable\)")).wait_for(timeout=30_000)
        assert page.get_by_text(re.compile("saved as")).count() == 0
        assert len(app.store.list_tracks()) == n_tracks
        token.fill(TOKEN)
        page.get_by_text("token accepted", exact=True).wait_for(timeout=30_000)
        page.get_by_text("token accepted, press Save").wait_for(timeout=30_000)  # the refusal is gone (issue 23)
        assert page.get_by_text(re.compile("not saved: the operator token is wrong")).count() == 0
        assert token.input_value() == DOT * len(TOKEN) and TOKEN not in page.content()
        page.get_by_role("button", name="Save to database").click()
        page.get_by_text(re.compile(r"saved as 'token oval' \(#\d+\)")).wait_for(timeout=30_000)
        row = app.store.get_track_by_name("token oval")
        assert row is not None and row["id"] == s.track_id
        # the stored-tracks list shows the track just saved, and Compute raceline is enabled
        assert input_after(page, "Stored tracks").input_value() == f"token oval (#{row['id']})"
        wait_until(page.get_by_role("button", name="Compute raceline").is_enabled, timeout=30.0,
                   what="Compute raceline enabled", step=0.05)
        console.check("editor", page_messages=False)
    finally:
        ctx.close()


@browser_only
@pytest.mark.browser
def test_every_viser_page_links_back_to_the_dashboard(app, browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    try:
        for path in ("/viser/editor/", "/viser/"):
            page.goto(app.url + path, wait_until="load", timeout=30_000)
            link = page.get_by_role("link", name="← dashboard")
            link.wait_for(timeout=30_000)
            assert link.is_visible()
            link.click()
            page.wait_for_url(app.url + "/")
            page.wait_for_selector("#f-track", timeout=30_000)  # the dashboard's run form
    finally:
        ctx.close()


@browser_only
@pytest.mark.browser
def test_at_800_px_the_panel_leaves_the_track_free(app, browser):
    row = app.store.get_track_by_name("L-track")
    ctx, page, console, s, client = open_editor(browser, app, width=800, height=700)
    try:
        wait_until(lambda: s.panel.narrow, timeout=30.0, what="the narrow layout", step=0.05)
        s.load_track(row["id"])
        page.get_by_text(re.compile(r"valid · \d+\.\d+ m, \d+ points")).wait_for(timeout=30_000)
        page.wait_for_timeout(2500)  # the camera move and the small panel
        panel = page.get_by_text("rollrace track editor").locator(
            "xpath=ancestor::*[contains(@class, 'mantine-Paper-root')][1]")
        pbox = panel.bounding_box()
        cbox = BOXES[page]
        assert pbox is not None and pbox["width"] < 0.4 * 800, pbox
        left, right = s.analysis.track.boundaries()
        pts = np.vstack([left, right])[::10]
        covered = 0
        for x, y in pts:
            u, v = project(client.camera, (x, y, 0.0))
            px, py = cbox["x"] + u, cbox["y"] + v
            assert 0 <= px <= 800 and 0 <= py <= 700, f"track point ({x:.2f}, {y:.2f}) off screen at {(px, py)}"
            covered += (pbox["x"] <= px <= pbox["x"] + pbox["width"] and pbox["y"] <= py <= pbox["y"] + pbox["height"])
        page.screenshot(path=str(SHOTS / "track_editor_800px.png"))
        assert covered == 0, f"{covered} of {len(pts)} track points under the panel {pbox}"
        console.check("editor at 800 px", page_messages=False)
    finally:
        ctx.close()
