"""The closed loop on the bicycle plant: rates, latency, determinism, the L-track acceptance runs."""

import dataclasses

import numpy as np
import pytest

from controller.loop import run_laps
from controller.mpc import MPC
from controller.params import Params, with_overrides
from controller.plants.bicycle import BicyclePlant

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
    from controller.lowlevel import body_command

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
    bad = dataclasses.replace(P, plant=dataclasses.replace(P.plant, targets="cubic"))  # past the params check
    with pytest.raises(ValueError, match="unknown plant.targets"):
        run_laps(l_track, l_raceline, BicyclePlant(bad), bad, roll=True, laps=1, mpc=mpcs[True], max_time_s=0.5)


def test_on_plan_reports_each_new_plan_at_the_mpc_rate(l_track, l_raceline, mpcs):
    plans = []
    res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=True, laps=1, mpc=mpcs[True], max_time_s=2.0,
                   on_plan=plans.append)
    assert len(plans) == res.summary["solves"] == pytest.approx(2.0 * P.rates.mpc_hz, abs=2)
    assert all(p.Z.shape == (P.mpc.n + 1, 8) for p in plans)
    assert [p.seq for p in plans] == sorted({p.seq for p in plans})
