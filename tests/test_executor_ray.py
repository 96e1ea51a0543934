"""server.services.executor_ray: runs as Ray actors. Without a cluster: the setting, the lazy
import (the default executors never load Ray), the actor's mailbox. Against a real Ray head on
loopback (tests/ray_executor_driver.py, in a network namespace of its own): a lockstep lap's
messages are a run process's, stop and e-stop end realtime runs (the plant gets end_run), a
killed actor's worker is a death with Ray's reason, and a server with ROLLRACE_EXECUTOR=ray
drives a lap into its database and e-stops a realtime run."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from server.settings import Settings
from support import loopback_namespace_missing, run_in_loopback_namespace

ROOT = Path(__file__).resolve().parents[1]
ray = pytest.importorskip("ray")


def test_the_setting_and_make_executor_pick_ray_without_starting_it(monkeypatch):
    from server.services.executor import make_executor
    from server.services.executor_ray import RayExecutor

    monkeypatch.setenv("ROLLRACE_EXECUTOR", "Ray")
    monkeypatch.setenv("ROLLRACE_RAY_ADDRESS", "10.0.0.1:6379")
    s = Settings()
    assert (s.executor, s.ray_address) == ("ray", "10.0.0.1:6379")
    ex = make_executor(s.executor, s)
    assert isinstance(ex, RayExecutor) and ex.address == "10.0.0.1:6379"
    assert not ray.is_initialized()  # nothing connects before the first run starts


def test_the_default_executors_never_import_ray():
    code = ("import sys\nfrom server.services.executor import make_executor\nmake_executor('local')\n"
            "make_executor('thread')\nimport server.services.run_manager\nprint('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_mailbox_reads_as_a_pipe_with_back_pressure_and_answers_a_lost_take_again():
    from server.services.executor_ray import _Mailbox

    box = _Mailbox(maxlen=2)
    assert box.take(0, 0.01, 10) == ([], False)
    box.send({"n": 1})
    box.send({"n": 2})
    sent = threading.Event()
    threading.Thread(target=lambda: (box.send({"n": 3}), sent.set()), daemon=True).start()
    assert not sent.wait(0.1)  # full: the run's sender waits, as on a full pipe
    assert box.take(0, 0, 1) == ([(1, {"n": 1})], False)
    assert box.take(0, 0, 1) == ([(1, {"n": 1})], False)  # that answer was lost: the same again
    assert not sent.wait(0.1)  # nothing acknowledged yet, no room
    assert box.take(1, 0, 1) == ([(2, {"n": 2})], False)  # 1 acknowledged: room for 3
    assert sent.wait(5)
    box.close()
    assert box.take(2, 0, 10) == ([(3, {"n": 3})], True)  # the rest, then the end
    assert box.take(3, 0, 10) == ([], True)
    box2 = _Mailbox()
    box2.abandon()
    with pytest.raises(OSError):  # nobody reads: a broken pipe to the run (it stops)
        box2.send({"n": 1})


_UNAVAILABLE = ray.exceptions.ActorUnavailableError(
    "The actor is temporarily unavailable: RpcError: RPC error: recvmsg:Connection reset by peer rpc_code: 14", None)
_NODE_DIED = ray.exceptions.RayActorError(None, "The actor died because its node has died. Node Id: 4f2a")
_WORKER_DIED = ray.exceptions.RayActorError(
    None, "The actor died unexpectedly before finishing this task. The worker process has died (SIGKILL)")


@pytest.mark.parametrize("exc, node_alive, cause", [
    (_NODE_DIED, None, "its node is gone"),  # Ray's words alone
    (_NODE_DIED, False, "its node is gone"),
    (_UNAVAILABLE, False, "its node is gone"),  # noticed as an RPC reset: the cluster says which
    (ray.exceptions.ActorDiedError(), False, "its node is gone"),
    (ray.exceptions.NodeDiedError("node 4f2a"), None, "its node is gone"),
    (_WORKER_DIED, True, "its worker process died"),
    (_WORKER_DIED, None, "its worker process died"),
    (ray.exceptions.ActorDiedError(), True, "its worker process died"),
    (ray.exceptions.RayActorError(None, "The actor was killed by ray.kill()"), True, "it was killed (ray.kill)"),
    (_UNAVAILABLE, None, "it ended without its result"),  # neither the cluster nor Ray says which
])
def test_a_death_is_told_in_our_words_then_rays(exc, node_alive, cause):
    from server.services.executor_ray import death_words

    words = death_words(exc, node_alive)
    assert words.startswith(f"Ray actor died: {cause} (Ray: {type(exc).__name__}: "), words
    assert " ".join(str(exc).split())[:80] in words and "\n" not in words


# ------------------------------------------------------------------ a real Ray head on loopback
@pytest.fixture(scope="module")
def report(tmp_path_factory):
    why = loopback_namespace_missing()
    if why:
        pytest.skip(why)
    data = run_in_loopback_namespace("ray_executor_driver.py", tmp_path_factory.mktemp("ray_executor"), 300)
    latency = {"estop_ms": [{k: round(e[k], 2) for k in ("call_ms", "reach_ms", "end_run_ms", "end_ms", "seen_ms")}
                            for e in data["estops"]],
               "stop_ms": {k: round(data["stop"][k], 2) for k in ("call_ms", "end_run_ms", "end_ms", "seen_ms")},
               "local_estop_ms": [{k: round(e[k], 2) for k in ("call_ms", "end_run_ms", "seen_ms")}
                                  for e in data["local_estops"]],
               "server_estop_response_ms": round(data["server"]["estop_response_ms"], 1)}
    print("ray executor e-stop latency:", json.dumps(latency))  # for the README and `rollrace bench`
    return data


@pytest.mark.ray
def test_a_lockstep_lap_gives_a_run_process_messages_and_the_in_process_samples(report):
    r = report["lockstep"]
    assert r["kinds"][0] == "driving" and r["kinds"][-1] == "result" and r["kinds"].count("lap") == 1
    assert "samples" in r["kinds"] and "plan" in r["kinds"] and "tail" in r["kinds"]
    assert r["result"]["status"] == "completed" and r["result"]["n_laps"] == 1 and r["result"]["live_dropped"] == 0
    assert r["differs"] == [] and r["n_samples"] > 300  # the reference run's telemetry, bit for bit
    assert r["lap_row"]["time_s"] == pytest.approx(r["ref_lap_time_s"], abs=1e-12)
    assert r["live_t_is_stored_t"]  # the live view saw every sample, in order
    assert (r["joined"], r["exitcode"], r["alive"]) == (True, 0, False)


@pytest.mark.parametrize("which", ["stop", "estop"])
@pytest.mark.ray
def test_stop_and_estop_end_a_realtime_run_and_the_plant_gets_end_run(report, which):
    for r in [report["stop"]] if which == "stop" else report["estops"] + report["local_estops"]:
        assert r["result"]["type"] == "result" and r["result"]["status"] == "stopped", r["result"]
        assert r["result"]["summary"]["completed_laps"] == 0
        assert (r["joined"], r["exitcode"], r["alive"]) == (True, 0, False)
        assert r["end_run_ms"] is not None and r["end_run_ms"] <= r.get("end_ms", r["seen_ms"])  # damped first
        if which == "estop" and "end_ms" in r:  # an actor's (a run process stamps nothing)
            assert r["reach_ms"] is not None  # the actor got it (how fast: printed, never asserted)


@pytest.mark.ray
def test_a_killed_actor_is_a_death_with_the_reason(report):
    r = report["kill"]
    assert r["before"] > 0 and "result" not in r["after"]
    assert (r["joined"], r["alive"]) == (True, False) and r["exitcode"] not in (None, 0)
    assert r["end_reason"].startswith("Ray actor died: its worker process died (Ray: "), r["end_reason"]


@pytest.mark.ray
def test_a_dead_node_is_the_death_of_its_run_with_the_reason(report):
    r = report["node"]
    assert r["before"] > 0 and "result" not in r["after"]
    assert (r["joined"], r["alive"]) == (True, False) and r["exitcode"] not in (None, 0)
    # Ray words a node's death as "node has died" or as an RPC reset, by when the driver noticed: ours
    # come from the cluster's view of the node, and only a node's death reads so.
    assert r["end_reason"].startswith("Ray actor died: its node is gone (Ray: "), r["end_reason"]


@pytest.mark.ray
def test_the_server_marks_a_run_whose_actor_died_failed_and_keeps_its_laps(report):
    k = report["server"]["killed_run"]
    assert len(k["pids"]) == 1, k
    assert k["status"] == "failed" and k["error"].startswith("run process died (Ray actor died:"), k
    assert k["laps"] and k["laps"][0] == 1  # committed laps stay


@pytest.mark.ray
def test_the_server_with_the_ray_executor_stores_a_lap_and_estops_a_run(report):
    s = report["server"]
    assert s["ray_connected"]
    assert s["run"]["status"] == "completed" and s["run"]["laps_completed"] == 1, s["run"]
    assert s["api_laps"] == [1] and s["db_laps"] == [1] and s["db_samples"] > 300
    assert s["estop_run"]["id"] in s["estop_stopped"] and s["estop_run"]["status"] == "stopped", s["estop_run"]
    assert s["health"]["status"] == "ok"
