"""How a run ends: the lap buffer the run process keeps (controller.run_process.LapBuffer), the run
status and error text of each loop end (server.services.run_end), and a real crash end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from controller.laps import segment_laps
from controller.mpc.solver import MPC
from controller.params import Params, to_dict
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from controller.run_process import LapBuffer
from server.services.run_end import RESULT_STATUS, run_error
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
TRACK = json.loads((ROOT / "tracks" / "l_track.json").read_text())
LENGTH = 10.0  # the synthetic laps' length [m]; the store does not check it against the track
DT = 0.02


@pytest.fixture
def run_id(store):
    t = store.create_track("L-track", TRACK)
    return store.create_run(t["id"], "bicycle", True, 3, 2.0, 0, to_dict(Params()), "test")["id"]


def _row(i: int, speed: float = 1.25) -> dict:
    """Sample i of a run at 50 Hz driving `speed` along the track (a lap is 8 s, 400 samples)."""
    t = i * DT
    row = {c: 0.1 for c in SAMPLE_COLUMNS}
    row.update(t=t, progress_m=speed * t, v=speed, x=math.cos(t), y=math.sin(t))
    return row


def _drive(book: LapBuffer, n: int, wheels_from: int | None = None) -> list:
    """What the loop does: on_sample at 50 Hz, on_lap as progress crosses each finish line."""
    t, prog, stored = [], [], []
    for i in range(n):
        row = _row(i)
        if wheels_from is not None and i >= wheels_from:
            row.update({c: 50.0 for c in WHEEL_COLUMNS})
        book.on_sample(row)
        t.append(row["t"])
        prog.append(row["progress_m"])
        if prog[-1] >= (len(stored) + 1) * LENGTH:
            stored.append(book.on_lap(segment_laps(np.array(t), np.array(prog), LENGTH)[-1]))
    return stored


def test_each_lap_is_handed_out_with_its_samples_and_dropped_from_the_buffer():
    buf = LapBuffer()
    laps = _drive(buf, 2 * 400 + 50)  # two laps and 50 samples of the third
    assert [row["lap"] for row, _ in laps] == [1, 2]
    assert [row["time_s"] for row, _ in laps] == pytest.approx([8.0, 8.0])
    # lap k holds the samples t_start <= t < t_end
    assert laps[0][1]["t"] == pytest.approx([i * DT for i in range(400)])
    assert len(laps[1][1]["t"]) == 400
    # the buffer holds only the lap in progress (its first sample is the one on lap 2's finish line)
    assert buf.pending() == 50 and buf.laps_done == 2
    assert buf.sim_time_s == pytest.approx(850 * DT - DT)


def test_the_lap_in_progress_is_taken_once_at_the_end():
    buf = LapBuffer()
    _drive(buf, 400 + 30)
    tail = buf.take_remaining()
    assert len(tail["t"]) == 30 and tail["progress_m"][0] >= LENGTH
    assert buf.pending() == 0 and buf.take_remaining() == {}  # nothing twice


def test_a_column_that_appears_late_is_padded_with_nulls():
    buf = LapBuffer()
    (_, cols), = _drive(buf, 420, wheels_from=100)
    assert cols["load_fr"][:100] == [None] * 100 and cols["load_fr"][100:] == [50.0] * 300


def _result(status, events=(), laps=(), sim_time_s=12.3):
    return SimpleNamespace(status=status, events=list(events), laps=list(laps), summary={"sim_time_s": sim_time_s})


def test_run_error_gives_each_loop_end_its_reason():
    assert run_error(_result("completed"), 3, "x") is None
    assert run_error(_result("stopped"), 3, "e-stop") == "e-stop"
    assert run_error(_result("rollover", [{"t": 1.234, "kind": "rollover", "detail": "|LTR| > 1 for 0.2 s"}]), 3,
                     "") == "rollover at t = 1.23 s: |LTR| > 1 for 0.2 s"
    assert run_error(_result("rollover"), 3, "") == "rollover"
    assert run_error(_result("timeout", laps=[1]), 3, "") == "timeout: 1 of 3 laps in 12.3 s of simulated time"
    assert run_error(_result("link_lost", [{"t": 0, "kind": "link_lost", "detail": "no state for 0.5 s"}]), 3,
                     "") == "no state for 0.5 s"
    crashed = {"t": 0.3, "kind": "solver_crashed", "detail": "MPC thread crashed: ZeroDivisionError: x"}
    assert run_error(_result("failed", [crashed]), 3, "") == "MPC thread crashed: ZeroDivisionError: x"
    assert run_error(_result("melted"), 3, "") == "unexpected loop status 'melted'"


def test_every_loop_end_has_a_run_status():
    import controller.loop

    ends = ("completed", "stopped", "rollover", "timeout", "link_lost", "failed")
    assert all(f'"{e}"' in controller.loop.__doc__ for e in ends)
    assert {e: RESULT_STATUS[e] for e in ends} == {
        "completed": "completed", "stopped": "stopped", "rollover": "aborted", "timeout": "aborted",
        "link_lost": "aborted", "failed": "failed"}


class CrashingMPC(MPC):
    """Our own solver, made to fail on its 3rd solve (built in the run process by name)."""

    calls = 0

    def solve(self, *args, **kw):
        CrashingMPC.calls += 1
        if CrashingMPC.calls >= 3:
            raise ZeroDivisionError("float division by zero")
        return super().solve(*args, **kw)


def test_a_run_whose_mpc_thread_crashes_ends_failed_with_the_reason(store, run_id, l_raceline, tmp_path):
    """The whole chain, in a real run process: loop status "failed" -> run status failed, the
    reason as its error, and the samples driven before the crash kept."""
    from controller.raceline.files import raceline_to_dict
    from server.services.run_manager import RunManager

    track_id = store.get_run(run_id)["track_id"]
    store.save_raceline(track_id, raceline_to_dict(l_raceline), l_raceline.lap_time_s)
    m = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path)),
                   mpc_factory=f"{__name__}:CrashingMPC")
    try:
        run = m.start(track_id, "bicycle", True, 2)
        done = m.wait(run["id"], timeout=60)
    finally:
        m.shutdown()
    assert done["status"] == "failed"
    assert done["error"] == "MPC thread crashed: ZeroDivisionError: float division by zero"
    assert done["summary"]["status"] == "failed"
    t = store.get_samples(run["id"], columns=["t"])["t"]
    assert t and max(t) == pytest.approx(0.18)  # the 3rd request (t = 0.2 s) crashed: nothing drove after it
