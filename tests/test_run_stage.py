"""A run's stages (issue 23, item 8): the raceline planned for it, the MPC built, the out-lap and
lap k of n with their progress, reported as they happen, carried in GET /api/runs/{id}'s live
field and in the live socket's status messages. The stage rule itself (controller.run_process.stage)
is pure and tested here on numbers; the reporting through a real lockstep run of the run manager."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from controller.run_process.stage import STAGES, StageReporter, lap_stage
from server.services import RunManager
from server.services.schemas_runs import LiveState
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
TRACK = json.loads((ROOT / "tracks" / "l_track.json").read_text())


def test_the_lap_stage_follows_the_distance_driven():
    assert lap_stage(0.0, 10.0, 1, 2) == {"name": "out_lap", "fraction": 0.0}
    assert lap_stage(4.0, 10.0, 1, 2) == {"name": "out_lap", "fraction": 0.4}
    assert lap_stage(10.0, 10.0, 1, 2) == {"name": "lap", "k": 1, "n": 2, "fraction": 0.0}
    assert lap_stage(17.5, 10.0, 1, 2) == {"name": "lap", "k": 1, "n": 2, "fraction": 0.75}
    assert lap_stage(25.0, 10.0, 1, 2) == {"name": "lap", "k": 2, "n": 2, "fraction": 0.5}
    assert lap_stage(31.0, 10.0, 1, 2) == {"name": "lap", "k": 2, "n": 2, "fraction": 1.0}  # past the finish
    assert lap_stage(-0.2, 10.0, 0, 3) == {"name": "lap", "k": 1, "n": 3, "fraction": 0.0}  # a start behind the line


def test_the_reporter_sends_a_new_stage_at_once_and_progress_sparingly():
    sent, now = [], [0.0]
    r = StageReporter(sent.append, 10.0, 0, 2, clock=lambda: now[0])
    r.start()
    assert sent == [{"name": "lap", "k": 1, "n": 2, "fraction": 0.0}]
    r.on_sample(3.0)  # at the same moment: held back
    assert len(sent) == 1
    now[0] = 0.3
    r.on_sample(3.0)
    assert sent[-1]["fraction"] == 0.3
    now[0] = 0.31
    r.on_sample(10.2)  # a new lap: at once, whatever the time
    assert sent[-1] == {"name": "lap", "k": 2, "n": 2, "fraction": 0.02}
    now[0] = 1.0
    r.on_sample(9.0)  # noise that dips behind the line never takes the stage back
    assert sent[-1]["k"] == 2 and len(sent) == 3


@pytest.mark.slow  # a raceline planned, then an out-lap and two laps: 4-15 s on a 2-core machine
def test_a_run_on_a_new_track_reports_every_stage_live_and_in_its_status(store, tmp_path):
    """A track without a raceline: the run plans it (with the solver's progress), builds the MPC,
    drives the out-lap and laps 1 and 2; GET /api/runs/{id}'s live field and the status messages
    say so while it happens."""
    track = store.create_track("L-new", TRACK)["id"]
    m = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path)))
    try:
        sub = m.live.subscribe(None, maxlen=100_000)
        run = m.start(track, "bicycle", True, 2, params={"laps": {"out_lap": True}})
        polled: list[dict] = []
        done = threading.Event()

        def poll():  # what GET /api/runs/{id} shows, as a dashboard polling it would see it
            while not done.is_set():
                stage = (m.status(run["id"]).get("live") or {}).get("stage")
                if stage and (not polled or polled[-1] != stage):
                    polled.append(stage)
                done.wait(0.01)

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        final = m.wait(run["id"], timeout=300)
        done.set()
        poller.join(5)
        assert final["status"] == "completed", final["error"]
        stages = []
        while (msg := sub.get_nowait()) is not None:
            if msg["type"] == "status" and msg.get("stage"):
                assert msg["run_id"] == run["id"] and msg["status"] == "running"
                stages.append(msg["stage"])
    finally:
        m.shutdown()

    names = [s["name"] for s in stages]
    order = [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n]
    assert order == ["raceline", "mpc_build", "out_lap", "lap"], order
    raceline = [s for s in stages if s["name"] == "raceline"]
    assert len(raceline) >= 2 and raceline[0]["fraction"] == 0.0 and raceline[-1]["fraction"] == 1.0, raceline
    assert raceline[-1]["detail"].startswith("done: lap")  # the solver's own words, each step
    assert [s["fraction"] for s in raceline] == sorted(s["fraction"] for s in raceline)
    assert {(s["k"], s["n"]) for s in stages if s["name"] == "lap"} == {(1, 2), (2, 2)}
    for name, k in (("out_lap", None), ("lap", 1), ("lap", 2)):
        fractions = [s["fraction"] for s in stages if s["name"] == name and s.get("k") == k]
        assert fractions == sorted(fractions) and fractions[0] < 0.3 and fractions[-1] <= 1.0, (name, k)
    # progress inside the laps, not only their starts (a few a second: a lockstep lap takes ~1 s)
    assert any(0.0 < s["fraction"] < 1.0 for s in stages if s["name"] in ("out_lap", "lap"))
    # the live field had them too, in the same order, and each one fits the API's answer
    rank = [STAGES.index(s["name"]) for s in polled]
    assert rank and rank == sorted(rank) and STAGES.index("lap") in rank, polled
    for s in polled:
        LiveState.model_validate({"phase": "driving", "laps_done": 0, "stage": s})
    # and nothing of it once the run ended
    assert "live" not in m.status(run["id"])


def test_the_3d_views_status_says_the_followed_runs_stage(store):
    from controller.run_process.stage import stage_text
    from server.services.reads import Reads
    from webui.live_model import LiveModel

    track = store.create_track("L-track", TRACK)
    rid = store.create_run(track["id"], "bicycle", True, 3, 2.0, 0, {}, "test")["id"]
    model = LiveModel(Reads(store))
    model.handle({"type": "status", "run_id": rid, "status": "running", "stage": {"name": "raceline", "fraction": 0.25}})
    assert model.run_id == rid and "live · planning the raceline 25 %" in model.status_md()
    model.handle({"type": "status", "run_id": rid, "status": "running", "stage": {"name": "lap", "k": 2, "n": 3,
                                                                                   "fraction": 0.4}})
    assert "live · lap 2 of 3, 40 %" in model.status_md()
    assert stage_text({"name": "mpc_build"}) == "building the plant and the MPC" and stage_text(None) == ""
