"""webui: the Viser live view, the track editor and the FastAPI relay, on real servers.

Real Viser servers (ephemeral ports), a real Store (SQLite in a temporary directory), the
real RunManager and JobManager; scene state is read back from Viser's server-side handles.
The browser part loads the relayed page in Chromium (Playwright) and needs /usr/bin/chromium.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from browser import (HAVE_CHROMIUM, NO_CHROMIUM, PASSIVE_LISTENER, SHOTS, Console, assert_not_blank, camera_ready,
                     canvas_image, chromium, project, serve, wait_until)
from controller.raceline.files import raceline_to_dict
from controller.track.geometry import track_from_dict
from server.db.store import Store
from server.services import JobManager, RunManager
from server.services.reads import Reads
from server.services.tracks import TrackService
from server.settings import Settings
from server.reports.robot_view import quat_yaw_roll
from server.reports.draw import dashed, track_lines
from webui.run_control import ControlError
from webui.scene import LiveScene
from webui.trail import TRAIL_CHUNK

TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
TOKEN = "test-operator-token"
SCREENSHOT = SHOTS / "live_view.png"
FAKE_RUN = 10**6  # a run id the run manager never hands out: telemetry published by the test
# Every opacity the page sets on a canvas, in order, with its time (window.__canvasOpacities:
# [[ms since the page began, opacity], ...]), watched from before the page's scripts run.
WATCH_CANVAS_OPACITY = """
window.__canvasOpacities = [];
new MutationObserver((records) => {
  for (const r of records) if (r.target.tagName === "CANVAS" && r.target.style.opacity !== "")
    window.__canvasOpacities.push([Math.round(performance.now()), r.target.style.opacity]);
}).observe(document, {attributes: true, attributeFilter: ["style"], subtree: true});
"""


@pytest.fixture(scope="module")
def env(tmp_path_factory, l_raceline):
    tmp = tmp_path_factory.mktemp("scene")
    store = Store(f"sqlite:///{tmp}/t.db")
    track = store.create_track("L-track", TRACK)
    store.save_raceline(track["id"], raceline_to_dict(l_raceline), l_raceline.lap_time_s)
    manager = RunManager(store, Settings(max_concurrent_runs=2, data_dir=str(tmp)))
    jobs = JobManager(store, manager.racelines)
    scene = LiveScene(Reads(store), TrackService(store), manager, jobs, Settings(operator_token=None),
                      operator_token=TOKEN, port=0, render_unwatched=True).start()
    yield SimpleNamespace(store=store, manager=manager, jobs=jobs, scene=scene, track_id=track["id"],
                          raceline=l_raceline)
    scene.stop()
    manager.shutdown()
    jobs.shutdown(wait=True)
    store.close()


def node(scene, name):
    h = scene.server.scene.get_handle_by_name(name)
    assert h is not None, f"no scene node {name}"
    return h


def publish_samples(manager, run_id, samples):
    for s in samples:
        manager.live.publish(run_id, {"type": "sample", "run_id": run_id, "lap": 1, "sample": s})


def fake_sample(t, x, y, psi, theta=0.0, v=1.5, ltr=0.2, loads=None):
    s = {"t": t, "x": x, "y": y, "psi": psi, "theta": theta, "v": v, "a_y": 2.0, "ltr": ltr,
         "theta_star": theta * 1.2, "lean_target": theta, "solve_ms": 3.0}
    if loads is not None:
        s.update({f"load_{w}": float(f) for w, f in zip(("fr", "fl", "rr", "rl"), loads)})
    return s


# --- live view --------------------------------------------------------------------------------


def test_track_and_raceline_are_drawn(env):
    sc = env.scene
    # The module's scene is shared: a run with its own v_max (another test) replaces the track's
    # stored raceline and the drawing. Store and show the default raceline here.
    env.store.save_raceline(env.track_id, raceline_to_dict(env.raceline), env.raceline.lap_time_s)
    assert sc.show_track(env.track_id)
    trk = track_from_dict(TRACK, name="L-track")
    expected = track_lines(trk)
    for side in ("left", "right", "center"):
        h = node(sc, f"/track/{side}")
        assert h.points.shape == (dashed(expected[side]) if side == "center" else expected[side]).shape
        assert len(h.points) > 100 // (2 if side == "center" else 1)  # the 17.5 m track at 5 cm (centre: dashed)
    rl = node(sc, "/track/raceline")
    assert rl.points.shape == (len(env.raceline.x), 2, 3)
    colors = {tuple(c) for c in rl.colors.reshape(-1, 3)}
    assert len(colors) > 20  # colored by speed, not one color
    # the slowest and the fastest points get the two ends of the color ramp
    v = np.asarray(env.raceline.v)
    assert not np.array_equal(rl.colors[int(np.argmin(v)), 0], rl.colors[int(np.argmax(v)), 0])
    assert f"{v.max():.2f}" in sc.panel.speed_legend.content
    assert sc.panel.track_dd.value == f"L-track (#{env.track_id})"


def test_a_stored_raceline_of_other_geometry_is_not_drawn(env):
    sc = env.scene
    far = raceline_to_dict(env.raceline)
    far["x"] = [x + 50.0 for x in far["x"]]  # 50 m off: another track's line
    env.store.save_raceline(env.track_id, far, env.raceline.lap_time_s)
    try:
        assert sc.show_track(env.track_id)
        assert sc.server.scene.get_handle_by_name("/track/raceline") is None
        assert sc.server.scene.get_handle_by_name("/track/center") is not None  # the track itself is
    finally:
        env.store.save_raceline(env.track_id, raceline_to_dict(env.raceline), env.raceline.lap_time_s)
    assert sc.show_track(env.track_id)
    assert node(sc, "/track/raceline").points.shape == (len(env.raceline.x), 2, 3)


def test_robot_follows_a_sample_and_the_trail_grows(env):
    """The robot moves to a published sample (how fast: `rollrace bench scene`)."""
    sc = env.scene
    trunk = node(sc, sc.robot.trunk_name)
    x, y, psi, theta = 1.25, 0.4, 0.7, -0.08
    publish_samples(env.manager, FAKE_RUN, [fake_sample(0.0, x, y, psi, theta, loads=(20, 60, 30, 70))])
    # The render thread sets the trunk's position and then its orientation: wait for both.
    wait_until(lambda: abs(trunk.position[0] - x) < 1e-6 and abs(trunk.position[1] - y) < 1e-6
               and np.allclose(trunk.wxyz, quat_yaw_roll(psi, theta), atol=1e-6),
               timeout=30.0, what="the robot at the published sample, turned to its yaw and roll")
    assert sc.model.run_id == FAKE_RUN
    # trunk orientation: yaw psi, roll theta; trunk height puts the tires on the floor
    assert np.allclose(trunk.wxyz, quat_yaw_roll(psi, theta), atol=1e-6)
    assert 0.3 < trunk.position[2] < 0.6
    assert np.allclose(sc.robot.wheel_contacts[:, 2], 0.0)
    # per-wheel load arrows: four, the longest on the most loaded wheel (RL)
    # (The arrows node may already exist, hidden, from an earlier run of this module's scene:
    # wait for these arrows, at this robot, not merely for the node.)
    wait_until(lambda: (h := sc.server.scene.get_handle_by_name("/loads")) is not None and h.visible
               and np.hypot(*(h.points[:, 0, :2].mean(axis=0) - (x, y))) < 0.5, timeout=30.0, what="arrows")
    arrows = node(sc, "/loads")
    assert arrows.visible and arrows.points.shape == (4, 2, 3)
    lengths = arrows.points[:, 1, 2] - arrows.points[:, 0, 2]
    assert int(np.argmax(lengths)) == 3 and int(np.argmin(lengths)) == 0
    # drive 12 m along x with rising |LTR|: the trail grows, in chunks, colored by |LTR|
    n = 2 * TRAIL_CHUNK
    xs = x + 0.03 * np.arange(n)  # a trail point per sample (every 3 cm)
    publish_samples(env.manager, FAKE_RUN, [fake_sample(0.02 * (k + 1), xs[k], y, 0.0, ltr=k / n)
                                            for k in range(n)])
    wait_until(lambda: abs(trunk.position[0] - xs[-1]) < 1e-6, timeout=30.0, what="the robot at the last sample")
    wait_until(lambda: sc.trail_segments >= n - 5, timeout=30.0, what="the trail")
    chunks = sc.trail.chunks
    assert len(chunks) >= 1 and all(len(c.points) == TRAIL_CHUNK for c in chunks)
    first, last = chunks[0].colors[1, 0], chunks[-1].colors[-1, 1]
    assert first[1] > first[0] and last[0] > last[1]  # green at |LTR| ~ 0, red near 1
    assert sc.model.wheel_angle != 0.0  # the wheels spun by v / r
    # plots at 10 Hz
    wait_until(lambda: len(sc.panel.plots["ltr"].data[0]) > 50, timeout=30.0, what="the LTR plot")
    t_plot, ltr_plot = sc.panel.plots["ltr"].data
    assert t_plot[-1] == pytest.approx(0.02 * n) and ltr_plot[-1] == pytest.approx((n - 1) / n)
    assert "θ*" in sc.panel.readout.content
    env.manager.live.publish_final(FAKE_RUN, "completed")
    wait_until(lambda: sc.model.run_final is not None, timeout=30.0, what="the final message")
    wait_until(lambda: "completed" in sc.panel.status.content, timeout=30.0, what="the status shown")
    assert "completed" in sc.model.status_md()


@pytest.mark.realtime
def test_control_needs_the_token_and_a_live_run_is_followed(env):
    """A live run moves the robot and grows the trail (the pose rate: `rollrace bench scene`)."""
    sc = env.scene
    store = env.store
    n_runs = len(store.list_runs())
    with pytest.raises(ControlError):
        sc.start_run("wrong", "bicycle", True, 1)
    assert sc.estop("") == []  # open without a token (nothing live to stop); start and stop are not
    assert len(store.list_runs()) == n_runs  # nothing started
    assert not sc.check_token(None) and sc.check_token(TOKEN)

    run = sc.start_run(TOKEN, "bicycle", True, 2, v_max=2.5, realtime=True)
    assert store.get_run(run["id"])["v_max"] == pytest.approx(2.5)
    assert sc.model.run_id == run["id"]
    m = sc.model
    wait_until(lambda: m.stats["samples"] > 0 and m.latest is not None and m.latest.get("t", 0) > 0.3,
               timeout=60.0, what="the run's telemetry")
    u0, s0, trail0 = sc.robot.updates, m.stats["samples"], sc.trail_segments
    # The run keeps streaming: poses, samples and trail points keep coming (the time-out only bounds a hang).
    wait_until(lambda: sc.robot.updates - u0 >= 10 and m.stats["samples"] - s0 >= 50
               and sc.trail_segments > trail0 + 20, timeout=60.0, what="ten more poses, 50 samples, 20 trail points")
    assert store.get_run(run["id"])["status"] == "running"
    # The robot stands at the latest pose once the view catches up (pose updates are throttled).
    trunk = node(sc, sc.robot.trunk_name)
    wait_until(lambda: math.hypot(trunk.position[0] - m.latest["x"], trunk.position[1] - m.latest["y"]) < 0.15,
               timeout=30.0, what="the robot near the latest sample")
    assert not m.loads_reported  # the bicycle reports no wheel loads
    assert sc.arrows.handle is None or not sc.arrows.handle.visible
    assert "not reported" in m.notes_md() and "not reported" in sc.panel.notes.content
    stopped = sc.stop_run(TOKEN)
    assert stopped["status"] == "stopped"
    wait_until(lambda: m.run_final is not None, timeout=30.0, what="the final message")
    wait_until(lambda: "stopped" in sc.panel.status.content, timeout=30.0, what="the status shown")
    assert "stopped" in m.status_md()


def test_a_replaying_browser_sees_its_run_and_its_camera_follows(env):
    """Issue 23, on a real Viser server and a Viser peer (no browser): the "Track and run" box of
    a browser replaying run A names run A (the shared status names the live run); the replay's
    heading reads wrapped; the browser's camera follows the replayed robot, not the live one,
    until it goes back to live; top-down frames the track; the scene has no environment map."""
    from controller.telemetry import SAMPLE_COLUMNS
    from viser import _messages

    from webui.camera import follow_view, top_down_view

    sc, store = env.scene, env.store
    run = store.create_run(env.track_id, "bicycle", True, 1, 2.0, 0, {}, "test")
    n = 200
    t = 0.02 * np.arange(n)
    ang = np.linspace(0.0, 4.0 * np.pi + 0.3, n)  # two turns and a bit: psi unwrapped past 720 degrees
    cols = {c: [0.0] * n for c in SAMPLE_COLUMNS}
    cols.update(t=t.tolist(), x=(3.0 * np.cos(ang)).tolist(), y=(2.0 * np.sin(ang)).tolist(),
                psi=(ang + np.pi / 2).tolist(), theta=[-0.05] * n, v=[1.5] * n, ltr=[0.3] * n)
    store.add_samples(run["id"], 0, cols)
    store.set_run_status(run["id"], "running")
    store.set_run_status(run["id"], "completed")
    before = set(sc.cameras)
    with viser_peer(sc.port):
        wait_until(lambda: set(sc.cameras) - before and max(set(sc.cameras) - before) in sc.replays,
                   timeout=20.0, what="the peer's camera mode and replay panel")
        cid = max(set(sc.cameras) - before)
        camera, replay = sc.cameras[cid], sc.replays[cid]
        client = sc.server.get_clients()[cid]
        assert camera.mode == "follow"
        replay.open(run["id"], t=t[-1])
        # the box names the replayed run, at its top, for this browser only
        assert replay.banner is not None and replay.banner.content.startswith(f"**replaying run #{run['id']}**")
        assert replay.banner.order < sc.panel.track_dd.order
        assert replay.banner._impl.parent_container_id == sc.panel.track_folder._impl.uuid
        assert f"replaying run #{run['id']}" not in sc.panel.status.content
        psi = ang[-1] + np.pi / 2
        wrapped = (math.degrees(psi) + 180.0) % 360.0 - 180.0
        assert math.degrees(psi) > 720 and f"<b>{wrapped:+.2f}</b>" in replay.readout.content
        # the camera behind the replayed robot; a live pose meanwhile does not move it
        _, look = follow_view(float(cols["x"][-1]), float(cols["y"][-1]), psi)
        assert np.allclose(client.camera.look_at, look, atol=1e-6)
        sc._follow(10.0, 10.0, 0.0)
        assert np.allclose(client.camera.look_at, look, atol=1e-6)
        replay.close()
        assert replay.banner is None
        sc._follow(10.0, 10.0, 0.0)  # back to live: the live robot
        assert np.allclose(client.camera.look_at, follow_view(10.0, 10.0, 0.0)[1], atol=1e-6)
        camera.dropdown.value = "top-down"
        camera.frame_track()
        assert np.allclose(client.camera.look_at, top_down_view(sc.track, client.camera.fov,
                                                                client.camera.image_width / client.camera.image_height)[1])
        camera.dropdown.value = "free"
        sc._follow(11.0, 10.0, 0.0)  # free: the mouse's
        assert not np.allclose(client.camera.look_at, follow_view(11.0, 10.0, 0.0)[1], atol=1e-3)
    # the scene's environment map is none (viser's default one kept the canvas at 5 % opacity for
    # seconds, server.reports.lighting): the message every new browser gets
    buffered = sc.server._websock_server.get_message_buffer().message_from_id.values()
    env_maps = [m for m in buffered if isinstance(m, _messages.EnvironmentMapMessage)]
    assert env_maps and all(m.hdri_data is None for m in env_maps)


# --- editor -----------------------------------------------------------------------------------


@contextmanager
def viser_peer(port: int, width: int = 1280, height: int = 800):
    """A Viser client without a browser, straight to the server's port: it reports a camera
    (viser counts a client as connected after its first camera message) and drains what the
    server sends. Yields send(message): one viser message to the server, in order."""
    import msgspec
    import viser
    from viser import _messages
    from websockets.asyncio.client import connect

    loop = asyncio.new_event_loop()
    ready, stop, box = threading.Event(), asyncio.Event(), {}

    async def main():
        async with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                           max_size=None) as ws:
            box["ws"] = ws
            await send(_messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -9.0, 11.0), fov=1.0, near=0.01, far=100.0,
                image_height=height, image_width=width, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0)))
            ready.set()
            while not stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    pass

    async def send(message):
        await box["ws"].send(msgspec.msgpack.encode(message.as_serializable_dict()))

    thread = threading.Thread(target=lambda: loop.run_until_complete(main()), daemon=True)
    thread.start()
    assert ready.wait(20.0), "the viser peer did not connect"
    try:
        yield lambda message: asyncio.run_coroutine_threadsafe(send(message), loop).result(10.0)
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(10.0)


@contextmanager
def edit_session(editor, **peer):
    """An editor session of a viser peer: (session, send)."""
    before = set(editor.sessions)
    with viser_peer(editor.port, **peer) as send:
        wait_until(lambda: set(editor.sessions) - before, timeout=20.0, what="the editor session")
        yield editor.sessions[max(set(editor.sessions) - before)], send


def enode(session, name):
    h = session.scene.get_handle_by_name(name)
    assert h is not None, f"no scene node {name} in the session's scene"
    return h


def click(editor, x, y, delete=False):
    """A click on the ground, as the browser sends it: a ray from above."""
    editor._on_scene_click(SimpleNamespace(ray_origin=(x + 1.0, y - 2.0, 6.0), ray_direction=(-1.0, 2.0, -6.0)),
                           delete=delete)


def drag(editor, k, x, y):
    """A drag of point k to (x, y) as Viser reports it (no camera: the grab point's offset)."""
    nd = editor._point_nodes[k]
    px, py = editor.points[k]
    for phase, (ex, ey) in (("start", (px, py)), ("update", ((px + x) / 2, (py + y) / 2)), ("end", (x, y))):
        cur = editor.points[k]
        editor._on_drag(nd, SimpleNamespace(phase=phase, client=None, start_position=(cur[0], cur[1], 0.05),
                                            end_position=(ex, ey, 0.05)))


@pytest.fixture
def session(env):
    editor = env.scene.editor
    assert editor is not None and editor.port and editor.port != env.scene.port
    with edit_session(editor) as (ed, _send):
        yield ed


def test_editor_points_validity_save_and_raceline(env, session):
    ed = session
    ed.new()
    octagon = [(3.0 * math.cos(k * math.pi / 4), 2.0 * math.sin(k * math.pi / 4)) for k in range(8)]
    for x, y in octagon:
        click(ed, x, y)
    assert len(ed.points) == 8
    assert np.allclose(ed.points, octagon, atol=1e-9)  # the ray met the ground at the clicked point
    for k in range(8):
        assert enode(ed, f"/editor/points/p{k}").position[2] == 0.0
    ed.set_width(1.0)
    assert ed.analysis.ok, ed.analysis.message
    assert ed.panel.valid_md.content.startswith("**valid**")
    left = enode(ed, "/editor/left")
    assert len(left.points) > 100
    assert ed.scene.get_handle_by_name("/editor/problems") is None

    # drag point 0 across the track: the centerline crosses itself, shown in red
    drag(ed, 0, -4.5, 0.3)
    assert ed.points[0] == pytest.approx([-4.5, 0.3])
    assert enode(ed, "/editor/points/p0").position == pytest.approx((-4.5, 0.3, 0.0))
    assert not ed.analysis.ok
    assert "crosses itself" in ed.analysis.message
    assert ed.panel.valid_md.content.startswith("**not valid:**")
    marks = enode(ed, "/editor/problems")
    assert len(marks.points) >= 2
    with pytest.raises(Exception, match="not saved: .*crosses itself"):
        ed.save("octagon", token=TOKEN)
    drag(ed, 0, 3.0, 0.0)
    assert ed.analysis.ok, ed.analysis.message

    # too narrow: the message, and the boundaries drawn red
    ed.set_width(0.3)
    assert not ed.analysis.ok and "too narrow" in ed.analysis.message
    red = np.all(enode(ed, "/editor/left").colors == np.array([230, 30, 40], np.uint8), axis=-1)
    assert red.all()
    ed.set_width(1.0)
    assert ed.analysis.ok

    # a folding boundary: a sharp corner at width 2.4 m
    ed.set_width(2.4)
    assert not ed.analysis.ok and "folds" in ed.analysis.message
    bad = np.all(enode(ed, "/editor/left").colors == np.array([230, 30, 40], np.uint8), axis=-1) | \
        np.all(enode(ed, "/editor/right").colors == np.array([230, 30, 40], np.uint8), axis=-1)
    assert 0 < bad.sum() < bad.size  # only the folded stretches
    ed.set_width(1.0)

    # shift+click deletes a point, a click adds it back (into the nearest segment: same order)
    click(ed, *octagon[7], delete=True)
    assert len(ed.points) == 7
    click(ed, *octagon[7])
    assert len(ed.points) == 8 and ed.analysis.ok

    # save -> the store (a write: the operator token); the live view's dropdown learns it
    for wrong in (None, "", "wrong", "t\u00f6ken"):
        with pytest.raises(Exception, match="operator token"):
            ed.save("octagon", token=wrong)
    assert env.store.get_track_by_name("octagon") is None
    row = ed.save("octagon", token=TOKEN)
    stored = env.store.get_track_by_name("octagon")
    assert stored is not None and stored["id"] == row["id"]
    assert stored["data"]["width_m"] == 1.0 and len(stored["data"]["points"]) == 8
    assert any("octagon" in o for o in env.scene.panel.track_dd.options)
    assert not ed.dirty

    # raceline job with a progress bar, drawn colored by speed
    with pytest.raises(Exception, match="operator token"):
        ed.compute_raceline(token="wrong")
    job_id = ed.compute_raceline(wait=True, timeout=60.0, token=TOKEN)
    assert ed.job["status"] == "done", ed.job
    assert ed.panel.progress.value == 100.0
    rl = enode(ed, "/editor/raceline")
    assert len(rl.points) == len(env.store.get_raceline(row["id"])["data"]["x"])
    assert len({tuple(c) for c in rl.colors.reshape(-1, 3)}) > 5
    assert env.jobs.get(job_id)["progress"] == 1.0

    # export / import round trip; moving a point marks the raceline outdated
    text = ed.export_json()
    assert json.loads(text) == {"name": "octagon", **stored["data"]}
    drag(ed, 2, 0.2, 2.5)
    assert ed.dirty and ed.scene.get_handle_by_name("/editor/raceline") is None
    msg = ed.import_json(text)
    assert "8 points" in msg and ed.track_id is None and ed.points == stored["data"]["points"]
    with pytest.raises(Exception, match="not JSON"):
        ed.import_json("{nope")
    # a segments track (the L-track) is edited as control points, and stays valid
    ed.load_track(env.track_id)
    assert len(ed.points) >= 30 and ed.width_m == pytest.approx(1.1)
    assert ed.analysis.ok, ed.analysis.message


def test_editor_saves_an_edit_of_a_track_with_runs_as_a_new_version(env, session):
    ed = session
    ed.new()
    for k in range(8):
        click(ed, 3.2 * math.cos(k * math.pi / 4), 2.2 * math.sin(k * math.pi / 4))
    first = ed.save("octagon with runs", token=TOKEN)
    run = env.store.create_run(first["id"], "bicycle", True, 1, None, 0, {}, "test")  # the track now has a run
    try:
        ed.set_width(1.2)
        row = ed.save(token=TOKEN)
        assert row["id"] != first["id"] and row["parent_id"] == first["id"] and row["name"] == "octagon with runs (v2)"
        assert "new version" in ed.panel.save_md.content and ed.track_id == row["id"]
        assert env.store.get_track(first["id"]) == first  # the run's track is as it ran
        # a stored raceline of other geometry is not drawn as this track's
        env.store.save_raceline(row["id"], env.store.get_raceline(env.track_id)["data"], 1.0)
        ed.load_track(row["id"])
        assert ed.scene.get_handle_by_name("/editor/raceline") is None
        assert "does not fit" in ed.panel.rl_md.content
    finally:
        env.store.set_run_status(run["id"], "aborted", error="test run, never driven")


# --- relay and browser ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def http(env):
    from fastapi import FastAPI

    from webui.proxy import router

    app = FastAPI()
    app.include_router(router)
    app.state.viser = env.scene
    with serve(app) as hostport:
        yield hostport


def test_relay_serves_the_page_and_the_websocket(env, http):
    import asyncio

    import httpx
    from websockets.asyncio.client import connect

    r = httpx.get(f"http://{http}/viser/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    assert "<html" in r.text.lower() and len(r.content) > 100_000
    assert httpx.get(f"http://{http}/viser/editor/").status_code == 200
    assert httpx.get(f"http://{http}/viser/no-such-file.js").status_code == 404
    assert httpx.get(f"http://{http}/viser", follow_redirects=False).status_code == 307

    import viser

    async def handshake(path):
        async with connect(f"ws://{http}{path}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
            first = await asyncio.wait_for(ws.recv(), 5.0)
            return ws.subprotocol, first

    proto, first = asyncio.run(handshake("/viser"))
    assert proto == f"viser-v{viser.__version__}"
    assert isinstance(first, bytes) and len(first) > 0  # viser's first scene message, relayed
    proto, _ = asyncio.run(handshake("/viser/editor"))
    assert proto == f"viser-v{viser.__version__}"


@pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)
@pytest.mark.browser
def test_browser_renders_the_relayed_live_view(env, http):
    pytest.importorskip("playwright.sync_api")
    sc = env.scene
    # a lap's worth of telemetry along the stored raceline, |LTR| rising and falling
    rl = env.raceline
    k = np.arange(0, int(0.8 * len(rl.x)))
    ltr = 0.9 * np.sin(np.pi * k / len(k)) ** 2
    samples = [fake_sample(float(rl.t[i]), float(rl.x[i]), float(rl.y[i]), float(rl.psi[i]), -0.12 * ltr[j],
                           float(rl.v[i]), float(ltr[j]), loads=(30, 70, 25, 65))
               for j, i in enumerate(k)]
    publish_samples(env.manager, FAKE_RUN + 1, samples)
    wait_until(lambda: sc.model.run_id == FAKE_RUN + 1 and sc.model.latest is not None
               and sc.model.latest.get("t") == samples[-1]["t"], timeout=30.0, what="the telemetry")
    n_clients = len(sc.server.get_clients())
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        console = Console(page)
        page.add_init_script(WATCH_CANVAS_OPACITY)
        page.goto(f"http://{http}/viser/", wait_until="load", timeout=30_000)
        wait_until(lambda: len(sc.server.get_clients()) > n_clients, timeout=20.0,
                   what="the browser's WebSocket through the relay", step=0.05)
        page.wait_for_selector("canvas", timeout=20_000)
        page.wait_for_timeout(4000)
        # Issue 23: the scene faded in for 8-15 s. The client dims the canvas (0.05) while an
        # environment map loads (on software WebGL: to about 10 s after the page began, then a
        # fade); ours has none, so the canvas is at full opacity once the server's state arrives.
        # (The client mounts its default map before that state, so on a loaded machine it may
        # still begin a fade: only the end is asserted.)
        seen = page.evaluate("window.__canvasOpacities")  # [[ms since the page began, opacity], ...]
        print(f"\nlive view canvas opacity [ms, value]: {seen}")
        assert seen and float(seen[-1][1]) == 1.0, f"the canvas is still dimmed: {seen}"
        canvas = canvas_image(page, SCREENSHOT)
        # this browser's run control: locked until the operator token is typed
        cid = next(c for c in sc.server.get_clients() if c in sc.control.controls)
        controls = sc.control.controls[cid]
        assert controls["start"].disabled and not controls["estop"].disabled  # the e-stop needs no token
        token_box = page.get_by_role("textbox").first
        token_box.fill("not-the-token")
        token_box.press("Enter")
        page.wait_for_timeout(500)
        assert controls["start"].disabled
        token_box.fill(TOKEN)
        token_box.press("Enter")
        wait_until(lambda: not controls["start"].disabled, timeout=30.0, what="Start unlocked", step=0.05)
        n_runs = len(env.store.list_runs())
        page.get_by_role("button", name="Start").click()
        wait_until(lambda: len(env.store.list_runs()) == n_runs + 1, timeout=30.0, what="a run started",
                   step=0.05)
        page.get_by_role("button", name="E-stop").click()
        wait_until(lambda: "e-stop" in controls["msg"].content, timeout=30.0, what="the e-stop", step=0.05)
        newest = env.store.list_runs()[0]
        assert newest["notes"] == "started from the live view" and newest["plant"] == "bicycle"
        wait_until(lambda: env.store.get_run(newest["id"])["status"] == "stopped", timeout=30.0,
                   what="the e-stopped run", step=0.05)
    assert_not_blank(canvas)
    console.check("live view", page_messages=False)
    env.manager.live.publish_final(FAKE_RUN + 1, "completed")


@pytest.fixture(scope="module")
def stored_octagon(env):
    """An octagon track (8 points, 1 m wide) and its raceline in the store, made here (not by
    the editor test: each test sets up what it needs)."""
    octagon = [[round(3.0 * math.cos(k * math.pi / 4), 4), round(2.0 * math.sin(k * math.pi / 4), 4)]
               for k in range(8)]
    row = env.store.create_track("octagon (mouse)", {"width_m": 1.0, "points": octagon})
    job = env.jobs.wait(env.jobs.submit_raceline(row["id"]), timeout=120)
    assert job["status"] == "done", job
    return row


@pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)
@pytest.mark.browser
def test_browser_edits_a_track_by_mouse(env, http, stored_octagon):
    pytest.importorskip("playwright.sync_api")
    editor = env.scene.editor
    before = set(editor.server.get_clients())
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        # Chromium's notice for the Viser client's own pointer handling during the drag
        console = Console(page, ignore=(PASSIVE_LISTENER,))
        page.goto(f"http://{http}/viser/editor/", wait_until="load", timeout=30_000)
        wait_until(lambda: set(editor.server.get_clients()) - before, timeout=20.0,
                   what="the editor's WebSocket through the relay", step=0.05)
        client = editor.server.get_clients()[next(iter(set(editor.server.get_clients()) - before))]
        wait_until(lambda: camera_ready(client) and client.client_id in editor.sessions, timeout=20.0,
                   what="the browser's camera and session", step=0.05)
        ed = editor.sessions[client.client_id]
        ed.load_track(stored_octagon["id"])
        assert ed.scene.get_handle_by_name("/editor/raceline") is not None  # the stored raceline
        page.get_by_text("stored raceline").wait_for(timeout=20_000)
        page.wait_for_timeout(3000)
        page.screenshot(path=str(SCREENSHOT.with_name("track_editor.png")))
        box = page.locator("canvas").first.bounding_box()
        ox, oy = box["x"], box["y"]
        # drag point 4 on the ground from (-3, 0) to (-3.6, 0.6)
        k = 4
        (u0, v0), (u1, v1) = project(client.camera, (*ed.points[k], 0.0)), project(client.camera, (-3.6, 0.6, 0.0))
        page.mouse.move(ox + u0, oy + v0)
        page.mouse.down()
        for i in range(1, 16):
            page.mouse.move(ox + u0 + (u1 - u0) * i / 15, oy + v0 + (v1 - v0) * i / 15)
            page.wait_for_timeout(40)
        page.mouse.up()
        wait_until(lambda: math.hypot(ed.points[k][0] + 3.6, ed.points[k][1] - 0.6) < 0.1, timeout=30.0,
                   what=f"point {k} dragged to (-3.6, 0.6), at {ed.points[k]}", step=0.05)
        assert ed.scene.get_handle_by_name("/editor/raceline") is None  # outdated by the edit
        # a click on the ground near the segment from point 6 (0, -2) to point 7 goes into it
        n = len(ed.points)
        u, v = project(client.camera, (1.0, -1.9, 0.0))
        page.mouse.click(ox + u, oy + v)
        wait_until(lambda: len(ed.points) == n + 1, timeout=30.0, what="a point added by a click", step=0.05)
        assert math.hypot(ed.points[7][0] - 1.0, ed.points[7][1] + 1.9) < 0.1, ed.points
    console.check("track editor", page_messages=False)


def test_robot_view_draws_legs_and_tires_from_the_model():
    """Every geom of our Go2-W becomes a scene node (boxes, spheres, and the cylinders and
    capsules of legs, hip motors and tires)."""
    import mujoco
    import viser

    from server.reports.robot_view import RobotView

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        robot = RobotView(server.scene)
        m = robot.model
        cyl = {int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
        names = [f"{robot.paths[int(m.geom_bodyid[g])]}/{m.geom(g).name or f'geom{g}'}"
                 for g in range(m.ngeom) if int(m.geom_bodyid[g]) != 0 and int(m.geom_type[g]) in cyl]
        assert len(names) >= 12  # 4 legs x (thigh, calf) + 4 tires at least
        assert all(server.scene.get_handle_by_name(n) is not None for n in names)
    finally:
        server.stop()
