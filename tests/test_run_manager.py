"""server.services: the run manager, raceline jobs and live telemetry, on the real Store (SQLite).

Runs are real: the L-track, the bicycle plant, the compiled MPC, lockstep (~1 s of wall
time per lap) or realtime (paced to the wall clock, ~8 s per lap: used where a run must
stay alive while the test looks at it).
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support import wait_until

from controller.telemetry import SAMPLE_COLUMNS
from controller.params import Params, to_dict
from controller.raceline.files import raceline_from_dict
from server.services import InvalidInput, JobManager, LiveHub, NotFound, RunManager, ServiceError
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
TRACK = json.loads((ROOT / "tracks" / "l_track.json").read_text())
TERMINAL = ("completed", "stopped", "aborted", "failed")
DT_SAMPLE = 0.02  # telemetry at 50 Hz


@pytest.fixture
def make_manager(store, tmp_path):
    made: list[RunManager] = []

    def make(max_concurrent_runs: int = 2) -> RunManager:
        m = RunManager(store, Settings(max_concurrent_runs=max_concurrent_runs, data_dir=str(tmp_path)))
        made.append(m)
        return m

    yield make
    for m in made:
        m.shutdown()


def wait_terminal(store, run_ids, timeout: float = 30.0) -> None:
    """Until every run's stored status is terminal; the time-out only bounds a hang (the
    latency itself is a benchmark: `rollrace bench stop`)."""
    wait_until(lambda: all(store.get_run(r)["status"] in TERMINAL for r in run_ids), timeout,
               f"runs {run_ids} to end")


def drain(sub) -> list[dict]:
    out = []
    while (msg := sub.get_nowait()) is not None:
        out.append(msg)
    return out


def phase(m: RunManager, run_id: int) -> str | None:
    return m.status(run_id).get("live", {}).get("phase")


def test_two_lap_run_completes_with_laps_and_samples_in_the_store(store, track, make_manager):
    m = make_manager()
    sub = m.live.subscribe(None, maxlen=100_000)
    run = m.start(track, "bicycle", True, 2)
    assert run["status"] == "queued"
    done = m.wait(run["id"], timeout=60)
    assert done["status"] == "completed", done["error"]
    assert done["error"] is None
    assert done["params"] == to_dict(Params()) and done["v_max"] == 3.0 and done["laps_requested"] == 2
    summary = done["summary"]
    assert summary["completed_laps"] == 2 and summary["status"] == "completed"

    laps = store.get_laps(run["id"])
    assert [lap["lap"] for lap in laps] == [1, 2]
    t_prev = None
    for lap in laps:
        s = store.get_samples(run["id"], lap=lap["lap"])
        t = np.asarray(s["t"])
        assert len(t) > 300 and set(s["lap"]) == {lap["lap"]}
        assert np.all(np.diff(t) > 0)
        # The lap's start and end crossings lie within one sample period outside its samples.
        span = t[-1] - t[0]
        assert span < lap["time_s"] <= span + 2 * DT_SAMPLE + 1e-9
        assert lap["mean_speed_mps"] == pytest.approx(np.mean(s["v"]))
        assert lap["peak_abs_ltr"] == pytest.approx(np.max(np.abs(s["ltr"])))
        assert lap["mean_abs_cte_m"] == pytest.approx(np.mean(np.abs(s["cte"])))
        if t_prev is not None:  # laps are contiguous: no sample lost or repeated between them
            assert t[0] - t_prev == pytest.approx(DT_SAMPLE)
        t_prev = t[-1]
    # The loop's own segmentation (its summary) agrees with the laps committed one by one.
    assert summary["mean_lap_time_s"] == pytest.approx(np.mean([lap["time_s"] for lap in laps]))
    assert summary["fastest_lap_s"] == pytest.approx(min(lap["time_s"] for lap in laps))

    msgs = drain(sub)
    assert msgs[0] == {"type": "status", "run_id": run["id"], "status": "running"}
    # The final goes out from memory at once; a lap is announced once the writer has stored it,
    # so on a busy machine a lap's message may follow the final. Nothing else may.
    after_laps = [msg for msg in msgs if msg["type"] != "lap"]
    assert after_laps[-1] == {"type": "final", "run_id": run["id"], "status": "completed", "error": None}
    assert sum(msg["type"] == "final" for msg in msgs) == 1
    samples = [msg for msg in msgs if msg["type"] == "sample"]
    assert all(msg["run_id"] == run["id"] for msg in samples)
    n_stored = len(store.get_samples(run["id"], columns=["t"])["t"])
    t_live = np.array([msg["sample"]["t"] for msg in samples])
    plans = [msg for msg in msgs if msg["type"] == "plan"]
    # The live view is lossy by design: a supervisor that lags (a busy machine) makes the run's
    # outbox drop live messages, never laps; it counts them. Judge the live stream by that count.
    dropped = summary["live_dropped"]
    if dropped == 0:
        assert len(samples) >= n_stored  # every sample, 50 Hz of simulated time
        assert np.allclose(np.diff(t_live), DT_SAMPLE)
        # The MPC's predicted path goes out live at 10 Hz for the 3D view (N + 1 points).
        assert len(plans) == pytest.approx(summary["sim_time_s"] * 10, abs=3)
    else:
        assert np.all(np.diff(t_live) > 0) and 0 < len(plans) <= summary["sim_time_s"] * 10 + 3
    assert set(SAMPLE_COLUMNS) <= set(samples[0]["sample"])
    assert [msg["lap"]["lap"] for msg in msgs if msg["type"] == "lap"] == [1, 2]
    assert len(plans[0]["x"]) == len(plans[0]["y"]) == Params().mpc.n + 1
    # Stopping a run that has ended changes nothing.
    assert m.stop(run["id"])["status"] == "completed"


def test_an_out_lap_is_stored_as_lap_0_and_counts_as_no_lap(store, track, make_manager):
    from server.services.documents import run_document

    m = make_manager()
    sub = m.live.subscribe(None, maxlen=100_000)
    run = m.start(track, "bicycle", True, 1, params={"laps": {"out_lap": True}})
    done = m.wait(run["id"], timeout=60)
    assert done["status"] == "completed", done["error"]
    assert done["summary"]["completed_laps"] == 1 and done["summary"]["out_laps"] == 1
    assert done["laps_completed"] == 1
    assert [lap["lap"] for lap in store.get_laps(run["id"])] == [1]
    both = store.get_laps(run["id"], out_lap=True)
    assert [lap["lap"] for lap in both] == [0, 1]
    out = store.get_samples(run["id"], lap=0)
    assert len(out["t"]) > 300 and out["t"][0] == 0.0  # the out-lap's samples are kept
    assert done["summary"]["mean_lap_time_s"] == pytest.approx(both[1]["time_s"])
    msgs = drain(sub)
    assert [msg["lap"]["lap"] for msg in msgs if msg["type"] == "lap"] == [0, 1]
    live_laps = [msg["lap"] for msg in msgs if msg["type"] == "sample"]
    assert live_laps[0] == 0 and live_laps[-1] in (1, 2)  # tagged with the lap being driven
    # the stored run as a document (compare page, reports): timed laps, and it says it had an out-lap
    doc = run_document(store, store.get_run(run["id"]))
    assert [lap["lap"] for lap in doc["laps"]] == [1] and doc["meta"]["out_laps"] == 1


def test_each_lap_is_committed_the_moment_it_completes(store, track, make_manager):
    m = make_manager()
    sub = m.live.subscribe(None, maxlen=100_000)
    run = m.start(track, "bicycle", False, 3)
    while True:
        msg = sub.get_sync(timeout=60)
        assert msg is not None and msg["type"] != "final", "the run ended before its first lap message"
        if msg["type"] == "lap":
            break
    # The lap message is published after the commit: the store already has lap 1, while the
    # run is still driving lap 2.
    status, laps = store.get_run(run["id"])["status"], store.get_laps(run["id"])
    lap1_samples = store.get_samples(run["id"], lap=1, columns=["t"])["t"]
    assert msg["lap"]["lap"] == 1
    assert status == "running"
    assert [lap["lap"] for lap in laps] == [1]
    assert laps[0]["time_s"] == pytest.approx(msg["lap"]["time_s"])
    assert len(lap1_samples) > 300
    assert m.wait(run["id"], 60)["status"] == "completed"
    assert [lap["lap"] for lap in store.get_laps(run["id"])] == [1, 2, 3]


def test_stop_ends_a_run_and_keeps_its_laps(store, track, make_manager):
    m = make_manager()
    run = m.start(track, "bicycle", True, 5)
    wait_until(lambda: len(store.get_laps(run["id"])) >= 1, 60, "the first lap")
    m.stop(run["id"], wait_s=0)
    wait_terminal(store, [run["id"]])
    got = store.get_run(run["id"])
    assert got["status"] == "stopped", got["error"]
    n_laps = len(store.get_laps(run["id"]))
    assert 1 <= n_laps < 5
    assert got["summary"]["status"] == "stopped" and got["summary"]["completed_laps"] == n_laps
    # The lap in progress is kept as samples without a lap row.
    assert len(store.get_samples(run["id"], lap=n_laps + 1, columns=["t"])["t"]) > 0


@pytest.mark.realtime
def test_estop_stops_running_and_queued_runs_at_once(store, track, make_manager):
    m = make_manager(max_concurrent_runs=2)
    a = m.start(track, "bicycle", True, 5)["id"]  # lockstep
    b = m.start(track, "bicycle", False, 1, realtime=True)["id"]  # paced to the wall clock
    c = m.start(track, "bicycle", True, 1)["id"]  # waits for a free worker
    wait_until(lambda: phase(m, a) == "driving" and phase(m, b) == "driving", 30, "two runs driving")
    assert store.get_run(c)["status"] == "queued"
    stopped = m.estop(wait_s=0)
    wait_terminal(store, [a, b, c])
    assert sorted(stopped) == sorted([a, b, c])
    runs = {r: store.get_run(r) for r in (a, b, c)}
    assert {r: x["status"] for r, x in runs.items()} == {a: "stopped", b: "stopped", c: "stopped"}
    assert all("e-stop" in x["error"] for x in runs.values())
    assert runs[c]["started_at"] is None and store.get_laps(c) == []
    time.sleep(0.3)  # the cancelled run is never picked up by a worker later
    assert store.get_run(c)["status"] == "stopped" and m.active_ids() == []


@pytest.mark.realtime
def test_the_concurrency_limit_queues_the_third_run(store, track, make_manager):
    m = make_manager(max_concurrent_runs=2)
    ids = [m.start(track, "bicycle", True, 1, realtime=True)["id"] for _ in range(3)]
    wait_until(lambda: [store.get_run(i)["status"] for i in ids[:2]] == ["running", "running"], 30)
    time.sleep(0.3)
    assert [store.get_run(i)["status"] for i in ids] == ["running", "running", "queued"]
    assert m.status(ids[2])["live"]["phase"] == "queued"
    m.stop(ids[0])
    wait_until(lambda: store.get_run(ids[2])["status"] == "running", 30, "the queued run to start")
    assert store.get_run(ids[1])["status"] == "running"
    m.estop()
    assert [store.get_run(i)["status"] for i in ids] == ["stopped"] * 3


@pytest.mark.parametrize(
    "kwargs, code, text",
    [
        ({"track_id": 999}, 404, "track 999"),
        ({"plant": "tank"}, 422, "unknown plant"),
        ({"laps": 0}, 422, "laps"),
        ({"laps": 101}, 422, "laps"),
        ({"laps": "3"}, 422, "laps"),
        ({"v_max": -1.0}, 422, "v_max"),
        ({"roll": "maybe"}, 422, "roll"),
        ({"params": {"mpc": {"no_such": 1}}}, 422, "mpc.no_such"),
        ({"params": {"mpc": {"bounds": {"v_max": "fast"}}}}, 422, "v_max"),
        ({"params": {"mpc": {"bounds": {"v_max": 0.1}}}}, 422, "must exceed mpc.bounds.v_min"),
        ({"robot_model": "go2w.xml"}, 422, "mujoco"),
        ({"plant": "mujoco", "robot_model": "/no/such/model.xml"}, 422, "not found"),
    ],
)
def test_invalid_inputs_raise_service_errors(store, track, make_manager, kwargs, code, text):
    m = make_manager()
    args = {"track_id": track, "plant": "bicycle", "roll": True, "laps": 2} | kwargs
    with pytest.raises(ServiceError) as err:
        m.start(**args)
    assert err.value.status_code == code
    assert text in err.value.message and "\n" not in err.value.message
    assert store.list_runs() == []  # nothing recorded


def test_unknown_runs_and_jobs_are_404(store, track, make_manager):
    m = make_manager()
    jobs = JobManager(store)
    try:
        for call in (lambda: m.status(12345), lambda: m.stop(12345), lambda: jobs.get("job-999"),
                     lambda: jobs.submit_raceline(999)):
            with pytest.raises(NotFound) as err:
                call()
            assert err.value.status_code == 404
        with pytest.raises(InvalidInput):
            jobs.submit_raceline(track, params={"raceline": {"nope": 1}})
    finally:
        jobs.shutdown()


def test_a_run_whose_plant_cannot_be_built_fails_with_the_reason(store, track, make_manager, tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    m = make_manager()
    run = m.start(track, "mujoco", True, 1, robot_model=str(bad))
    got = m.wait(run["id"], 60)
    assert got["status"] == "failed"
    assert got["error"] and "\n" not in got["error"].strip()
    assert store.get_laps(run["id"]) == []


def test_raceline_job_reports_progress_and_saves_the_raceline(store):
    t = store.create_track("L-copy", TRACK)["id"]
    jobs = JobManager(store)
    try:
        job_id = jobs.submit_raceline(t)
        seen = []
        deadline = time.monotonic() + 60
        while True:
            job = jobs.get(job_id)
            seen.append((job["status"], job["progress"]))
            if job["status"] in ("done", "failed") or time.monotonic() > deadline:
                break
            time.sleep(0.002)
    finally:
        jobs.shutdown()
    assert job["status"] == "done", job["error"]
    progress = [p for _, p in seen]
    assert progress == sorted(progress)  # never goes back
    assert any(s == "running" and 0.0 < p < 1.0 for s, p in seen), seen[:20]
    assert job["progress"] == 1.0 and job["error"] is None
    stored = store.get_raceline(t)
    assert stored is not None and stored["id"] == job["result"]["raceline_id"]
    assert stored["lap_time_s"] == pytest.approx(job["result"]["lap_time_s"])
    assert 5.0 < job["result"]["lap_time_s"] < 12.0
    assert raceline_from_dict(stored["data"]).lap_time_s == pytest.approx(stored["lap_time_s"])


@pytest.mark.slow
def test_a_run_computes_the_missing_raceline_and_one_for_its_own_vmax(store, make_manager):
    t = store.create_track("L-fresh", TRACK)["id"]
    assert store.get_raceline(t) is None
    m = make_manager()
    done = m.wait(m.start(t, "bicycle", True, 1)["id"], 120)
    assert done["status"] == "completed", done["error"]
    stored = store.get_raceline(t)
    assert stored is not None
    assert done["summary"]["raceline_lap_time_s"] == pytest.approx(stored["lap_time_s"])
    # A stored raceline planned for another v_max is not reused: the run plans its own.
    slow = m.wait(m.start(t, "bicycle", True, 1, v_max=2.0)["id"], 120)
    assert slow["status"] == "completed", slow["error"]
    again = store.get_raceline(t)
    assert again["data"]["params"]["bounds"]["v_max"] == 2.0
    assert max(again["data"]["v"]) <= 2.0 + 1e-6 and again["lap_time_s"] > stored["lap_time_s"]


def test_live_hub_delivers_samples_then_the_final_to_an_async_subscriber():
    hub = LiveHub()

    async def consume():
        sub = hub.subscribe(7)
        other = hub.subscribe(8)

        def produce():
            for i in range(50):
                hub.publish(7, {"type": "sample", "run_id": 7, "i": i})
                hub.publish(8, {"type": "sample", "run_id": 8, "i": i})
                if i % 10 == 0:
                    time.sleep(0.01)  # let the consumer wait on an empty buffer now and then
            hub.publish_final(7, "completed")

        threading.Thread(target=produce).start()
        got = [msg async for msg in sub]  # ends after the final message
        other.close()
        return got

    got = asyncio.run(asyncio.wait_for(consume(), 30))
    assert [msg["i"] for msg in got[:-1]] == list(range(50))
    assert got[-1] == {"type": "final", "run_id": 7, "status": "completed", "error": None}
    # Subscribing after the end gets the final at once.
    late = hub.subscribe(7)
    assert late.get_sync(timeout=10)["type"] == "final" and late.get_nowait() is None and late.ended


def test_a_slow_subscriber_drops_old_messages_and_never_blocks_the_run():
    hub = LiveHub()
    sub = hub.subscribe(1, maxlen=10)
    for i in range(10_000):  # returns at all: a full buffer never blocks the publisher (the rate: `rollrace bench micro`)
        hub.publish(1, {"type": "sample", "run_id": 1, "i": i})
    hub.publish_final(1, "stopped")
    msgs = drain(sub)
    assert len(msgs) == 10 and sub.dropped == 10_001 - 10
    assert [msg["i"] for msg in msgs[:-1]] == list(range(10_000 - 9, 10_000))  # the newest ones
    assert msgs[-1]["type"] == "final"


def test_construction_aborts_runs_left_running_by_a_dead_process_and_keeps_their_laps(store, track, make_manager):
    # What a killed server leaves behind: a running run with one committed lap.
    old = store.create_run(track, "bicycle", True, 3, 3.0, 0, to_dict(Params()), "test")["id"]
    store.set_run_status(old, "running")
    n = 5
    samples = {c: [0.02 * i for i in range(n)] for c in SAMPLE_COLUMNS}
    store.add_lap(old, {"lap": 1, "time_s": 7.9}, samples)
    m = make_manager()
    assert m.aborted_stale == 1
    got = store.get_run(old)
    assert got["status"] == "aborted" and got["error"]
    assert [lap["lap"] for lap in store.get_laps(old)] == [1]
    assert len(store.get_samples(old, lap=1)["t"]) == n
    # A live subscriber to that run learns at once that it has ended.
    msg = m.subscribe(old).get_sync(timeout=10)
    assert msg == {"type": "final", "run_id": old, "status": "aborted", "error": got["error"]}


# --- run processes: supervision, e-stop first, the bounded queue, heartbeats -------------------

LOCKER = """
import sqlite3, sys, time
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute("BEGIN IMMEDIATE")  # the write lock (WAL: readers go on)
c.execute("UPDATE tracks SET name = name")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
c.execute("ROLLBACK")
"""


def hold_sqlite_write_lock(db_path: str, seconds: float):
    """Another process holding the database's write lock for `seconds`; returns it once it holds it."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", LOCKER, db_path, str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.mark.slow
def test_sigkill_of_a_run_process_fails_the_run_and_keeps_its_laps(store, track, make_manager):
    import os
    import signal

    m = make_manager()
    rid = m.start(track, "bicycle", True, 20)["id"]
    wait_until(lambda: len(store.get_laps(rid)) >= 1, 60, "the first lap")
    h = m.processes()[rid]
    os.kill(h.pid, signal.SIGKILL)
    t0 = time.monotonic()
    wait_until(lambda: store.get_run(rid)["status"] in TERMINAL, 30, "the killed run to end")
    seen_s = time.monotonic() - t0
    got = store.get_run(rid)
    assert got["status"] == "failed" and got["error"] == "run process died (killed by SIGKILL)"
    laps = store.get_laps(rid)
    assert len(laps) >= 1 and [lp["lap"] for lp in laps] == list(range(1, len(laps) + 1))
    assert len(store.get_samples(rid, lap=1, columns=["t"])["t"]) > 300
    assert seen_s < 10.0  # bounds a hang (detection is one supervisor poll, 0.1 s)
    assert rid not in m.processes() and m.active_ids() == []
    # The worker lives on: the next run runs.
    assert m.wait(m.start(track, "bicycle", False, 1)["id"], 60)["status"] == "completed"


@pytest.mark.realtime
def test_estop_stops_every_run_process_while_another_process_holds_the_write_lock(store, track, make_manager):
    m = make_manager(max_concurrent_runs=2)
    a = m.start(track, "bicycle", True, 20)["id"]  # lockstep: a lap every second, written by the writer
    b = m.start(track, "bicycle", False, 20, realtime=True)["id"]
    c = m.start(track, "bicycle", True, 1)["id"]  # queued
    wait_until(lambda: phase(m, a) == "driving" and phase(m, b) == "driving", 60, "two runs driving")
    procs = m.processes()
    assert set(procs) == {a, b}
    locker = hold_sqlite_write_lock(store.url.database, 10.0)
    try:
        stopped = m.estop(wait_s=0)
        wait_until(lambda: not any(h.is_alive() for h in procs.values()), 8, "the run processes to end")
        assert locker.poll() is None, "the lock was released before the processes stopped"
        assert sorted(stopped) == sorted([a, b, c])
        # The supervisors note the ends on their own threads (no lock, no database): soon, not at once.
        wait_until(lambda: m.active_ids() == [], 5, "no active run left")
    finally:
        locker.wait(30)
    # The records are written once the lock is gone: every run stopped by the e-stop.
    wait_terminal(store, [a, b, c], 60)
    runs = {r: store.get_run(r) for r in (a, b, c)}
    assert {r: x["status"] for r, x in runs.items()} == {a: "stopped", b: "stopped", c: "stopped"}
    assert all("e-stop" in x["error"] for x in runs.values())
    assert runs[c]["started_at"] is None
    assert all(t.is_alive() for t in m.threads())


@pytest.mark.realtime
def test_the_queue_is_bounded(store, track, tmp_path):
    from server.errors import TooBusy

    m = RunManager(store, Settings(max_concurrent_runs=1, max_queued_runs=1, data_dir=str(tmp_path)))
    try:
        a = m.start(track, "bicycle", True, 5, realtime=True)["id"]
        wait_until(lambda: phase(m, a) in ("preparing", "driving"), 30, "the first run to start")
        b = m.start(track, "bicycle", True, 1)["id"]
        with pytest.raises(TooBusy) as err:
            m.start(track, "bicycle", True, 1)
        assert err.value.status_code == 429 and "queued" in err.value.message
        assert len(store.list_runs()) == 2  # the refused one is not recorded
        m.stop(b)
        m.start(track, "bicycle", True, 1)  # room again
    finally:
        m.shutdown()
    assert m.processes() == {}


@pytest.mark.realtime
def test_thirty_concurrent_starts_fill_the_queue_exactly(store, track, tmp_path):
    """A run was neither reserved nor queued between its insert and its place in the queue: 30
    concurrent starts against a limit of 8 once accepted 14."""
    from concurrent.futures import ThreadPoolExecutor

    from server.errors import TooBusy

    m = RunManager(store, Settings(max_concurrent_runs=1, max_queued_runs=8, data_dir=str(tmp_path)))
    try:
        first = m.start(track, "bicycle", True, 5, realtime=True)["id"]  # holds the only worker
        wait_until(lambda: phase(m, first) in ("preparing", "driving"), 30, "the first run to start")

        def start(_):
            try:
                return m.start(track, "bicycle", True, 1)["id"]
            except TooBusy:
                return None

        with ThreadPoolExecutor(30) as pool:
            got = list(pool.map(start, range(30)))
        accepted = [r for r in got if r is not None]
        assert len(accepted) == 8 and got.count(None) == 22, got
        assert len(store.list_runs()) == 9  # the refused ones are not recorded
    finally:
        m.shutdown()


@pytest.mark.realtime
def test_a_second_manager_on_the_same_database_spares_the_live_runs_of_the_first(store, track, tmp_path):
    from server.db.store import Store

    # The first beats every 0.2 s; the second calls an owner dead after 1.5 s without a beat.
    m1 = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path), heartbeat_s=0.2))
    try:
        live = m1.start(track, "bicycle", True, 5, realtime=True)["id"]
        queued = m1.start(track, "bicycle", True, 1)["id"]
        wait_until(lambda: store.get_run(live)["status"] == "running", 30, "the run to start")
        time.sleep(3.0)  # older than the time-out: only the heartbeats since the start keep it
        # A dead owner's run next to them, heartbeat long gone.
        dead = store.create_run(track, "bicycle", True, 3, 3.0, 0, to_dict(Params()), "test")["id"]
        store.set_run_status(dead, "running")
        with Store(f"sqlite:///{store.url.database}") as other:
            m2 = RunManager(other, Settings(max_concurrent_runs=1, data_dir=str(tmp_path), heartbeat_timeout_s=1.5))
            try:
                assert m2.aborted_stale == 1
                assert store.get_run(dead)["status"] == "aborted"
                assert store.get_run(live)["status"] == "running" and store.get_run(queued)["status"] == "queued"
            finally:
                m2.shutdown()
        assert phase(m1, live) == "driving"
    finally:
        m1.shutdown()
    assert store.get_run(live)["status"] == "stopped"


def test_a_run_whose_heartbeat_is_too_old_is_stale(store, track):
    rid = store.create_run(track, "bicycle", True, 3, 3.0, 0, to_dict(Params()), "test")["id"]
    store.set_run_status(rid, "running")
    assert store.heartbeat([rid]) == 1
    assert store.abort_stale_runs(heartbeat_timeout_s=30.0) == 0  # a fresh beat: spared
    time.sleep(0.05)
    assert store.abort_stale_runs(heartbeat_timeout_s=0.01) == 1  # the same beat, now too old
    assert store.get_run(rid)["status"] == "aborted" and store.heartbeat([rid]) == 0


def test_health_is_ok_with_the_database_and_every_thread(store, make_manager):
    m = make_manager()
    h = m.health()
    assert h["status"] == "ok" and h["reason"] is None and h["db"]["ok"] and h["db"]["dialect"] == "sqlite"


@pytest.mark.realtime
def test_shutdown_reaps_every_run_process(store, track, tmp_path):
    m = RunManager(store, Settings(max_concurrent_runs=2, data_dir=str(tmp_path)))
    ids = [m.start(track, "bicycle", True, 20, realtime=True)["id"] for _ in range(2)]
    wait_until(lambda: all(phase(m, i) == "driving" for i in ids), 60, "two runs driving")
    procs = list(m.processes().values())
    pids = [h.pid for h in procs]
    m.shutdown()
    assert m.processes() == {} and not any(h.is_alive() for h in procs)
    import os

    for pid in pids:  # reaped: no zombie left behind
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    assert [store.get_run(i)["status"] for i in ids] == ["stopped", "stopped"]


@pytest.mark.realtime
def test_live_samples_carry_the_loops_timing_and_the_stored_ones_do_not(store, track, make_manager):
    m = make_manager()
    sub = m.live.subscribe(None, maxlen=100_000)
    run = m.start(track, "bicycle", True, 1, realtime=True)
    live = []
    deadline = time.monotonic() + 60
    while len(live) < 30 and time.monotonic() < deadline:
        msg = sub.get_sync(timeout=1)
        if msg and msg.get("type") == "sample" and msg.get("run_id") == run["id"]:
            live.append(msg["sample"])
    m.stop(run["id"], wait_s=0)
    wait_terminal(store, [run["id"]])
    assert len(live) >= 30
    assert all({"lateness_ms", "plan_age_ms", "deadline_misses"} <= set(s) for s in live)
    late = [s["lateness_ms"] for s in live if s["lateness_ms"] is not None]
    assert late and min(late) >= 0.0  # realtime: measured, never negative
    stored = store.get_samples(run["id"])
    assert "lateness_ms" not in stored and len(stored["t"]) >= 30
    summary = store.get_run(run["id"])["summary"]
    assert set(summary["timing"]) == {"lateness_ms", "plan_age_ms", "deadline_misses"}
