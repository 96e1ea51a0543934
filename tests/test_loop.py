"""The closed loop on the bicycle plant: rates, latency, determinism, timing, the L-track acceptance runs."""

import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest

from controller.loop import RunLoop, run_laps
from controller.mpc.solver import MPC, MPCSolution
from controller.mpc.worker import MPCWorker
from controller.params import Params, ParamsError, with_overrides
from controller.plants.base import PlantError
from controller.plants.bicycle import BicyclePlant
from controller.telemetry import SAMPLE_COLUMNS

P = Params()


@pytest.fixture(scope="module")
def mpcs():
    return {True: MPC(P, roll=True), False: MPC(P, roll=False)}


def test_telemetry_is_at_50_hz_and_laps_are_segmented(l_track, l_raceline, mpcs):
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, mpc=mpcs[True])
    t = res.samples["t"]
    assert np.allclose(np.diff(t)[:-1], 1.0 / P.rates.policy_hz)
    assert res.status == "completed" and len(res.laps) == 1
    assert res.samples["progress_m"][-1] >= l_track.length_m
    # 10 Hz MPC: one solve per 0.1 s of simulated time
    assert res.summary["solves"] == pytest.approx(res.summary["sim_time_s"] * P.rates.mpc_hz, abs=2)
    for col in ("ltr", "a_y", "theta", "cte", "lean_target", "solve_ms"):
        assert np.all(np.isfinite(res.samples[col])), col


@pytest.mark.slow
def test_a_standing_start_begins_at_rest_and_level_and_still_laps(l_track, l_raceline, mpcs):
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, mpc=mpcs[True], start="standing")
    s = res.samples
    assert s["v"][0] == 0.0 and s["psi_dot"][0] == 0.0 and s["theta"][0] == 0.0
    assert s["v"][0] < 0.1 * l_raceline.v[0]  # the flying start is at the raceline's speed
    assert res.status == "completed" and len(res.laps) == 1
    flying = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, mpc=mpcs[True])
    assert flying.samples["v"][0] == pytest.approx(l_raceline.v[0], abs=0.05)
    assert res.laps[0].time_s > flying.laps[0].time_s  # it had to get up to speed
    with pytest.raises(ValueError, match="start must be one of flying, standing"):
        RunLoop(l_track, l_raceline, BicyclePlant(P), P, start="rolling")


@pytest.mark.slow
def test_an_out_lap_comes_first_untimed_and_the_metrics_leave_it_out(l_track, l_raceline, mpcs):
    """laps.out_lap: one lap more is driven; on_lap reports it as lap 0, the result's laps and
    summary are the timed laps only, and a standing start's acceleration is in no mean."""
    p = with_overrides(P, {"laps": {"out_lap": True, "start": "standing"}})
    seen = []
    res = run_laps(l_track, l_raceline, BicyclePlant(p), p, roll=True, laps=1, mpc=mpcs[True], on_lap=seen.append)
    assert res.status == "completed" and [lap.lap for lap in seen] == [0, 1]
    assert [lap.lap for lap in res.laps] == [1] and res.laps[0].t_start == seen[0].t_end
    assert res.summary["out_laps"] == 1 and res.summary["start"] == "standing"
    assert res.summary["completed_laps"] == 1
    s = res.samples
    assert s["v"][0] == 0.0 and s["progress_m"][-1] >= 2 * l_track.length_m
    timed = slice(res.laps[0].i_start, res.laps[0].i_end)
    assert res.summary["mean_speed_mps"] == pytest.approx(float(np.mean(s["v"][timed])))
    assert res.summary["mean_speed_mps"] > float(np.mean(s["v"][:seen[0].i_end]))  # the out-lap started at rest
    with pytest.raises(ParamsError, match="laps.start' must be one of flying, standing"):
        with_overrides(P, {"laps": {"start": "rolling"}})


@pytest.mark.slow
def test_latency_compensation_plans_from_the_state_the_plan_will_meet(l_track, l_raceline):
    """mpc.predict_s = the plant's latency: every plan starts from the measured state predicted
    0.05 s ahead and is timed from then, so it drives from its own start time on."""
    p = with_overrides(P, {"mpc": {"predict_s": P.plant.latency_s}})
    plans, ages = [], []
    res = run_laps(l_track, l_raceline, BicyclePlant(p), p, roll=True, laps=1, on_plan=plans.append,
                   on_timing=lambda tm: ages.append(tm["plan_age_ms"]))
    assert res.status == "completed"
    # asked at the MPC's 10 Hz ticks, timed predict_s later
    assert all(abs((pl.t - p.mpc.predict_s) / p.mpc.dt - round((pl.t - p.mpc.predict_s) / p.mpc.dt)) < 1e-6
               for pl in plans)
    # a plan drives from its start time on: its age is never negative, and under one MPC period
    assert min(a for a in ages if a is not None) >= -1e-6
    assert max(a for a in ages if a is not None) < 1e3 * p.mpc.dt + 1e-6
    plain = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1)
    assert res.laps[0].time_s == pytest.approx(plain.laps[0].time_s, rel=0.03)


def test_lockstep_runs_are_deterministic(l_track, l_raceline, mpcs):
    noisy = with_overrides(P, {"plant": {"noise_std": 0.05, "mocap_noise_std": 0.002}})
    a = run_laps(l_track, l_raceline, BicyclePlant(noisy, seed=3), noisy, roll=True, laps=1, seed=3, mpc=mpcs[True],
                 max_time_s=4.0)
    b = run_laps(l_track, l_raceline, BicyclePlant(noisy, seed=3), noisy, roll=True, laps=1, seed=3, mpc=mpcs[True],
                 max_time_s=4.0)
    for col in ("x", "y", "v", "ltr"):
        assert np.array_equal(a.samples[col], b.samples[col]), col


def test_latency_delays_the_first_command(l_track, l_raceline, mpcs):
    slow = with_overrides(P, {"plant": {"latency_s": 0.2}})
    res = run_laps(l_track, l_raceline, BicyclePlant(slow), slow, roll=True, laps=1, mpc=mpcs[True], max_time_s=0.5)
    s = res.samples
    before = s["t"] < 0.2 - 1e-9
    assert np.all(s["m_psi_cmd"][before] == 0.0)
    assert np.any(s["m_psi_cmd"][~before] != 0.0)


def test_stop_event_ends_the_run(l_track, l_raceline, mpcs):
    import threading

    stop = threading.Event()
    calls = []

    def on_sample(row):
        calls.append(row["t"])
        if row["t"] >= 1.0:
            stop.set()

    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=5, mpc=mpcs[True], stop=stop, on_sample=on_sample)
    assert res.status == "stopped"
    assert res.summary["sim_time_s"] < 1.1
    assert calls and calls[-1] >= 1.0


@pytest.mark.parametrize("roll", [True, False], ids=["roll_on", "roll_off"])
@pytest.mark.slow
def test_l_track_ten_laps(l_track, l_raceline, mpcs, roll):
    """The acceptance runs of the core issue (deadline misses are measured in `make bench`)."""
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=roll, laps=10, mpc=mpcs[roll])
    s = res.summary
    assert res.status == "completed"
    assert s["completed_laps"] == 10
    assert s["rollovers"] == 0
    assert s["solve_failures"] == 0
    assert s["peak_abs_cte_m"] < 0.5 * l_track.width_m
    if roll:
        assert s["off_tracks"] == 0
        assert abs(s["mean_lap_time_s"] / l_raceline.lap_time_s - 1) < 0.10
    else:
        # The paper's LTR term still acts with M_theta = 0: the MPC trades speed for it. (It
        # also runs ~0.1 m over the right edge after the right-hand turn once a lap.)
        assert s["mean_lap_time_s"] > l_raceline.lap_time_s


def test_lean_source_theta_star_leans_to_the_predicted_states_ltr_zero_angle():
    from controller.lowlevel.command import body_command

    z = np.array([0, 0, 0, 1.0, -0.3, 0, 2.0, 0])
    u = np.zeros(3)
    assert body_command(u, z, roll=True, lean_source="predicted").lean_target == -0.3
    assert body_command(u, z, roll=True).lean_target == pytest.approx(-np.arctan(2.0 / 9.81))  # the default
    assert body_command(u, z, roll=True, lean_source="theta_star").lean_target == pytest.approx(-np.arctan(2.0 / 9.81))
    assert body_command(u, z, roll=False, lean_source="theta_star").lean_target == 0.0
    with pytest.raises(ValueError, match="unknown lean source"):
        body_command(u, z, roll=True, lean_source="guess")


def test_interpolated_targets_move_smoothly_where_step_targets_jump(l_track, l_raceline, mpcs):
    """plant.targets: the low level's lean/speed/yaw-rate targets between the plan's nodes."""
    jumps = {}
    for mode in ("step", "interpolated"):
        # the plan's own roll trajectory, so the jumps measured are the targets' (not theta*'s)
        p = with_overrides(P, {"plant": {"targets": mode, "lean_source": "predicted"}})
        res = run_laps(l_track, l_raceline, BicyclePlant(p), p, roll=True, laps=1, mpc=mpcs[True], max_time_s=4.0)
        lean = res.samples["lean_target"][res.samples["t"] > 0.5]
        jumps[mode] = np.abs(np.diff(lean))
    # at 50 Hz a step target holds between node crossings and plan arrivals (each 0.1 s, offset
    # by the latency), then jumps
    assert np.mean(jumps["step"] == 0.0) > 0.4 and np.mean(jumps["interpolated"] == 0.0) < 0.1
    assert np.max(jumps["interpolated"]) < 0.5 * np.max(jumps["step"])
    # One rule: the params refuse an unknown mode when they are built, before any loop sees it.
    with pytest.raises(ParamsError, match="plant.targets"):
        with_overrides(P, {"plant": {"targets": "cubic"}})


def test_on_plan_reports_each_new_plan_at_the_mpc_rate(l_track, l_raceline, mpcs):
    plans = []
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, mpc=mpcs[True], max_time_s=2.0,
                   on_plan=plans.append)
    assert len(plans) == res.summary["solves"] == pytest.approx(2.0 * P.rates.mpc_hz, abs=2)
    assert all(p.Z.shape == (P.mpc.n + 1, 8) for p in plans)
    assert [p.seq for p in plans] == sorted({p.seq for p in plans})


# --- the loop's phases, one at a time (a fixed-plan MPC where a real solve adds nothing) -----



class FixedMPC:
    """Answers every request with the same inputs and the measured state held (solve_ms as set)."""

    def __init__(self, solve_ms=1.0, u=(0.5, 0.2, 0.1)):
        self.solve_ms, self.u, self.requests = solve_ms, np.asarray(u), []

    def reset(self):
        pass

    def solve(self, z0, ref, u_prev=None):
        self.requests.append((np.array(z0), np.array(ref), np.array(u_prev)))
        n = P.mpc.n
        U = np.tile(self.u, (n, 1)) + np.arange(n)[:, None]  # row j says which j it is
        return MPCSolution(U=U, Z=np.tile(z0, (n + 1, 1)), ok=True, status="ok", solve_ms=self.solve_ms, iterations=1)


class EndRunBicycle(BicyclePlant):
    """Our bicycle plant, remembering end_run (what commands damping on the robot plant)."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.end_runs = 0

    def end_run(self):
        self.end_runs += 1


def _loop(l_track, l_raceline, params=P, mpc=None, plant=None, **kw):
    plant = plant or BicyclePlant(params)
    return RunLoop(l_track, l_raceline, plant, params, mpc=mpc or FixedMPC(), **kw)


def test_run_laps_is_the_loop_object_with_the_same_arguments():
    import inspect

    loop_args = list(inspect.signature(RunLoop.__init__).parameters)[1:]
    assert list(inspect.signature(run_laps).parameters) == loop_args


def test_sense_adds_mocap_noise_to_the_pose_only(l_track, l_raceline):
    noisy = with_overrides(P, {"plant": {"mocap_noise_std": 0.01}})
    loop = _loop(l_track, l_raceline, noisy)
    loop.sense()
    d = loop.mocap - loop.plant.state
    assert np.all(d[[0, 1, 2]] != 0.0) and np.all(d[3:] == 0.0)
    clean = _loop(l_track, l_raceline)
    clean.sense()
    assert np.array_equal(clean.mocap, clean.plant.state)


def test_plan_in_lockstep_solves_from_the_mocap_state_before_returning(l_track, l_raceline):
    mpc = FixedMPC()
    loop = _loop(l_track, l_raceline, mpc=mpc)
    loop.u_now = np.array([0.1, 0.2, 0.3])
    with MPCWorker(mpc, 0.1) as loop.worker:
        loop.plan(0.0)
        assert len(mpc.requests) == 1 and loop.worker.latest().seq == 1
    z, ref, u_prev = mpc.requests[0]
    assert np.array_equal(z, loop.mocap) and ref.shape == (4, P.mpc.n + 1)
    assert np.array_equal(u_prev, [0.1, 0.2, 0.3])  # the rate term's u_{k-1}: the command sent last


def test_publish_holds_a_plan_for_the_latency_and_reports_it_once(l_track, l_raceline):
    plans = []
    slow = with_overrides(P, {"plant": {"latency_s": 0.04}})
    mpc = FixedMPC()
    loop = _loop(l_track, l_raceline, slow, mpc=mpc, on_plan=plans.append)
    with MPCWorker(mpc, 0.1) as loop.worker:
        loop.plan(0.0)
        loop.publish(0.0)
        loop.publish(0.02)
        assert loop.active is None and len(plans) == 1 and loop.last_solve_ms == 1.0
        loop.publish(0.04)
        assert loop.active is plans[0]


@pytest.mark.parametrize("model, solve_ms, wait_s", [
    ("none", 250.0, 0.0),  # the default: the wall-clock solve time never reaches simulated time
    ("measured", 250.0, 0.3),  # deadline 0.1 s: 3 MPC periods
    ("measured", 90.0, 0.0),  # within the deadline: the latency alone
    ("fixed", 1.0, 0.3),  # solve_time_s 0.25, whatever the solve took
])
def test_publish_in_lockstep_waits_for_the_solve_as_the_solve_time_model_says(l_track, l_raceline, model, solve_ms,
                                                                               wait_s):
    params = with_overrides(P, {"plant": {"solve_time_model": model,
                                          "solve_time_s": 0.25 if model == "fixed" else 0.0}})
    mpc = FixedMPC(solve_ms=solve_ms)
    loop = _loop(l_track, l_raceline, params, mpc=mpc)
    with MPCWorker(mpc, P.mpc.solver.deadline_s) as loop.worker:
        loop.plan(0.0)
        loop.publish(0.0)
        assert loop.worker.stats.deadline_misses == (solve_ms > 100.0)  # counted whatever the model
    (due, plan), = loop.pending
    assert due == pytest.approx(wait_s + P.plant.latency_s)
    loop.publish(due - 0.002)
    assert loop.active is None
    loop.publish(due)
    assert loop.active is plan


def test_act_holds_the_start_until_a_plan_drives_then_sends_the_plans_input_for_now(l_track, l_raceline):
    mpc = FixedMPC()
    loop = _loop(l_track, l_raceline, mpc=mpc)
    start_cmd = loop.cmd
    loop.act(0.0)
    assert loop.target is start_cmd  # the bicycle's low level passes the command through
    with MPCWorker(mpc, 0.1) as loop.worker:
        loop.plan(0.0)
        loop.active = loop.worker.latest()
    loop.act(0.25)  # node j = 2 of a plan from t = 0
    assert np.array_equal(loop.u_now, mpc.u + 2)
    assert loop.cmd.a_x == loop.u_now[0] and loop.target is loop.cmd


def test_follow_progress_unwraps_laps_and_reports_leaving_the_track_once(l_track, l_raceline):
    loop = _loop(l_track, l_raceline)
    p0 = loop.progress
    loop.follow_progress(0.0)
    assert loop.progress == pytest.approx(p0, abs=0.05) and loop.events == []
    z = loop.plant.state
    z[1] += 2.0 * l_track.width_m  # well past an edge, sideways
    loop.plant.reset(z)
    loop.follow_progress(0.02)
    loop.follow_progress(0.04)
    assert [e["kind"] for e in loop.events] == ["off_track"]


def test_record_samples_and_reports_the_lap_that_completes(l_track, l_raceline):
    laps, rows = [], []
    loop = _loop(l_track, l_raceline, laps=1, on_lap=laps.append, on_sample=rows.append)
    loop.act(0.0)
    assert loop.record(0.0) is False
    loop.progress = l_track.length_m + 0.01
    assert loop.record(0.02) is True
    assert len(rows) == 2 and loop.recorder.cols["t"] == [0.0, 0.02]
    assert [lp.lap for lp in laps] == [1] and loop.laps_done == 1


def test_step_plant_ends_on_rollover_timeout_and_a_lost_link(l_track, l_raceline):
    loop = _loop(l_track, l_raceline, max_time_s=0.004)
    loop.act(0.0)
    assert loop.step_plant() is None and loop.clock.tick == 1
    assert loop.step_plant() is None
    assert loop.step_plant() == "timeout"

    class Lost(BicyclePlant):
        def step(self, target, dt):
            raise PlantError("no answer from the robot for 0.5 s")

    lost = _loop(l_track, l_raceline, plant=Lost(P))
    lost.act(0.0)
    assert lost.step_plant() == "link_lost" and lost.clock.tick == 0
    assert lost.events[-1] == {"t": 0.0, "kind": "link_lost", "detail": "no answer from the robot for 0.5 s"}

    over = _loop(l_track, l_raceline)
    over.act(0.0)
    over.plant.rolled_over = True
    assert over.step_plant() == "rollover"


def test_tick_is_the_phases_at_their_rates(l_track, l_raceline):
    mpc = FixedMPC()
    loop = _loop(l_track, l_raceline, mpc=mpc)
    with MPCWorker(mpc, 0.1) as loop.worker:
        for _ in range(100):  # 0.2 s at 500 Hz
            assert loop.tick() is None
    assert len(mpc.requests) == 2  # 10 Hz
    assert len(loop.recorder.cols["t"]) == 10  # 50 Hz


class CrashingMPC:
    """The real MPC, whose solve raises after `after` solves (a solver bug mid-run)."""

    def __init__(self, mpc, after):
        self.mpc, self.after, self.calls = mpc, after, 0

    def reset(self):
        self.mpc.reset()

    def solve(self, *args, **kw):
        self.calls += 1
        if self.calls > self.after:
            raise FloatingPointError("overflow in the QP data\nsecond line")
        return self.mpc.solve(*args, **kw)


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_crashed_mpc_thread_fails_the_run_at_once_and_the_plant_gets_end_run(l_track, l_raceline, mpcs, clock):
    plant = EndRunBicycle(P)
    res = run_laps(l_track, l_raceline, plant, P, roll=True, laps=1, clock=clock, mpc=CrashingMPC(mpcs[True], 3),
                   max_time_s=5.0)
    assert res.status == "failed" and res.summary["status"] == "failed"
    reason = "MPC thread crashed: FloatingPointError: overflow in the QP data"
    assert [e["detail"] for e in res.events if e["kind"] == "solver_crashed"] == [reason]
    assert plant.end_runs == 1
    # Realtime primes the solver once before its clock (RunLoop.prime): that is call 1 of 4.
    assert res.summary["solves"] == (3 if clock == "lockstep" else 2)
    # the 4th call crashed: lockstep stops on it (t = 0.3 s), realtime on the next tick(s)
    if clock == "lockstep":
        assert res.summary["sim_time_s"] == pytest.approx(0.3)
    else:
        assert 0.2 <= res.summary["sim_time_s"] < 1.0


# --- timing you can see, and lockstep runs the machine cannot change ------------------------


@pytest.mark.realtime
def test_a_realtime_run_reports_tick_lateness_plan_age_and_misses(l_track, l_raceline, mpcs):
    rows, timings = [], []
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, clock="realtime", mpc=mpcs[True],
                   max_time_s=2.0, on_sample=rows.append, on_timing=timings.append)
    assert res.status == "timeout"
    timing = res.summary["timing"]
    assert set(timing) == {"lateness_ms", "plan_age_ms", "deadline_misses"}
    assert timing["deadline_misses"] == res.summary["deadline_misses"] >= 0
    for key in ("lateness_ms", "plan_age_ms"):
        st = timing[key]
        assert set(st) == {"p50", "p99", "max"}
        assert st["p50"] <= st["p99"] <= st["max"], key
    # A plan drives no sooner than the latency after its state (and a tick is never early).
    assert timing["plan_age_ms"]["p50"] >= 1e3 * P.plant.latency_s - 1e-6
    assert timing["lateness_ms"]["max"] >= 0.0
    # Live: one timing per sample, just before it, apart from the stored row's fixed columns.
    assert len(timings) == len(rows) and [tm["t"] for tm in timings] == [r["t"] for r in rows]
    assert all(set(r) == set(SAMPLE_COLUMNS) for r in rows)
    assert all(tm["lateness_ms"] is not None for tm in timings)
    ages = [tm["plan_age_ms"] for tm in timings if tm["plan_age_ms"] is not None]
    assert ages and min(ages) >= 1e3 * P.plant.latency_s - 1e-6
    assert timings[-1]["deadline_misses"] == timing["deadline_misses"]


class SleepyMPC:
    """The real MPC, whose solves `slow` also sleep `sleep_s` (a machine that stalls the solver)."""

    def __init__(self, mpc, slow=(3, 5), sleep_s=0.15):
        self.mpc, self.slow, self.sleep_s, self.calls = mpc, slow, sleep_s, 0

    def reset(self):
        self.mpc.reset()
        self.calls = 0

    def solve(self, *args, **kw):
        self.calls += 1
        t0 = time.perf_counter()
        if self.calls in self.slow:
            time.sleep(self.sleep_s)
        sol = self.mpc.solve(*args, **kw)
        return dataclasses.replace(sol, solve_ms=1e3 * (time.perf_counter() - t0))


def test_lockstep_samples_do_not_depend_on_the_machine(l_track, l_raceline, mpcs):
    noisy = with_overrides(P, {"plant": {"noise_std": 0.05, "mocap_noise_std": 0.002}})

    def run(params=noisy, mpc=mpcs[True]):
        return run_laps(l_track, l_raceline, BicyclePlant(params, seed=3), params, roll=True, laps=1, seed=3,
                        mpc=mpc, max_time_s=3.0)

    def same(a, b):
        cols = [c for c in a.samples if c != "solve_ms"]  # the one column that is wall-clock time
        assert set(a.samples) == set(b.samples)
        return all(np.array_equal(a.samples[c], b.samples[c]) for c in cols)

    base = run()
    assert base.summary["timing"]["lateness_ms"] == {"p50": None, "p99": None, "max": None}  # no wall clock
    age = base.summary["timing"]["plan_age_ms"]  # simulated: from the latency to one MPC period more
    assert 1e3 * P.plant.latency_s - 1e-6 <= age["p50"] <= age["max"] < 1e3 * (P.plant.latency_s + P.mpc.dt)
    assert same(base, run())
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        loaded = run()
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait()
    assert same(base, loaded)
    # Two solves far past the deadline: counted and reported, and (by default) nothing else.
    stalled = run(mpc=SleepyMPC(mpcs[True]))
    assert stalled.summary["deadline_misses"] == stalled.summary["timing"]["deadline_misses"] == 2
    assert sorted(stalled.solve_ms)[-2] > 1e3 * P.mpc.solver.deadline_s
    assert same(base, stalled)
    # The wall-clock rule, kept as a parameter: the stalled plans act late and the run changes.
    measured = with_overrides(noisy, {"plant": {"solve_time_model": "measured"}})
    assert not same(base, run(measured, SleepyMPC(mpcs[True])))


@pytest.mark.realtime
def test_a_realtime_run_primes_the_solver_before_its_clock_and_lockstep_does_not(l_track, l_raceline):
    mpc = MPC(P, roll=True)
    rt = RunLoop(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, clock="realtime", mpc=mpc)
    assert mpc._w is None  # reset: the first solve would be a cold one
    rt.prime()
    assert mpc._w is not None  # warm before the clock starts
    ls = RunLoop(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, max_time_s=0.2, mpc=mpc)
    assert mpc._w is None  # lockstep resets it and never primes
    res = ls.run()
    assert res.summary["solves"] >= 1
