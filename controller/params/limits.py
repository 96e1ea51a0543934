"""Every numeric parameter's unit and physical range, in one table (LIMITS), and the one checker.

The dataclasses check their own structural rules (v_min < v_max, a choice among words); this
table says, per field, how large or small a value can be before it stops describing a wheeled
robot on a lab floor or before our numerics break on it (a 10 s plant step, a 1e-9 m raceline
grid that asks for 130 GiB, a horizon of 100 000 MPC steps). Keys are dotted parameter paths;
a key may end in a `*` pattern (fnmatch) to cover a family of fields of one kind; every numeric
field matches exactly one key (tests/test_param_limits.py holds that). A tuple field's range
applies to each of its elements.

`run` narrows a range for a run (the CLI, the API, studies, jobs): the robot link's settings and
the firmware PD gains, the safety ranges (controller.run_inputs.SAFETY_RANGES is their view).
A test or a tool that builds Params directly may leave a run range (a loaded test machine's link
time-outs), never a physical one.

Sources, as cited in the table: [P] the paper's tables; [U] Unitree's Go2-W facts (URDF, MJCF,
SDK); [M] MuJoCo's documentation; [N] our numerics (step sizes, problem sizes, memory);
[L] the lab: a wheeled quadruped indoors; [D] the range of the paper's randomization table,
widened for studies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, is_dataclass
from fnmatch import fnmatchcase
from typing import Any, Iterator

from controller.params.rules import ParamsError


@dataclass(frozen=True)
class Limit:
    lo: float
    hi: float
    unit: str
    source: str
    run: tuple[float, float] | None = None  # a run's narrower range (a safety range)
    run_why: str = ""


def _l(lo: float, hi: float, unit: str, source: str, run: tuple[float, float] | None = None, run_why: str = "") -> Limit:
    return Limit(float(lo), float(hi), unit, source, run, run_why)


TURN = 2 * math.pi
_KP_RUN = (10.0, 200.0)
_KP_WHY = ("below 10 the legs sag under the 19 kg robot; above 200, 0.12 rad of error saturates the "
           "23.7 N m hip and thigh motors")

LIMITS: dict[str, Limit] = {
    # vehicle: the paper's table; a range a factor >= 10 either side of the Go2-W (system
    # identification fits within a factor 10 of its prior: controller.sysid.fit).
    "vehicle.m": _l(0.1, 500, "kg", "[P][L] the Go2-W is 15-19 kg; 500 kg: no legged robot of a lab"),
    "vehicle.h": _l(0.01, 3, "m", "[P] CG height 0.40 m"),
    "vehicle.w": _l(0.02, 3, "m", "[P] track width 0.55 m"),
    "vehicle.l_f": _l(0.01, 3, "m", "[P] CG to front axle 0.20 m"),
    "vehicle.l_r": _l(0.01, 3, "m", "[P] CG to rear axle 0.30 m"),
    "vehicle.i_x": _l(1e-4, 1000, "kg m^2", "[P] roll inertia 2.5"),
    "vehicle.i_z": _l(1e-4, 1000, "kg m^2", "[P] yaw inertia 2.8"),
    "vehicle.c_af": _l(1, 1e6, "N/rad", "[P] front cornering stiffness 800 (identified up to 8000)"),
    "vehicle.c_ar": _l(1, 1e6, "N/rad", "[P] rear cornering stiffness 750"),
    "vehicle.g": _l(1, 30, "m/s^2", "[L] 9.81 on Earth; the Moon's 1.6 to past Jupiter's 25"),
    "vehicle.robot_width_m": _l(0.01, 3, "m", "[U] Go2-W outer width 0.45 m"),
    "vehicle.v_guard": _l(0.01, 1, "m/s", "[N] below it the slip angles are evaluated at it; above v_min it "
                          "would stiffen the model where the MPC drives"),
    # MPC: the paper's FTOCP; sizes bounded by what a solve can do in its 0.1 s period.
    "mpc.n": _l(2, 100, "steps", "[P][N] 35; 100 steps is a 10 s horizon at 0.1 s, past a lap of the L-track; "
                "the solver's C is generated per n, and its compile time grows fast (n 50: 30 s, 70: 65 s)"),
    "mpc.dt": _l(0.01, 1, "s", "[P][N] 0.1 s; below 0.01 the horizon covers less than a corner"),
    "mpc.bounds.v_min": _l(0.01, 5, "m/s", "[P] 0.30 m/s"),
    "mpc.bounds.v_max": _l(0.02, 20, "m/s", "[P][L] 3.0 m/s; a run takes at most 6 (run_inputs.RUN_LIMITS)"),
    "mpc.bounds.a_x_min": _l(-20, -0.01, "m/s^2", "[P] -2 m/s^2; 20: twice what any tire grip gives"),
    "mpc.bounds.a_x_max": _l(0.01, 20, "m/s^2", "[P] 2 m/s^2"),
    "mpc.bounds.m_theta_max": _l(0, 200, "N m", "[P] 15 N m; 200: the legs' motors together"),
    "mpc.soft.beta_max": _l(0.001, 1.5, "rad", "[P] 0.30 rad; 1.5 rad: sliding sideways"),
    "mpc.soft.psi_dot_max": _l(0.01, 20, "rad/s", "[P] pi/3 rad/s"),
    "mpc.soft.theta_max": _l(0.001, 1.5, "rad", "[P] 0.50 rad; past 1.5 rad the body is on its side"),
    "mpc.weights.*": _l(0, 1e7, "", "[P] stage weights 40-16000; [N] 1e7: the QP's conditioning"),
    "mpc.r.*": _l(0, 1e5, "", "[P] input weights 0.001-0.01"),
    "mpc.r_delta.*": _l(0, 1e5, "", "[P] rate weights 1-3"),
    "mpc.scheme.substeps": _l(1, 16, "", "[N] 1 (exp-rk4); 16 keeps rk4 stable down to 0.3 m/s; the generated "
                              "solver grows with it (64: a compile of over 4 GB)"),
    "mpc.solver.sqp_iters": _l(1, 20, "", "[N] 1: the real-time iteration; a cold start does 4"),
    "mpc.solver.deadline_s": _l(1e-4, 10, "s", "[N] 0.1 s, the MPC period; 10 s: a plan that old is no plan"),
    "mpc.solver.ipopt_max_iter": _l(1, 10000, "", "[N] 200"),
    "mpc.ltr_bound.ltr_max": _l(0, 1, "", "[N] |LTR| <= 1 by definition; 0: no such term"),
    "mpc.ltr_bound.weight": _l(0, 1e7, "", "[N] as the stage weights"),
    "mpc.predict_s": _l(0, 1, "s", "[N] the identified delay, 0.05-0.13 s; 1 s: ten MPC periods"),
    # rates
    "rates.mocap_hz": _l(1, 1000, "Hz", "[P] OptiTrack at 100 Hz"),
    "rates.mpc_hz": _l(0.5, 200, "Hz", "[P] 10 Hz"),
    "rates.policy_hz": _l(1, 1000, "Hz", "[P] 50 Hz"),
    "delivery.*": _l(0.05, 5, "", "[P] identified 0.76-1.05; a gain outside it delivers nothing or explodes"),
    # plants
    "plant.dt": _l(1e-4, 0.02, "s", "[P][N] 0.002 s (the firmware's 500 Hz); at most the 50 Hz low level's "
                   "period; below 1e-4 a lap takes 20x the steps"),
    "plant.latency_s": _l(0, 1, "s", "[L] identified 0.05-0.13 s; 1 s: ten MPC periods"),
    "plant.noise_std": _l(0, 1, "", "[N] relative: 1 is noise as large as the command"),
    "plant.mocap_noise_std": _l(0, 0.1, "m, rad", "[L] OptiTrack's sub-millimetre; 0.1 m is a broken marker set"),
    "plant.rollover_s": _l(0, 10, "s", "[N] 0.2 s"),
    "plant.target_lead_s": _l(0, 1, "s", "[N] 0.05 s"),
    "plant.solve_time_s": _l(0, 10, "s", "[N] as mpc.solver.deadline_s"),
    "plant.suspension.wn": _l(0.1, 200, "rad/s", "[N] 12 rad/s; 200 rad/s is near the 500 Hz step's limit"),
    "plant.suspension.zeta": _l(0, 10, "", "[N] 0.8"),
    "fourwheel.mu": _l(0.01, 3, "", "[D] the paper randomizes 0.3-1.0; rubber on dry concrete <= 1.2"),
    "fourwheel.load_sensitivity": _l(0, 0.3, "", "[L] 0.1-0.2 per doubling of load; above 1/3 a wheel carrying the "
                                     "whole robot would get negative friction"),
    "fourwheel.roll_wn": _l(0.1, 200, "rad/s", "[N] as plant.suspension.wn"),
    "fourwheel.roll_zeta": _l(0, 10, "", "[N] 0.8"),
    "fourwheel.lean_max": _l(0, 1.2, "rad", "[U] the legs' stroke gives 0.37 rad"),
    "fourwheel.skid_factor": _l(0.5, 5, "", "[N] measured 1.5-1.84"),
    "fourwheel.yaw_kp": _l(0, 50, "", "[N] 4; no overshoot up to 8"),
    "fourwheel.speed_kp": _l(0, 50, "", "[N] 0"),
    "fourwheel.wheel_speed_max": _l(1, 200, "rad/s", "[U] 30.1 rad/s"),
    # our Go2-W model: [U] facts, ranges wide enough for a robot of its class
    "go2w.hip_offset_m": _l(0.001, 1, "m", "[U] (0.1934, 0.0465)"),
    "go2w.thigh_offset_y_m": _l(0.001, 0.5, "m", "[U] 0.0955 m"),
    "go2w.thigh_length_m": _l(0.02, 1, "m", "[U] 0.213 m"),
    "go2w.calf_length_m": _l(0.02, 1, "m", "[U] 0.2264 m"),
    "go2w.wheel_offset_y_m": _l(0.001, 0.5, "m", "[U] 0.0504 m"),
    "go2w.wheel_radius_m": _l(0.01, 0.5, "m", "[U] 0.086 m"),
    "go2w.wheel_width_m": _l(0.005, 0.5, "m", "[U] 0.052 m"),
    "go2w.*_range": _l(-TURN, TURN, "rad", "[U] joint ranges within one turn either way"),
    "go2w.*_torque_nm": _l(0.1, 500, "N m", "[U] 15-45.4 N m"),
    "go2w.wheel_speed_max_rad_s": _l(1, 200, "rad/s", "[U] 30.1 rad/s (URDF)",
                                     run=(1.0, 30.1), run_why="the wheel motor's limit (Unitree's Go2-W URDF): "
                                     "a run may only lower it"),
    "go2w.joint_damping": _l(0, 50, "N m s/rad", "[U] 0.1"),
    "go2w.joint_armature": _l(0, 1, "kg m^2", "[U] 0.01"),
    "go2w.joint_frictionloss": _l(0, 50, "N m", "[U] 0.2"),
    "go2w.*_mass_kg": _l(0.001, 100, "kg", "[U] links 0.24-6.9 kg"),
    "go2w.*_com_m": _l(-1, 1, "m", "[U] COMs within 0.15 m of the link frames"),
    "go2w.*_inertia": _l(-10, 10, "kg m^2", "[U] 5e-5 to 0.11 (products of inertia may be negative)"),
    "go2w.trunk_half_size_m": _l(0.001, 2, "m", "[U] (0.188, 0.047, 0.057)"),
    "go2w.head_sphere_m": _l(-2, 2, "m", "[U] (x, y, z, r) near the trunk"),
    "go2w.hip_cylinder_m": _l(0.001, 1, "m", "[U] (0.046, 0.02, 0.08)"),
    "go2w.thigh_radius_m": _l(0.001, 0.5, "m", "[U] 0.017 m"),
    "go2w.calf_radius_m": _l(0.001, 0.5, "m", "[U] 0.012 m"),
    "go2w.calf_collision_length_m": _l(0.001, 1, "m", "[U] 0.18 m"),
    "go2w.imu_pos_m": _l(-1, 1, "m", "[U] in the trunk"),
    "go2w.wheel_friction": _l(0, 5, "", "[M] sliding, torsional, rolling friction"),
    "go2w.wheel_condim": _l(1, 6, "", "[M] condim is 1, 3, 4 or 6"),
    "go2w.impratio": _l(1, 1000, "", "[M] opt.impratio >= 1"),
    "go2w.stance": _l(-TURN, TURN, "rad", "[U] hip, thigh, calf angles"),
    # the MuJoCo plant
    "mujoco.timestep_s": _l(1e-4, 0.005, "s", "[M][N] 0.002 s; below 1e-4 a lap takes 20x the physics; above "
                            "5 ms the soft tires' 0.02 s contact time constant is under-resolved"),
    "mujoco.impratio": _l(0, 1000, "", "[M] 0: the model's"),
    "mujoco.wheel_friction": _l(0, 3, "", "[D] 0.6; 0: the model's"),
    "mujoco.tire_solimp": _l(0, 10, "", "[M] solimp (dmin, dmax, width [m], midpoint, power)"),
    "mujoco.tire_solref": _l(0, 10, "s, -", "[M] solref (time constant [s], damping ratio)"),
    "mujoco.initial_penetration_m": _l(0, 0.02, "m", "[N] 0.5 mm"),
    "mujoco.contact_every": _l(1, 500, "steps", "[N] 5 (100 Hz)"),
    "mujoco.accel_filter_s": _l(0, 2, "s", "[N] 0.04 s"),
    "mujoco.rollover_angle_rad": _l(0.05, math.pi, "rad", "[N] 1 rad"),
    "mujoco.lift_off_n": _l(0, 200, "N", "[N] 1 N; the robot weighs ~190 N"),
    "mujoco.lift_off_s": _l(0, 5, "s", "[N] 0.02 s"),
    "mujoco.lift_off_min_speed": _l(0, 20, "m/s", "[N] 0.3 m/s"),
    "mujoco.wheel_speed_max": _l(0, 200, "rad/s", "[U] 30.1 rad/s; 0: no cap"),
    "mujoco.wheel_torque_knee": _l(0, 200, "rad/s", "[N] 0: full torque to the cap"),
    # the model-based low level: gains and limits, 0 = off
    "model_based.kp_leg": _l(0, 1000, "N m/rad", "[U] 100", run=_KP_RUN, run_why=_KP_WHY),
    "model_based.kp_hip": _l(0, 1000, "N m/rad", "[U] 150", run=_KP_RUN, run_why=_KP_WHY),
    "model_based.kd_leg": _l(0, 100, "N m s/rad", "[U] 10", run=(0.5, 30.0), run_why=(
        "below 0.5 the trunk's heave and pitch ring undamped; above 30 the 500 Hz PD amplifies the measured "
        "speed's noise into torque chatter")),
    "model_based.kd_hip": _l(0, 100, "N m s/rad", "[U] 15", run=(0.5, 30.0), run_why=(
        "below 0.5 the trunk's sway rings undamped; above 30 the 500 Hz PD amplifies the measured speed's noise "
        "into torque chatter")),
    "model_based.kd_wheel": _l(0, 100, "N m s/rad", "[U] 4", run=(0.5, 10.0), run_why=(
        "the wheels' speed loop is this Kd alone: below 0.5 no traction authority; above 10, 1.5 rad/s of error "
        "saturates the 15 N m wheel motor")),
    "model_based.traction_share": _l(0, 10, "", "[N] 1"),
    "model_based.target_filter_s": _l(0, 2, "s", "[N] 0.1 s"),
    "model_based.skid_width_factor": _l(0, 10, "", "[N] 2"),
    "model_based.*_kp": _l(0, 100, "", "[N] 0.5"),
    "model_based.yaw_kp_over": _l(0, 100, "", "[N] 2.5"),
    "model_based.*_ki": _l(0, 100, "1/s", "[N] 1-2"),
    "model_based.v_i_max": _l(0, 10, "m/s", "[N] 0.5 m/s"),
    "model_based.yaw_i_max": _l(0, 20, "rad/s", "[N] 1.5 rad/s"),
    "model_based.roll_i_max": _l(0, 1.5, "rad", "[N] 0.15 rad"),
    "model_based.leg_i_max": _l(0, 3, "rad", "[N] 0.3 rad"),
    "model_based.warp_ki": _l(0, 1, "m/(N s)", "[N] 0.002"),
    "model_based.warp_max": _l(0, 0.2, "m", "[U] 0.03 m of the legs' 0.05 m stroke"),
    "model_based.*_accel_m*": _l(0, 50, "m/s^2", "[N] 0.5-4 m/s^2"),
    "model_based.lean_max": _l(0, 1.2, "rad", "[U] 0.45 rad"),
    "model_based.knee_margin": _l(0, 1, "rad", "[U] 0.05 rad"),
    "model_based.gravity_comp": _l(0, 3, "", "[N] 1: m g / 4 per leg"),
    # the robot link
    "dds.domain": _l(0, 232, "", "[L] the domain ids of the DDS standard port mapping", run=(0, 232),
                     run_why="the domain ids of the DDS standard port mapping"),
    "dds.cmd_every": _l(1, 500, "steps", "[U] 1 (500 Hz)", run=(1, 5), run_why=(
        "the firmware expects 500 Hz; at every 5th step (100 Hz) a command is still fresher than the mocap state")),
    "dds.connect_timeout_s": _l(0.01, 600, "s", "[N] 3 s", run=(0.5, 30.0), run_why=(
        "the robot is only waited for (no command moves it); past 30 s a start that never comes looks like a hang")),
    "dds.state_timeout_s": _l(0.001, 60, "s", "[N] 0.25 s", run=(0.05, 1.0), run_why=(
        "at least 25 LowState and 5 mocap periods, so one late sample is no loss; at most 1 s: 2.6 m driven blind "
        "at the wheels' top speed")),
    "dds.stand_s": _l(0, 60, "s", "[N] 1 s", run=(0.3, 10.0), run_why=(
        "the legs go to the stance in a straight line: 0.3 s keeps a full calf sweep (1.9 rad) under 6.3 rad/s; "
        "past 10 s the start looks stuck")),
    "dds.damping_kd": _l(0, 100, "N m s/rad", "[N] 2", run=(0.5, 10.0), run_why=(
        "below 0.5 the soft stop barely brakes a falling leg; above 10 it locks wheels spinning at 30 rad/s (a skid)")),
    "dds.damping_s": _l(0, 60, "s", "[N] 0.2 s", run=(0.1, 5.0), run_why=(
        "at least 50 damping commands at 500 Hz reach the robot; at most 5 s: a stop or the end of a run waits "
        "that long")),
    "dds.plan_timeout_s": _l(0.01, 60, "s", "[P] the plan comes at 10 Hz", run=(0.15, 1.0), run_why=(
        "at least 1.5 MPC periods, so one late plan is no loss; at most 1 s: 2.6 m driven on an old plan at the "
        "wheels' top speed")),
    "dds.foot_force_min_n": _l(0, 200, "N", "[U] 1 N; the robot weighs ~190 N"),
    # raceline and laps
    "raceline.ds": _l(0.01, 2, "m", "[N] 0.1 m; 0.01 m makes 100 nodes per metre of track (the NLP's size)"),
    "raceline.max_iter": _l(1, 20000, "", "[N] 500"),
    "raceline.tol": _l(1e-12, 1e-1, "", "[N] 1e-6"),
    "laps.ltr_bin_width": _l(0.01, 10, "m/s^2", "[N] 0.2 m/s^2; the report's bins of |a_y|"),
    "laps.ltr_bin_min_samples": _l(1, 1e6, "samples", "[N] 20"),
    # the RL policy's table
    "rl.network.hidden": _l(1, 8192, "units", "[P] (512, 256, 128)"),
    "rl.network.num_envs": _l(1, 1e6, "envs", "[P] 4096"),
    "rl.network.obs_dim": _l(53, 53, "", "[P] the 53-d observation"),
    "rl.network.action_dim": _l(16, 16, "", "[P] the 16 joints"),
    "rl.obs_noise.*_vel": _l(0, 10, "rad/s, m/s", "[P] +-0.1-1.5"),
    "rl.obs_noise.joint_pos": _l(0, 1, "rad", "[P] +-0.01"),
    "rl.rewards.*": _l(-1000, 1000, "", "[P] -12 to 3"),
    "rl.randomization.*_friction": _l(0, 3, "", "[P][D] 0.3-1.0"),
    "rl.randomization.base_mass_offset_kg": _l(-20, 20, "kg", "[P] -1 to 3 kg"),
    "rl.randomization.*_scale": _l(0.01, 10, "", "[P] 0.5-2"),
    "rl.randomization.com_offset_m": _l(-0.5, 0.5, "m", "[P] +-0.05 m"),
    "rl.randomization.impulse_*": _l(-500, 500, "N, N m", "[P] +-10"),
    "rl.randomization.push_velocity_mps": _l(-10, 10, "m/s", "[P] +-0.5 m/s"),
    "rl.randomization.push_interval_s": _l(0.1, 1000, "s", "[P] 10-15 s"),
}


def numeric_fields(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted name, value) of every numeric field of a params object, nested ones included
    (booleans and words are not numbers)."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = prefix + f.name
        if is_dataclass(v):
            yield from numeric_fields(v, name + ".")
        elif isinstance(v, bool) or isinstance(v, str):
            continue
        elif isinstance(v, (int, float)) or (isinstance(v, tuple) and all(isinstance(x, (int, float)) for x in v)):
            yield name, v


def limit_of(name: str) -> Limit | None:
    """The table's entry for a dotted parameter (an exact key first, then the first pattern)."""
    hit = LIMITS.get(name)
    if hit is not None:
        return hit
    for key, lim in LIMITS.items():
        if "*" in key and fnmatchcase(name, key):
            return lim
    return None


def _range_text(lo: float, hi: float, unit: str) -> str:
    u = f" {unit}" if unit else ""
    return f"between {lo:g} and {hi:g}{u}"


def out_of_range(params: Any) -> list[str]:
    """One sentence per numeric parameter outside its physical range (none: [])."""
    bad = []
    for name, v in numeric_fields(params):
        lim = limit_of(name)
        if lim is None:
            continue  # a field the table misses is a test failure, not a user's error
        values = v if isinstance(v, tuple) else (v,)
        if not all(lim.lo <= x <= lim.hi for x in values):  # NaN fails too
            bad.append(f"{name} ({v!r}) must be {_range_text(lim.lo, lim.hi, lim.unit)} ({lim.source})")
    return bad


def out_of_step(params: Any) -> list[str]:
    """The ranges between parameters, one sentence per broken one: the plant step is the loop's
    clock, so MuJoCo's physics step must divide it (a 5 ms physics step under a 2 ms plant step
    ran the robot's time 2.5x faster than the controller's: it rolled over) and no rate may be
    faster than it (a 1 kHz mocap under a 500 Hz step is silently 500 Hz)."""
    if not all(hasattr(params, n) for n in ("plant", "mujoco", "rates")):
        return []
    bad = []
    dt, h = params.plant.dt, params.mujoco.timestep_s
    ratio = dt / h
    if not (ratio >= 1 - 1e-9 and abs(ratio - round(ratio)) <= 1e-6 * ratio):
        bad.append(f"mujoco.timestep_s ({h!r}) must divide plant.dt ({dt!r}) a whole number of times")
    for name in ("mocap_hz", "mpc_hz", "policy_hz"):
        hz = getattr(params.rates, name)
        if hz * dt > 1 + 1e-9:
            bad.append(f"rates.{name} ({hz!r}) must be at most 1 / plant.dt ({1 / dt:g} Hz): the plant step is "
                       "the loop's clock")
    return bad


def check_limits(params: Any) -> Any:
    """`params` if every numeric parameter is inside its physical range and the ranges between
    them hold (out_of_step); else one ParamsError that names each one outside (its value, its
    range and unit, the range's source)."""
    bad = out_of_range(params) + out_of_step(params)
    if bad:
        more = f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""
        raise ParamsError("; ".join(bad[:3]) + more)
    return params


def run_ranges() -> dict[str, tuple[float, float, str, str]]:
    """The ranges a run must keep beyond the physical ones: dotted name -> (lo, hi, unit, why)."""
    return {name: (lim.run[0], lim.run[1], lim.unit, lim.run_why) for name, lim in LIMITS.items() if lim.run}


def table() -> list[dict[str, Any]]:
    """The table as rows (GET /api/limits, `rollrace params limits`, docs/parameters.md)."""
    rows = []
    for key, lim in LIMITS.items():
        row = {"name": key, "min": lim.lo, "max": lim.hi, "unit": lim.unit, "source": lim.source}
        if lim.run:
            row["run_min"], row["run_max"], row["run_why"] = lim.run[0], lim.run[1], lim.run_why
        rows.append(row)
    return rows


def markdown() -> str:
    """The table as the Markdown of docs/parameters.md (`rollrace params limits --markdown`)."""
    lines = ["# Parameters: units and ranges", "",
             "Every numeric parameter has a unit and a physical range: a parameter file, a preset, an API",
             "request or a study point with a value outside it is refused, naming the parameter, its range",
             "and the range's source. The *run* column is the narrower safety range a run must keep (the robot",
             "link and the firmware PD). A `*` covers a family of fields; a list's range holds for each of its",
             "values. The table is `controller/params/limits.py` (`LIMITS`); this page is made from it by",
             "`rollrace params limits --markdown > docs/parameters.md`, and `GET /api/limits` serves it as JSON",
             "(`params`).", "",
             "Sources: [P] the paper's tables; [U] Unitree's Go2-W facts (URDF, MJCF, SDK); [M] MuJoCo's",
             "documentation; [N] our numerics (step sizes, problem sizes, memory); [L] the lab: a wheeled",
             "quadruped indoors; [D] the paper's randomization table, widened for studies.", "",
             "Between parameters: `mujoco.timestep_s` divides `plant.dt` a whole number of times (the plant",
             "step is the loop's clock: a 5 ms physics step under the 2 ms plant step ran the robot's time",
             "2.5x faster than the controller's), and `rates.mocap_hz`, `mpc_hz`, `policy_hz` are at most",
             "1 / `plant.dt`.", "",
             "| parameter | min | max | unit | run | source |", "|---|---|---|---|---|---|"]
    for row in table():
        run = f"{row['run_min']:g} - {row['run_max']:g}" if "run_min" in row else ""
        lines.append(f"| `{row['name']}` | {row['min']:g} | {row['max']:g} | {row['unit']} | {run} | "
                     f"{row['source'].replace('|', '/')} |")
    return "\n".join(lines) + "\n"
