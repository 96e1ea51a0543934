"""Latencies and rates the tests used to assert on the wall clock (they are benchmarks: the
tests now assert the behaviour with time-outs that only bound a hang).

* `bench_stop()`: how long the run manager takes from `stop()` / `estop()` to a terminal status
  in the store (goal: 200 ms), against the store's own status write + read in the same run.
* `bench_scene()`: the live view (webui.scene.LiveScene, server side): seconds from a published
  sample to the robot standing there, and the robot-pose update rate during a real-time run
  (goal: 20 Hz) against the telemetry rate the scene receives in the same window.
* `bench_dds()`: the Go2-W DDS link on loopback (`Go2WSimServer` + `Go2WDDSPlant`): LowState
  inter-arrival gaps against the sim's nominal period and the product's link time-out, and the
  command -> sim delivery time.

* `bench_estop_locked()`: e-stop while another process holds the SQLite write lock: to every
  run process gone (goal 200 ms), against the same e-stop without the lock.

    rollrace bench stop | estop-locked | scene | dds [--json]
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

L_TRACK = Path(__file__).resolve().parents[2] / "tracks" / "l_track.json"
TERMINAL = ("completed", "stopped", "aborted", "failed")
STOP_GOAL_S = 0.2
SCENE_GOAL_HZ = 20.0


def _ms(xs) -> dict:
    a = np.asarray(xs, float) * 1e3
    return {"n": int(a.size), "median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "max_ms": float(a.max())}


def _wait(predicate, timeout: float, what: str, step: float = 0.001) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


def _l_track_store(tmp: str):
    """A SQLite store with the L-track and its (cached) raceline; returns (store, track id, raceline)."""
    from controller.params import Params
    from controller.raceline.cache import cached_raceline
    from controller.raceline.files import raceline_to_dict
    from controller.track.geometry import load_track
    from server.db.store import Store

    raceline = cached_raceline(load_track(L_TRACK), Params(), cache_dir=L_TRACK.parents[1] / "data" / "racelines")
    store = Store(f"sqlite:///{tmp}/bench.db")
    track = store.create_track("L-track", json.loads(L_TRACK.read_text()))
    store.save_raceline(track["id"], raceline_to_dict(raceline), raceline.lap_time_s)
    return store, track["id"], raceline


# --------------------------------------------------------------------------- stop / e-stop


def bench_stop(repeats: int = 3) -> dict:
    from controller.params import Params, to_dict
    from server.services import RunManager
    from server.settings import Settings

    with tempfile.TemporaryDirectory() as tmp:
        store, track, _ = _l_track_store(tmp)
        m = RunManager(store, Settings(max_concurrent_runs=2, data_dir=tmp))
        try:
            # Baseline: what a stop must at least do, write the terminal status and read it back.
            writes = []
            for _ in range(20):
                dummy = store.create_run(track, "bicycle", True, 1, 3.0, 0, to_dict(Params()), "bench")["id"]
                t0 = time.perf_counter()
                store.set_run_status(dummy, "stopped")
                store.get_run(dummy)
                writes.append(time.perf_counter() - t0)

            def live(run_id):
                return m.status(run_id).get("live", {}).get("phase") == "driving"

            stops = []
            for _ in range(repeats):
                rid = m.start(track, "bicycle", True, 5)["id"]  # lockstep: the loop runs flat out
                _wait(lambda: live(rid), 60, "a run driving")
                t0 = time.perf_counter()
                m.stop(rid, wait_s=0)
                _wait(lambda: store.get_run(rid)["status"] in TERMINAL, 30, "the stopped run")
                stops.append(time.perf_counter() - t0)
            estops = []
            for _ in range(repeats):
                a = m.start(track, "bicycle", True, 5)["id"]
                b = m.start(track, "bicycle", False, 1, realtime=True)["id"]
                c = m.start(track, "bicycle", True, 1)["id"]  # queued behind the two
                _wait(lambda: live(a) and live(b), 60, "two runs driving")
                t0 = time.perf_counter()
                m.estop(wait_s=0)
                _wait(lambda: all(store.get_run(r)["status"] in TERMINAL for r in (a, b, c)), 30, "the e-stopped runs")
                estops.append(time.perf_counter() - t0)
        finally:
            m.shutdown()
            store.close()
    base = statistics.median(writes)
    out = {"stop": _ms(stops), "estop": _ms(estops), "store_write_baseline": _ms(writes), "goal_ms": STOP_GOAL_S * 1e3}
    out["stop"]["vs_store_write"] = statistics.median(stops) / base
    out["estop"]["vs_store_write"] = statistics.median(estops) / base
    return out


def format_stop(r: dict) -> str:
    s, e, b = r["stop"], r["estop"], r["store_write_baseline"]
    return (f"stop -> stored terminal status: median {s['median_ms']:.1f} ms, max {s['max_ms']:.1f} ms over {s['n']} runs; "
            f"e-stop of 3 runs (lockstep, real-time, queued): median {e['median_ms']:.1f} ms, max {e['max_ms']:.1f} ms "
            f"(goal <= {r['goal_ms']:.0f} ms)\n"
            f"store status write + read in the same run: median {b['median_ms']:.2f} ms -> stop x{s['vs_store_write']:.1f}, "
            f"e-stop x{e['vs_store_write']:.1f}")


SQLITE_LOCKER = """
import sqlite3, sys, time
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute("BEGIN IMMEDIATE")
c.execute("UPDATE tracks SET name = name")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
c.execute("ROLLBACK")
"""


def bench_estop_locked(repeats: int = 2, lock_s: float = 10.0) -> dict:
    """E-stop while another process holds the SQLite write lock for `lock_s`: seconds from
    `estop()` to every run process gone (goal 200 ms), against the same with no lock (same run);
    also how long `estop()` itself took and whether the lock was still held at the end."""
    import subprocess
    import sys

    from server.services import RunManager
    from server.settings import Settings

    def once(m, track, store, lock: bool) -> dict:
        a = m.start(track, "bicycle", True, 20)["id"]  # lockstep: laps keep coming to the writer
        b = m.start(track, "bicycle", False, 20, realtime=True)["id"]
        c = m.start(track, "bicycle", True, 1)["id"]  # queued behind the two
        _wait(lambda: all(m.status(r).get("live", {}).get("phase") == "driving" for r in (a, b)), 60,
              "two runs driving", 0.01)
        procs = list(m.processes().values())
        locker = None
        if lock:
            locker = subprocess.Popen([sys.executable, "-c", SQLITE_LOCKER, str(store.url.database), str(lock_s)],
                                      stdout=subprocess.PIPE, text=True)
            assert locker.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        m.estop(wait_s=0)
        call = time.perf_counter() - t0
        _wait(lambda: not any(h.is_alive() for h in procs), 30, "the run processes to end", 0.0005)
        gone = time.perf_counter() - t0
        held = locker is not None and locker.poll() is None
        if locker is not None:
            locker.wait(lock_s + 30)
        _wait(lambda: all(store.get_run(r)["status"] in TERMINAL for r in (a, b, c)), lock_s + 60, "the records")
        return {"processes_gone_s": gone, "estop_call_s": call, "lock_still_held": held}

    with tempfile.TemporaryDirectory() as tmp:
        store, track, _ = _l_track_store(tmp)
        m = RunManager(store, Settings(max_concurrent_runs=2, data_dir=tmp))
        try:
            free = [once(m, track, store, False) for _ in range(repeats)]
            locked = [once(m, track, store, True) for _ in range(repeats)]
        finally:
            m.shutdown()
            store.close()
    out = {"locked": _ms([r["processes_gone_s"] for r in locked]), "unlocked": _ms([r["processes_gone_s"] for r in free]),
           "estop_call_locked": _ms([r["estop_call_s"] for r in locked]),
           "lock_held_throughout": all(r["lock_still_held"] for r in locked), "lock_s": lock_s,
           "goal_ms": STOP_GOAL_S * 1e3}
    out["locked_vs_unlocked"] = out["locked"]["median_ms"] / out["unlocked"]["median_ms"]
    return out


def format_estop_locked(r: dict) -> str:
    lk, un, call = r["locked"], r["unlocked"], r["estop_call_locked"]
    return (f"e-stop with the SQLite write lock held {r['lock_s']:.0f} s by another process: every run process gone "
            f"in median {lk['median_ms']:.1f} ms, max {lk['max_ms']:.1f} ms over {lk['n']} (goal <= {r['goal_ms']:.0f} ms; "
            f"lock still held: {r['lock_held_throughout']}), estop() returned in {call['median_ms']:.1f} ms; "
            f"no lock, same run: median {un['median_ms']:.1f} ms (x{r['locked_vs_unlocked']:.2f})")


# --------------------------------------------------------------------------- live scene


def bench_scene(seconds: float = 5.0, follows: int = 20) -> dict:
    from server.services import JobManager, RunManager
    from server.services.reads import Reads
    from server.services.tracks import TrackService
    from server.settings import Settings
    from webui.scene import LiveScene

    token = "bench-token"
    fake_run = 10**6  # a run id the manager never hands out: samples published here
    with tempfile.TemporaryDirectory() as tmp:
        store, track, _ = _l_track_store(tmp)
        manager = RunManager(store, Settings(max_concurrent_runs=2, data_dir=tmp))
        jobs = JobManager(store, manager.racelines)
        sc = LiveScene(Reads(store), TrackService(store), manager, jobs, Settings(operator_token=None),
                       operator_token=token, port=0).start()
        try:
            trunk = sc.server.scene.get_handle_by_name(sc.robot.trunk_name)
            lags = []
            for k in range(follows):  # one sample at a time, each somewhere new
                x, y = 0.5 + 0.1 * k, 0.3
                sample = {"t": 0.02 * k, "x": x, "y": y, "psi": 0.0, "theta": 0.0, "v": 1.0, "a_y": 0.0, "ltr": 0.1,
                          "theta_star": 0.0, "lean_target": 0.0, "solve_ms": 1.0}
                t0 = time.perf_counter()
                manager.live.publish(fake_run, {"type": "sample", "run_id": fake_run, "lap": 1, "sample": sample})
                _wait(lambda: abs(trunk.position[0] - x) < 1e-6 and abs(trunk.position[1] - y) < 1e-6, 30,
                      "the robot at the sample")
                lags.append(time.perf_counter() - t0)
                time.sleep(0.06)  # past the pose throttle: each sample a fresh update
            manager.live.publish_final(fake_run, "completed")

            run = sc.start_run(token, "bicycle", True, 5, realtime=True)
            _wait(lambda: sc.run_id == run["id"] and sc.stats["samples"] > 25, 60, "the run's telemetry", 0.01)
            u0, s0, t0 = sc.robot.updates, sc.stats["samples"], time.perf_counter()
            time.sleep(seconds)
            dt = time.perf_counter() - t0
            pose_rate, sample_rate = (sc.robot.updates - u0) / dt, (sc.stats["samples"] - s0) / dt
            sc.stop_run(token)
        finally:
            sc.stop()
            manager.shutdown()
            jobs.shutdown(wait=True)
            store.close()
    return {"follow": _ms(lags), "pose_updates_per_s": pose_rate, "samples_per_s": sample_rate,
            "pose_vs_samples": pose_rate / sample_rate if sample_rate else float("nan"), "window_s": dt,
            "goal_hz": SCENE_GOAL_HZ}


def format_scene(r: dict) -> str:
    f = r["follow"]
    return (f"live scene: a published sample to the robot there: median {f['median_ms']:.1f} ms, max {f['max_ms']:.1f} ms "
            f"over {f['n']} samples; real-time run: {r['pose_updates_per_s']:.1f} robot pose updates/s "
            f"(goal >= {r['goal_hz']:.0f}) vs {r['samples_per_s']:.1f} telemetry samples/s received in the same "
            f"{r['window_s']:.1f} s (x{r['pose_vs_samples']:.2f})")


# --------------------------------------------------------------------------- DDS link


def bench_dds(seconds: float = 3.0, domain: int = 97) -> dict:
    from controller.link.msgs import lowcmd_from_targets
    from controller.link.plant import Go2WDDSPlant
    from controller.link.sim import Go2WSimServer
    from controller.params import Params, with_overrides

    p = with_overrides(Params(), {"dds": {"domain": domain, "interface": "lo", "stand_s": 0.3,
                                          "connect_timeout_s": 30.0, "state_timeout_s": 30.0}})
    product = Params().dds
    sim = Go2WSimServer(p, domain=domain, interface="lo", start=(0.0, 0.0, 0.0)).start()
    try:
        plant = Go2WDDSPlant(p)
        t0 = time.perf_counter()
        plant.reset()
        reset_s = time.perf_counter() - t0
        # LowState inter-arrival gaps, as the plant sees them (polling every 0.5 ms).
        arrivals, n0 = [], plant.stats["states"]
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            plant._poll()
            if plant.stats["states"] != n0:
                n0 = plant.stats["states"]
                arrivals.append(time.perf_counter())
            time.sleep(0.0005)
        gaps = np.diff(arrivals)
        # command -> sim: send a command, time until the sim's step has taken it
        ll = plant.make_lowlevel(p)
        q, _ = plant.joint_state()
        cmd_lat = []
        for _ in range(50):
            c0 = sim.stats["commands"]
            t0 = time.perf_counter()
            plant._send(lowcmd_from_targets(q[:12], np.zeros(16), ll.kp, ll.kd))
            _wait(lambda: sim.stats["commands"] > c0, 30, "the sim taking the command", 0.0002)
            cmd_lat.append(time.perf_counter() - t0)
            time.sleep(0.005)
        # frozen content: the sim keeps publishing a LowState whose tick no longer changes; time
        # until the plant calls the link lost, at the product's state time-out
        from controller.link.plant import PlantError
        from controller.robot.legs import JointTargets

        plant.params = with_overrides(p, {"dds": {"state_timeout_s": product.state_timeout_s}})
        hold = JointTargets(q_des=q[:12], qd_des=np.zeros(16), kp=ll.kp, kd=ll.kd)
        sim.freeze_tick()
        t0, frozen_s = time.perf_counter(), float("nan")
        while time.perf_counter() - t0 < 30.0:
            try:
                plant.step(hold, p.plant.dt)
            except PlantError:
                frozen_s = time.perf_counter() - t0
                break
            time.sleep(p.plant.dt)
        plant.end_run()
    finally:
        sim.stop()
    nominal = p.plant.dt
    g = _ms(gaps)
    return {"reset_s": reset_s, "lowstate_gap": {**g, "p99_ms": float(np.percentile(gaps, 99) * 1e3)},
            "nominal_period_ms": nominal * 1e3, "gap_median_vs_nominal": g["median_ms"] / (nominal * 1e3),
            "state_timeout_ms": product.state_timeout_s * 1e3,
            "timeout_vs_max_gap": product.state_timeout_s * 1e3 / g["max_ms"], "command_to_sim": _ms(cmd_lat),
            "stand_s": p.dds.stand_s, "frozen_tick_to_link_lost_ms": frozen_s * 1e3}


def format_dds(r: dict) -> str:
    g, c = r["lowstate_gap"], r["command_to_sim"]
    return (f"DDS link (loopback): reset {r['reset_s']:.2f} s (stand {r['stand_s']:.1f} s); LowState gaps median "
            f"{g['median_ms']:.2f} ms (x{r['gap_median_vs_nominal']:.2f} the sim's {r['nominal_period_ms']:.1f} ms period), "
            f"p99 {g['p99_ms']:.2f} ms, max {g['max_ms']:.2f} ms over {g['n']} -> the product's link time-out "
            f"{r['state_timeout_ms']:.0f} ms is x{r['timeout_vs_max_gap']:.1f} the longest gap; command -> sim: median "
            f"{c['median_ms']:.2f} ms, max {c['max_ms']:.2f} ms; frozen LowState tick -> link lost in "
            f"{r['frozen_tick_to_link_lost_ms']:.0f} ms")


# --------------------------------------------------------------------------- small figures


def bench_micro() -> dict:
    """Per-call costs that tests once asserted: a four-wheel plant step (vs the bicycle's,
    goal < 50 us), the track self-intersection check (vs building the track, goal < 200 ms),
    and LiveHub.publish with a full slow subscriber (vs no subscriber)."""
    from controller.lowlevel.command import LowLevelCommand
    from controller.params import Params
    from controller.plants.bicycle import BicyclePlant
    from controller.plants.fourwheel import FourWheelPlant
    from controller.track.check import validate_track
    from controller.track.geometry import track_from_segments
    from server.services import LiveHub

    P = Params()
    z0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0])
    cmd = LowLevelCommand(v_target=1.5, psi_dot_target=1.0)

    def per_step(plant, n=2000):
        plant.reset(z0)
        t0 = time.perf_counter()
        for _ in range(n):
            plant.step(cmd, P.plant.dt)
        return (time.perf_counter() - t0) / n

    bicycle, fourwheel = per_step(BicyclePlant(P)), per_step(FourWheelPlant(P))

    stadium = [[4.0, 0], [np.pi * 2.0, 2.0]] * 2
    t0 = time.perf_counter()
    trk = track_from_segments(stadium, 1.0, ds=0.01)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    validate_track(trk)
    check = time.perf_counter() - t0

    def publish(subscribed: bool, n=10_000):
        hub = LiveHub()
        if subscribed:
            hub.subscribe(1, maxlen=10)
        t0 = time.perf_counter()
        for i in range(n):
            hub.publish(1, {"type": "sample", "run_id": 1, "i": i})
        return n / (time.perf_counter() - t0)

    free, slow = publish(False), publish(True)
    return {"fourwheel_step_us": fourwheel * 1e6, "bicycle_step_us": bicycle * 1e6, "fourwheel_vs_bicycle": fourwheel / bicycle,
            "fourwheel_goal_us": 50.0, "track_points": int(len(trk.s)), "validate_ms": check * 1e3,
            "build_ms": build * 1e3, "validate_vs_build": check / build, "validate_goal_ms": 200.0,
            "publish_per_s_slow_subscriber": slow, "publish_per_s_no_subscriber": free,
            "slow_vs_none": slow / free}


def format_micro(r: dict) -> str:
    return (f"four-wheel plant step {r['fourwheel_step_us']:.1f} us (goal < {r['fourwheel_goal_us']:.0f}) vs bicycle "
            f"{r['bicycle_step_us']:.1f} us (x{r['fourwheel_vs_bicycle']:.1f}); self-intersection check of a "
            f"{r['track_points']}-point track {r['validate_ms']:.1f} ms (goal < {r['validate_goal_ms']:.0f}) vs building it "
            f"{r['build_ms']:.1f} ms (x{r['validate_vs_build']:.2f}); LiveHub.publish with a full slow subscriber "
            f"{r['publish_per_s_slow_subscriber']:.0f}/s vs none {r['publish_per_s_no_subscriber']:.0f}/s "
            f"(x{r['slow_vs_none']:.2f})")

