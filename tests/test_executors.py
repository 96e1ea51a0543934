"""server.services.executor: the thread executor (the old in-process design) runs the same
`run_process` as a run process, so a lockstep run gives the same samples on either; stop
works on it; `ROLLRACE_EXECUTOR` picks one; the in-process connection behaves as a pipe."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
from support import wait_until

from server.services import RunManager
from server.services.executor import (LocalProcessExecutor, ThreadExecutor, ThreadRunHandle, make_executor,
                                      queue_pipe)
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
TRACK = json.loads((ROOT / "tracks" / "l_track.json").read_text())
TERMINAL = ("completed", "stopped", "aborted", "failed")


@pytest.fixture
def make_manager(store, tmp_path):
    made: list[RunManager] = []

    def make(executor: str) -> RunManager:
        m = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path), executor=executor))
        made.append(m)
        return m

    yield make
    for m in made:
        m.shutdown()


def test_the_setting_picks_the_executor(monkeypatch):
    assert Settings().executor == "local"
    monkeypatch.setenv("ROLLRACE_EXECUTOR", "Thread")
    assert Settings().executor == "thread"
    monkeypatch.setenv("ROLLRACE_EXECUTOR", "slurm")
    with pytest.raises(ValueError):
        Settings()
    assert isinstance(make_executor("local"), LocalProcessExecutor)
    assert isinstance(make_executor("thread"), ThreadExecutor)
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("slurm")  # "ray": tests/test_executor_ray.py


def test_the_in_process_connection_reads_as_a_pipe():
    reader, writer = queue_pipe(maxlen=2)
    assert reader.poll(0.01) is False
    writer.send({"n": 1})
    writer.send({"n": 2})
    sent = threading.Event()
    t = threading.Thread(target=lambda: (writer.send({"n": 3}), sent.set()), daemon=True)
    t.start()  # the queue is full: the writer waits, as on a full pipe
    assert not sent.wait(0.1)
    assert reader.poll(0) and reader.recv() == {"n": 1}
    assert sent.wait(5)
    writer.close()
    assert [reader.recv(), reader.recv()] == [{"n": 2}, {"n": 3}]  # what was sent, then EOF
    assert reader.poll(0) is True
    with pytest.raises(EOFError):
        reader.recv()
    reader2, writer2 = queue_pipe()
    reader2.close()
    with pytest.raises(OSError):  # the reader is gone: a broken pipe to the run (it stops)
        writer2.send({"n": 1})


def test_a_lockstep_run_gives_the_same_samples_on_a_thread_as_in_a_process(store, track, make_manager):
    runs = {}
    for name in ("thread", "local"):
        m = make_manager(name)
        assert isinstance(m.executor, ThreadExecutor if name == "thread" else LocalProcessExecutor)
        run = m.start(track, "bicycle", True, 1)
        done = m.wait(run["id"], timeout=120)
        assert done["status"] == "completed", done["error"]
        assert done["summary"]["completed_laps"] == 1
        runs[name] = done
        m.shutdown()
    a, b = (store.get_samples(runs[n]["id"]) for n in ("thread", "local"))
    assert set(a) == set(b) and len(a["t"]) > 300
    for col in sorted(set(a) - {"solve_ms"}):
        assert a[col] == b[col], f"column {col} differs between the thread and the process run"
    la, lb = (store.get_laps(runs[n]["id"]) for n in ("thread", "local"))
    assert [x["time_s"] for x in la] == [x["time_s"] for x in lb]


@pytest.mark.realtime
def test_stop_ends_a_run_on_the_thread_executor(store, track, make_manager):
    m = make_manager("thread")
    threads_before = set(threading.enumerate())
    run = m.start(track, "bicycle", True, 20, realtime=True)  # paced to the wall clock: minutes
    wait_until(lambda: m.status(run["id"]).get("live", {}).get("phase") == "driving"
               and m.status(run["id"])["live"]["sim_time_s"] > 0.5, 60, "the run driving")
    h = m.processes()[run["id"]]
    assert isinstance(h, ThreadRunHandle) and h.is_alive()
    t0 = time.monotonic()
    got = m.stop(run["id"], wait_s=10)
    assert got["status"] == "stopped", got["error"]
    assert time.monotonic() - t0 < 10  # bounds a hang only (the latency is `rollrace bench stop`)
    wait_until(lambda: not h.is_alive(), 10, "the run thread to end")
    assert h.exitcode == 0 and run["id"] not in m.processes()
    summary = got["summary"]
    assert summary["status"] == "stopped" and summary["completed_laps"] == 0
    assert set(summary["timing"]) == {"lateness_ms", "plan_age_ms", "deadline_misses"}
    # The run's own threads (its loop, MPC worker, outbox, stop watch) are gone with it.
    wait_until(lambda: not [t for t in set(threading.enumerate()) - threads_before
                            if t.name.startswith(("rollrace-run", "run-outbox", "run-stop-watch"))],
               10, "the run's threads to end")
