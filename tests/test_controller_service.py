"""controller.run_process: a run in its own OS process (spawned, as the server starts them).

Real processes, real plants and the compiled MPC; the in-process `run_laps` is the reference.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from dds_domains import BLOCKS
from support import wait_until

from controller.loop import RunLoop, run_laps
from controller.params import Params, to_dict
from controller.plants.bicycle import BicyclePlant
from controller.raceline.files import raceline_to_dict
from controller.run_process import LapBuffer, Outbox, RunSpec
from controller.telemetry import SAMPLE_COLUMNS
from server.services.executor import LocalProcessExecutor, exit_reason

ROOT = Path(__file__).resolve().parents[1]
TRACK = json.loads((ROOT / "tracks" / "l_track.json").read_text())


def spec_for(l_raceline, **kw) -> RunSpec:
    args = dict(run_id=1, track=TRACK, track_name="L-track", raceline=raceline_to_dict(l_raceline),
                params=to_dict(Params()), plant="bicycle", roll=True, laps=1, clock="lockstep", seed=3)
    return RunSpec(**(args | kw))


def collect(handle, timeout: float = 90.0) -> list[dict]:
    """Every message of a run process until it ends (EOF)."""
    msgs, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            msg = handle.recv(0.1)
        except EOFError:
            return msgs
        if msg is not None:
            msgs.append(msg)
    raise AssertionError(f"the run process did not end within {timeout} s")


def test_a_lockstep_run_in_a_process_gives_the_samples_of_an_in_process_run(l_track, l_raceline):
    ref = run_laps(l_track, l_raceline, BicyclePlant(Params(), seed=3), Params(), roll=True, laps=1, seed=3)
    assert ref.status == "completed"
    h = LocalProcessExecutor().start(spec_for(l_raceline))
    try:
        msgs = collect(h)
        assert h.join(10) and h.exitcode == 0
    finally:
        h.close()
    kinds = [m["type"] for m in msgs]
    assert kinds[0] == "driving" and kinds[-1] == "result" and kinds.count("lap") == 1
    result = msgs[-1]
    assert result["status"] == "completed" and result["n_laps"] == 1 and result["live_dropped"] == 0
    lap = next(m for m in msgs if m["type"] == "lap")
    tail = next(m for m in msgs if m["type"] == "tail")
    assert lap["lap"]["lap"] == 1 and tail["lap"] == 2
    # The stored telemetry (the lap's samples, then the tail) is the in-process run's, bit for bit
    # (but for solve_ms, the solver's wall time).
    for c in SAMPLE_COLUMNS:
        if c == "solve_ms":
            continue
        got = np.asarray(lap["samples"][c] + tail["samples"][c], dtype=float)
        assert np.array_equal(got, ref.samples[c]), c
    assert lap["lap"]["time_s"] == pytest.approx(ref.laps[0].time_s, abs=1e-12)
    assert result["summary"]["mean_lap_time_s"] == ref.summary["mean_lap_time_s"]
    # The live view saw every sample, in order (sample_every 1), batched.
    live = [row for m in msgs if m["type"] == "samples" for row in m["rows"]]
    assert [r["t"] for r in live] == list(ref.samples["t"])
    assert sum(m["type"] == "plan" for m in msgs) == ref.summary["solves"] - ref.summary["solve_failures"]


@pytest.mark.realtime
def test_stop_and_estop_end_the_process_at_once_with_the_run_stopped(l_raceline):
    ex = LocalProcessExecutor()
    for how in ("stop", "estop"):
        h = ex.start(spec_for(l_raceline, laps=50, clock="realtime"))
        try:
            deadline = time.monotonic() + 60
            msgs = []
            while not any(m["type"] == "samples" for m in msgs):  # driving
                assert time.monotonic() < deadline, "no samples from the run process"
                msg = h.recv(0.1)
                if msg is not None:
                    msgs.append(msg)
            getattr(h, how)()
            msgs += collect(h, 30)
            assert h.join(10) and h.exitcode == 0
        finally:
            h.close()
        assert msgs[-1]["type"] == "result" and msgs[-1]["status"] == "stopped", how
        assert not h.is_alive()


@pytest.mark.realtime
def test_a_realtime_run_whose_supervisor_stops_reading_stops_itself(l_raceline):
    """The dead-man: the supervisor's reads are its heartbeat; silent past deadman_s, the run
    brings the robot to the soft stop by itself and says why."""
    h = LocalProcessExecutor().start(spec_for(l_raceline, laps=50, clock="realtime", deadman_s=0.5))
    try:
        deadline = time.monotonic() + 60
        while (msg := h.recv(0.1)) is None or msg["type"] != "samples":  # reading: alive
            assert time.monotonic() < deadline, "no samples from the run process"
        wait_until(lambda: not h.is_alive(), 30, "the run to stop itself")  # not reading now
        msgs = collect(h, 30)
    finally:
        h.close()
    assert msgs[-1]["type"] == "result" and msgs[-1]["status"] == "stopped", msgs[-1]
    assert re.fullmatch(r"the supervisor was silent for [\d.]+ s \(dead-man, 0.5 s\)", msgs[-1]["stopped_by"])


def test_a_lockstep_run_has_no_dead_man(l_raceline):
    h = LocalProcessExecutor().start(spec_for(l_raceline, laps=1, deadman_s=0.2))
    try:
        time.sleep(1.0)  # five dead-man periods unread while it drives (then read, or its pipe stays full)
        msgs = collect(h, 120)
    finally:
        h.close()
    assert msgs[-1]["type"] == "result" and msgs[-1]["status"] == "completed" and "stopped_by" not in msgs[-1], msgs[-1]


@pytest.mark.realtime
def test_sigkill_is_seen_as_the_end_of_the_pipe_with_the_signal_as_reason(l_raceline):
    h = LocalProcessExecutor().start(spec_for(l_raceline, laps=50, clock="realtime"))
    try:
        deadline = time.monotonic() + 60
        while (msg := h.recv(0.1)) is None or msg["type"] != "samples":
            assert time.monotonic() < deadline
        h.kill()
        t0 = time.monotonic()
        collect(h, 10)  # EOF: what it sent is drained, then the pipe ends
        seen = time.monotonic() - t0
        assert h.join(5)
        assert exit_reason(h.exitcode) == "killed by SIGKILL"
        assert seen < 5.0  # bounds a hang: EOF comes with the death
    finally:
        h.close()


def test_a_run_that_cannot_be_built_reports_the_reason_and_exits(l_raceline, tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    h = LocalProcessExecutor().start(spec_for(l_raceline, plant="mujoco", robot_model=str(bad)))
    try:
        msgs = collect(h)
        assert h.join(10) and h.exitcode == 0
    finally:
        h.close()
    assert msgs[-1]["type"] == "error" and "\n" not in msgs[-1]["error"] and msgs[-1]["traceback"]
    assert not any(m["type"] == "driving" for m in msgs)  # failed before touching the plant


def test_the_outbox_drops_live_view_messages_never_laps_when_nobody_reads():
    ctx = mp.get_context("spawn")
    reader, writer = ctx.Pipe(duplex=False)
    box = Outbox(writer, max_live=10).start()
    big = {"rows": [{"t": float(i), "x": 1.0} for i in range(200)]}  # ~ several kB: the pipe fills
    for i in range(2000):
        box.put({"type": "samples", "i": i, **big}, live=True)
        if i % 100 == 0:
            box.put({"type": "lap", "lap": {"lap": i // 100 + 1}})
    box.put({"type": "result"})
    assert box.dropped > 1000  # the pipe stayed full: most live messages went
    got = []
    closer = threading.Thread(target=box.close)
    closer.start()
    while True:
        msg = reader.recv()
        got.append(msg)
        if msg["type"] == "result":
            break
    closer.join(10)
    assert [m["lap"]["lap"] for m in got if m["type"] == "lap"] == list(range(1, 21))
    live = [m["i"] for m in got if m["type"] == "samples"]
    assert live == sorted(live) and len(live) + box.dropped == 2000
    reader.close()


def test_lap_buffer_hands_out_each_lap_and_the_remaining_tail(l_track, l_raceline):
    buf = LapBuffer()
    handed = []
    res = run_laps(l_track, l_raceline, BicyclePlant(Params()), Params(), laps=2, on_sample=buf.on_sample,
                   on_lap=lambda lap: handed.append(buf.on_lap(lap)))
    assert [row["lap"] for row, _ in handed] == [1, 2]
    tail = buf.take_remaining()
    t = handed[0][1]["t"] + handed[1][1]["t"] + tail["t"]
    assert t == list(res.samples["t"]) and buf.pending() == 0 and buf.take_remaining() == {}


class OrderPlant(BicyclePlant):
    """The bicycle plant, noting whether the MPC thread was still there at end_run."""

    def end_run(self):
        self.mpc_alive_at_end = self.loop.worker._thread.is_alive()


def test_the_plant_gets_end_run_before_the_mpc_thread_is_joined(l_track, l_raceline):
    plant = OrderPlant(Params())
    stop = threading.Event()
    loop = RunLoop(l_track, l_raceline, plant, Params(), laps=5, stop=stop,
                   on_sample=lambda row: stop.set() if row["t"] >= 0.5 else None)
    plant.loop = loop
    assert loop.run().status == "stopped"
    assert plant.mpc_alive_at_end is True
    assert not loop.worker._thread.is_alive()


@pytest.mark.realtime
def test_a_stop_while_the_robot_plant_connects_ends_the_run_process_stopped(l_raceline):
    """The go2w (DDS) plant in a run process, nobody on its domain: the stop is honoured while it
    waits for the robot (long before its connect time-out), and the run ends stopped."""
    pytest.importorskip("cyclonedds")
    params = to_dict(Params())
    params["dds"] = dict(params["dds"], domain=BLOCKS["controller_service"][0], interface="lo", connect_timeout_s=20.0, state_timeout_s=2.0)
    h = LocalProcessExecutor().start(spec_for(l_raceline, plant="go2w", clock="realtime", params=params))
    try:
        msgs, deadline = [], time.monotonic() + 60
        while not any(m["type"] == "driving" for m in msgs):
            assert time.monotonic() < deadline, msgs
            if (msg := h.recv(0.1)) is not None:
                msgs.append(msg)
        time.sleep(0.5)  # connecting now
        t0 = time.monotonic()
        h.stop()
        msgs += collect(h, 30)
        took = time.monotonic() - t0
        assert h.join(10) and h.exitcode == 0
    finally:
        h.close()
    result = msgs[-1]
    assert result["type"] == "result" and result["status"] == "stopped", result
    assert "stopped while connecting" in result["events"][0]["detail"]
    assert took < 15.0  # well inside the 20 s connect time-out: the stop cut it short


def _scheduling_in_a_child(priority: str, clock: str) -> tuple[str, int]:
    # In a child: the test process's own scheduling must not change.
    code = (
        "import os, json\n"
        "from controller.run_process.run import RunSpec, raise_priority\n"
        f"spec = RunSpec(run_id=1, track={{}}, track_name='t', raceline={{}}, params={{}}, clock={clock!r}, "
        f"priority={priority!r})\n"
        "print(json.dumps([raise_priority(spec), os.sched_getscheduler(0)]))\n"
    )
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    got, policy = json.loads(out.stdout.strip().splitlines()[-1])
    return got, policy


def test_a_realtime_run_process_asks_for_realtime_scheduling_and_lockstep_ones_share():
    import os

    assert _scheduling_in_a_child("realtime", "lockstep") == ("normal", os.SCHED_OTHER)
    assert _scheduling_in_a_child("normal", "realtime") == ("normal", os.SCHED_OTHER)
    got, policy = _scheduling_in_a_child("realtime", "realtime")
    # With the privilege (root here, CAP_SYS_NICE on a robot PC): FIFO; without, a best effort.
    if got.startswith("SCHED_FIFO"):
        assert policy == os.SCHED_FIFO
    else:
        assert got.startswith(("nice", "normal")) and policy == os.SCHED_OTHER
