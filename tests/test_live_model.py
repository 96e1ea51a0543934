"""webui.live_model without Viser or a browser: hub messages folded into the followed run's state,
which run is followed, and the trail's points. A real Store (SQLite in a temporary directory)
behind the read service; the model's clock is a plain counter the test advances."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from server.db.store import Store
from server.services.reads import Reads
from webui.live_model import SAMPLE_COLUMNS, SILENT_S, LiveModel
from webui.trail import TRAIL_STEP_M, TrailPoints

TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def world(tmp_path):
    store = Store(f"sqlite:///{tmp_path}/t.db")
    track = store.create_track("L-track", TRACK)
    runs = [store.create_run(track["id"], "bicycle", roll, 3, 2.0, 0, {}, "test") for roll in (True, False)]
    clock, switched = Clock(), []
    model = LiveModel(Reads(store), wheel_radius_m=0.1, on_switch=switched.append, clock=clock)
    yield model, runs, clock, switched
    store.close()


def sample(rid, t, x, y=0.0, v=1.0, ltr=0.3, **extra):
    s = {"t": t, "x": x, "y": y, "psi": 0.0, "theta": -0.05, "v": v, "a_y": 1.5, "ltr": ltr,
         "theta_star": -0.06, "lean_target": -0.05, "solve_ms": 2.0, **extra}
    return {"type": "sample", "run_id": rid, "lap": 1, "sample": s}


def test_a_message_sequence_folds_into_the_followed_runs_state(world):
    model, runs, _clock, switched = world
    rid = runs[0]["id"]
    assert model.status_md() == "_no run yet_"
    model.handle({"type": "status", "run_id": rid, "status": "running"})
    assert model.run_id == rid and switched == [model.run_row] and model.run_row["id"] == rid
    assert "live" in model.status_md() and "bicycle" in model.status_md() and "v_max 2.00 m/s" in model.status_md()
    text0 = model.changed["text"]
    for k in range(50):  # 3 cm per sample: one trail point each
        model.handle(sample(rid, 0.02 * k, 0.03 * k, ltr=-k / 50))
    assert model.stats == {"messages": 51, "samples": 50}
    assert model.latest["t"] == pytest.approx(0.98) and model.lap == 1
    assert len(model.samples) == 50 and model.samples[-1][SAMPLE_COLUMNS.index("ltr")] == pytest.approx(-49 / 50)
    # the wheels turned by v / r over 0.98 s of samples
    assert model.wheel_angle == pytest.approx((0.98 / 0.1) % (2 * math.pi))
    assert model.trail.kept == 50 and model.trail.points[-1][2] == pytest.approx(49 / 50)  # |LTR|
    assert model.changed["text"] == text0 + 1  # the first sample: the notes learn there are no loads
    assert "not reported" in model.notes_md() and not model.loads_reported
    # the plots' window: the last 0.5 s of simulated time (26 samples), every second one for 10 points
    data = model.plot_data(0.5, max_points=10)
    assert data.shape == (13, len(SAMPLE_COLUMNS)) and data[0, 0] == pytest.approx(0.48)
    assert np.allclose(np.diff(data[:, 0]), 0.04)
    # a sample with loads, a plan, a lap and the end
    model.handle(sample(rid, 1.0, 1.5, load_fr=30.0, load_fl=70.0, load_rr=25.0, load_rl=65.0))
    assert model.loads_reported and "load arrows" in model.notes_md()
    model.handle({"type": "plan", "run_id": rid, "x": [1.0, 1.5, 2.0], "y": [0.0, 0.1, 0.3]})
    assert model.horizon.shape == (3, 2) and model.horizon[2, 1] == pytest.approx(0.3)
    assert "magenta" in model.notes_md()
    model.handle({"type": "lap", "run_id": rid, "lap": {"lap": 1, "time_s": 12.345}})
    assert "lap 1: 12.345 s" in model.status_md()
    model.handle({"type": "final", "run_id": rid, "status": "completed"})
    assert model.run_final["status"] == "completed"
    assert "**completed**" in model.status_md() and f"(?run={rid})" in model.status_md()


def test_the_newest_running_run_is_followed_unless_one_is_chosen(world):
    model, runs, clock, switched = world
    a, b = runs[0]["id"], runs[1]["id"]  # b is the newer
    model.handle(sample(a, 0.0, 0.0))
    assert model.run_id == a
    model.handle(sample(b, 0.0, 5.0))  # a newer run speaks: followed
    assert model.run_id == b and model.latest["x"] == 5.0 and len(model.samples) == 1
    model.handle(sample(a, 0.02, 0.1))  # the older one while b speaks: ignored
    assert model.run_id == b and model.latest["x"] == 5.0
    model.handle({"type": "plan", "run_id": a, "x": [0, 1], "y": [0, 1]})  # not followed: no horizon
    model.handle({"type": "final", "run_id": a, "status": "stopped"})
    assert model.horizon is None and model.run_final is None
    clock.now += SILENT_S + 0.1  # b goes silent: the next run that speaks takes over
    model.handle(sample(a, 0.04, 0.2))
    assert model.run_id == a and model.latest["x"] == 0.2
    # chosen: only that run, whatever the others say
    model.set_follow(b)
    assert model.follow == b and model.run_id == b and model.latest is None and model.trail.kept == 0
    model.handle(sample(a, 0.06, 0.3))
    assert model.run_id == b and model.latest is None
    model.handle(sample(b, 0.02, 5.1))
    assert model.latest["x"] == 5.1
    # a run started from the view is followed at once, then as the newest running run
    model.follow_started(a)
    assert model.follow is None and model.run_id == a
    assert [r["id"] for r in switched] == [a, b, a, b, a]


def test_a_switch_starts_the_state_afresh(world):
    model, runs, _clock, _switched = world
    a, b = runs[0]["id"], runs[1]["id"]
    for k in range(10):
        model.handle(sample(a, 0.02 * k, 0.05 * k))
    model.handle({"type": "plan", "run_id": a, "x": [0, 1], "y": [0, 1]})
    model.handle({"type": "lap", "run_id": a, "lap": {"lap": 1, "time_s": 3.0}})
    generation, counts = model.trail.generation, dict(model.changed)
    model.handle({"type": "status", "run_id": b, "status": "running"})
    assert model.run_id == b and model.laps == [] and model.horizon is None and model.latest is None
    assert len(model.samples) == 0 and model.trail.kept == 0 and model.trail.generation == generation + 1
    assert model.wheel_angle == 0.0
    assert all(model.changed[k] > counts[k] for k in counts)  # a view redraws everything
    assert np.array_equal(model.plot_data(10.0), np.zeros((2, len(SAMPLE_COLUMNS))))
    model.handle({"type": "status", "run_id": a, "status": "queued"})  # not running: no switch
    assert model.run_id == b


def test_trail_points_keep_one_point_per_step_and_say_what_is_new():
    trail = TrailPoints(keep=5)
    assert trail.add(0.0, 0.0, -0.4)
    assert not trail.add(0.5 * TRAIL_STEP_M, 0.0, 0.1)  # too close to the last kept point
    for k in range(1, 8):
        assert trail.add(1.5 * k * TRAIL_STEP_M, 0.0, 0.1 * k)
    assert trail.kept == 8 and len(trail.points) == 5  # the oldest went beyond `keep`
    assert trail.points[0][2] == pytest.approx(0.3) and trail.since(6) == list(trail.points)[-2:]
    assert trail.since(0) == list(trail.points)  # more new than held: what is held
    trail.clear()
    assert trail.kept == 0 and trail.generation == 1 and trail.since(0) == []


# --- issue 23: the 3D view's defects, on its pure parts ------------------------------------------


def test_the_replayed_heading_reads_wrapped_to_plus_minus_180():
    from webui.replay import heading_deg, readout_html

    assert heading_deg(math.radians(724.75)) == pytest.approx(4.75)  # the "psi +724.75°"
    assert heading_deg(math.pi) == pytest.approx(180.0) and heading_deg(-math.pi) == pytest.approx(180.0)
    assert heading_deg(math.radians(-190.0)) == pytest.approx(170.0)
    assert heading_deg(math.radians(-179.0)) == pytest.approx(-179.0) and heading_deg(0.0) == 0.0
    for deg in np.linspace(-1000.0, 1000.0, 401):
        w = heading_deg(math.radians(deg))
        turns = (w - deg) / 360.0
        assert -180.0 < w <= 180.0 and abs(turns - round(turns)) < 1e-9, (deg, w)
    psi = math.radians(724.75)
    html = readout_html({"t": 30.0, "psi": psi, "theta": -0.1}, {"id": 1, "plant": "bicycle", "roll": True})
    # the shown text wrapped; the cell's data-value the stored (unwrapped) radians
    assert f"data-key='psi' data-value='{psi!r}'><b>+4.75</b>" in html
    assert "-5.73" in html  # roll theta: plain degrees


def test_the_follow_and_top_down_cameras_frame_the_robot_and_the_track():
    from controller.track.geometry import track_from_dict
    from webui.camera import FOLLOW_BACK_M, FOLLOW_UP_M, MODES, follow_view, top_down_view

    assert MODES == ("follow", "top-down", "free")
    pos, look = follow_view(2.0, 1.0, math.pi / 2)  # heading +y: the camera behind it, at -y, and above
    assert pos == pytest.approx([2.0, 1.0 - FOLLOW_BACK_M, FOLLOW_UP_M]) and look[1] > 1.0 and look[0] == pytest.approx(2.0)
    subtends = 0.5 / np.linalg.norm(pos - np.array([2.0, 1.0, 0.3]))  # the 0.5 m robot: ~0.25 rad of the view
    assert subtends > 0.2
    trk = track_from_dict(TRACK, name="L-track")
    fov, aspect = 1.0, 1.6
    pos, look = top_down_view(trk, fov, aspect)
    left, right = trk.boundaries()
    pts = np.vstack([left, right])
    assert look[:2] == pytest.approx(0.5 * (pts.min(axis=0) + pts.max(axis=0)))
    # every edge point inside the view: angle off the view axis below half the fov (vertical) / (horizontal)
    axis = (look - pos) / np.linalg.norm(look - pos)
    assert axis[2] < -0.99  # looking (nearly) straight down
    rel = np.column_stack([pts, np.zeros(len(pts))]) - pos
    along = rel @ axis
    assert np.all(np.abs(rel[:, 1] - along * axis[1]) / along < math.tan(fov / 2))
    assert np.all(np.abs(rel[:, 0]) / along < aspect * math.tan(fov / 2))


def test_the_scene_layers_have_distinct_strong_colors_and_a_legend():
    """Issue 23: on the L-track the edges, centre line, raceline and trail, all pale, looked alike."""
    from server.reports.draw import (CENTER_RGB, HORIZON_RGB, LTR_STOPS, RACELINE_STOPS, START_RGB, TRACK_RGB,
                                     colormap)
    from webui.live_layers import layers_legend_html, raceline_colors

    u = np.linspace(0.0, 1.0, 50)
    raceline = raceline_colors(u, 0.0, 1.0).astype(float)
    trail = colormap(u, 0.0, 1.0, LTR_STOPS).astype(float)
    solid = {"edges": TRACK_RGB, "centre": CENTER_RGB, "start": START_RGB, "horizon": HORIZON_RGB}

    def dist(a, b):
        return np.linalg.norm(np.asarray(a, float)[:, None, :] - np.asarray(b, float)[None, :, :], axis=-1).min()

    assert dist(raceline, trail) > 90  # no raceline color near any trail color
    for name, rgb in solid.items():
        for other, ramp in (("raceline", raceline), ("trail", trail)):
            assert dist([rgb], ramp) > 60, (name, other)
    names = list(solid)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert dist([solid[a]], [solid[b]]) > 60, (a, b)

    def luminance(rgb):
        return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]

    # strong on viser's white ground and its grid (210-ish greys): the track's lines and every raceline color
    for rgb in (TRACK_RGB, CENTER_RGB, START_RGB, *raceline):
        assert luminance(rgb) < 160, rgb
    assert all(rgb[2] > rgb[0] + 60 for _, rgb in RACELINE_STOPS)  # blues only
    legend = layers_legend_html()
    for text in ("track edges", "centre line", "start line", "raceline, by speed", "trail, by |LTR|", "MPC predicted horizon"):
        assert text in legend
    assert f"rgb{TRACK_RGB}" in legend and "repeating-linear-gradient" in legend  # the centre line drawn dashed


def test_a_replaying_browser_is_told_which_run_it_replays():
    from webui.replay import banner_md

    text = banner_md({"id": 1, "plant": "bicycle", "roll": True, "laps_completed": 2})
    assert text.startswith("**replaying run #1**") and "roll ON" in text and "2 laps" in text
    assert "live view's" in text
