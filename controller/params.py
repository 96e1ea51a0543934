"""The paper's parameter tables as frozen, typed objects: the one source of truth.

Every number of the paper's appendix tables lives here exactly once. A run may override any
field from a TOML or JSON file (nested tables named like the dataclass fields); unknown keys
are an error so a typo never silently falls back to a default. `to_dict` gives what a run
records.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any


class ParamsError(ValueError):
    """A parameter file or override that cannot be applied."""


@dataclass(frozen=True)
class VehicleParams:
    """Table 'Vehicle Physical Parameters' plus the robot's outer width (for track margins)."""

    m: float = 15.0  # total mass [kg]
    h: float = 0.40  # CG height [m]
    w: float = 0.55  # wheel track width [m]
    l_f: float = 0.20  # CG to front axle [m]
    l_r: float = 0.30  # CG to rear axle [m]
    i_x: float = 2.5  # roll inertia [kg m^2]
    i_z: float = 2.8  # yaw inertia [kg m^2]
    c_af: float = 800.0  # front cornering stiffness [N/rad]
    c_ar: float = 750.0  # rear cornering stiffness [N/rad]
    g: float = 9.81
    # Not in the paper: outer width of the Go2-W with wheels, used to keep the whole robot
    # inside the track (raceline margin, track validation).
    robot_width_m: float = 0.45
    # The lateral equations divide by v (slip angles, eq. slip). Below this speed they are
    # evaluated at v_guard instead, so a standing start neither divides by zero nor turns
    # infinitely stiff. The MPC never goes there (v >= v_min = 0.3 m/s).
    v_guard: float = 0.1


@dataclass(frozen=True)
class Bounds:
    """Table 'Hard Constraint Bounds'."""

    v_min: float = 0.30
    v_max: float = 3.0
    a_x_min: float = -2.0
    a_x_max: float = 2.0
    m_theta_max: float = 15.0


@dataclass(frozen=True)
class SoftThresholds:
    """Table 'Soft Constraint Thresholds'."""

    beta_max: float = 0.30
    psi_dot_max: float = math.pi / 3
    theta_max: float = 0.50


@dataclass(frozen=True)
class StageWeights:
    """Table 'Stage Cost Weights (w)', one entry per term of eq. (stagecost), in order."""

    psi: float = 300.0
    v: float = 40.0
    p: float = 2000.0
    beta: float = 200.0
    psi_dot: float = 2000.0
    tb: float = 16000.0
    theta_star: float = 50.0
    theta: float = 5000.0


@dataclass(frozen=True)
class InputWeights:
    """R = diag(r_ax, r_Mpsi, r_Mtheta) (control regularization)."""

    a_x: float = 0.010
    m_psi: float = 0.001
    m_theta: float = 0.001


@dataclass(frozen=True)
class RateWeights:
    """R_Delta = diag(...) (rate smoothing)."""

    a_x: float = 3.0
    m_psi: float = 1.0
    m_theta: float = 1.0


@dataclass(frozen=True)
class ModelScheme:
    """How f_d integrates f over one MPC step (see controller.model.discrete_step).

    "exp-rk4": the stiff linear (beta, psi_dot) pair solved exactly at the step's mid speed,
    RK4 for the rest; stable for every v. "rk4": classic RK4 with `substeps` substeps (stable
    down to about 0.3 m/s with 16).
    """

    name: str = "exp-rk4"
    substeps: int = 1


@dataclass(frozen=True)
class SolverParams:
    """How the MPC solves its FTOCP (not in the paper; the paper gives the problem only)."""

    # Gauss-Newton SQP iterations per warm solve: 1 is the real-time iteration; 2 tracked
    # no better in closed loop on the L-track and doubles the time (cold starts do 4x).
    sqp_iters: int = 1
    qp_solver: str = "hpipm"
    hpipm_mode: str = "speed"  # speed | balance | robust
    deadline_s: float = 0.1  # a solve slower than this is a miss; the previous plan is kept
    # Soft (max(0, .)^2) terms are smoothed as ((r + sqrt(r^2 + eps^2)) / 2)^2 in the IPOPT
    # baseline only, where second derivatives must exist.
    ipopt_max_iter: int = 200


@dataclass(frozen=True)
class MPCParams:
    """Tables 'MPC Solver Parameters', bounds, soft thresholds, weights, R, R_Delta."""

    n: int = 35
    dt: float = 0.10
    bounds: Bounds = field(default_factory=Bounds)
    soft: SoftThresholds = field(default_factory=SoftThresholds)
    weights: StageWeights = field(default_factory=StageWeights)
    r: InputWeights = field(default_factory=InputWeights)
    r_delta: RateWeights = field(default_factory=RateWeights)
    scheme: ModelScheme = field(default_factory=ModelScheme)
    solver: SolverParams = field(default_factory=SolverParams)
    # The paper prints the track-boundary term one-sided (left deviations only); its text
    # says lateral deviation. false = both sides (see controller.mpc_problem.tb_residuals).
    tb_one_sided: bool = False


@dataclass(frozen=True)
class Rates:
    """The experimental architecture's rates [Hz]."""

    mocap_hz: float = 100.0
    mpc_hz: float = 10.0
    policy_hz: float = 50.0
    pd_hz: float = 500.0


@dataclass(frozen=True)
class DeliveryGains:
    """Identified command delivery gains (sec. MPC Gain Tuning)."""

    a_x: float = 0.95
    m_psi: float = 0.76
    m_theta: float = 1.05


@dataclass(frozen=True)
class SuspensionParams:
    """Leg suspension that tracks the low level's lean target (not in the paper).

    A damped second-order response theta_ddot = wn^2 (theta_ref - theta) - 2 zeta wn theta_dot.
    """

    wn: float = 12.0  # [rad/s]
    zeta: float = 0.8


@dataclass(frozen=True)
class PlantParams:
    """Simulation plants' settings (not in the paper)."""

    dt: float = 0.002  # integration step: 500 Hz, the firmware PD rate
    latency_s: float = 0.05  # MPC command to delivery
    roll_model: str = "suspension"  # or "paper"
    noise_std: float = 0.0  # relative noise on the delivered command
    mocap_noise_std: float = 0.0  # position noise of the 100 Hz pose [m] (angles: the same in rad)
    rollover_s: float = 0.2  # |LTR| >= 1 held this long tips the robot over
    # What the legs lean to with roll ON: "theta_star" = the LTR-zero angle -atan(v psi_dot / g)
    # of the MPC's predicted state; "predicted" = the MPC's predicted roll theta_{k+1|k}
    # (DESIGN.md). The predicted roll starts from the measured one, so legs that track it partly
    # track themselves and an over-lean outlives the corner: on the four-wheel plant it gave
    # roll ON a higher mean |LTR| than roll OFF (0.338 vs 0.201; theta*: 0.055), on MuJoCo a
    # lean of -0.39 rad at a corner exit where theta* was -0.08.
    lean_source: str = "theta_star"
    # How a plan becomes the low level's targets (v, psi_dot, theta): "interpolated" = the plan's
    # predicted state target_lead_s ahead of now, linear between its 0.1 s nodes; "step" =
    # z_{k+j+1|k} held over each MPC step (DESIGN.md). Step targets jump at every node and
    # replan (10 Hz): on the MuJoCo robot each jump of the lean target is a jump of leg length
    # that jolts the wheel loads at 10 and 20 Hz (lift-offs at the corners' exits).
    targets: str = "interpolated"
    target_lead_s: float = 0.05  # 0.05 s: the step targets' mean lead
    suspension: SuspensionParams = field(default_factory=SuspensionParams)


@dataclass(frozen=True)
class FourWheelParams:
    """Four-wheel load-transfer plant (controller/plants/fourwheel.py); not in the paper.

    Geometry, mass, inertias and cornering stiffnesses come from `vehicle` (the paper's table).
    """

    mu: float = 0.7  # tire-floor friction coefficient (the paper randomizes 0.3-1.0)
    # Tire load sensitivity k: mu_i = mu (1 - k (N_i - N0) / N0), N0 = m g / 4. Real tires lose
    # friction coefficient as load grows (roughly 10-20 % per doubling of load), so an uneven
    # load distribution costs total grip. 0.15: middle of that range, not identified.
    load_sensitivity: float = 0.15
    # Leg suspension realising the lean target: K = I_x roll_wn^2 + m g h (the spring also
    # carries the inverted-pendulum gravity term), D = 2 roll_zeta roll_wn I_x. 12 rad/s and
    # 0.8 are the bicycle plant's suspension defaults; they give a static outward roll of
    # m a_y h / (I_x wn^2) = 0.033 rad at a_y = 2 m/s^2 (stiff legs, not rigid).
    roll_wn: float = 12.0  # [rad/s]
    roll_zeta: float = 0.8
    # Leg stroke: the lean target is clipped to +-lean_max [rad]. From the Go2-W's legs
    # (go2w table): hip-to-axle 0.350 m at the stance, 0.401 m at the knee limit -0.838 rad,
    # leg planes 2 (0.0465 + 0.0955) = 0.284 m apart; a symmetric stroke of +-0.051 m (mean
    # height kept) rolls the body asin(0.103 / 0.284) = 0.37 rad.
    lean_max: float = 0.37
    # Wheel controller (the plant's own low level, velocity-controlled wheels): surface speeds
    # u_R,L = v_cmd +- (w/2) g_psi (skid_factor psi_dot* + yaw_kp (psi_dot* - psi_dot)),
    # v_cmd = v_ref + speed_kp (v_ref - v), v_ref slewing to v* (g_ax times the MPC's a_x bound).
    # Skid factor chi: (u_R - u_L)/w over the steady yaw rate, measured on this plant (level,
    # open loop): 1.84 at small slip (= 1 + sum C_i x_i^2 / sum C_i y_i^2, linear tires), 1.6 at
    # psi_dot ~ 1 rad/s (the raceline's |psi_dot| <= pi/3), 1.5 once the tires slide.
    skid_factor: float = 1.6
    # Yaw-rate feedback k_r: chi varies 1.5-1.85 with speed, slip and load; k_r = 4 makes the
    # steady yaw rate 4x less sensitive to it, (S + g_psi k_r)/S ~ 3, and leaves
    # g_psi (chi + k_r)/(S + g_psi k_r) ~ 0.9 of psi_dot* (part of the delivery gain is kept).
    # The yaw response is friction-limited (~30-70 ms to 63 %) whatever k_r: no overshoot up to 8.
    yaw_kp: float = 4.0  # [-]: (rad/s of differential) per (rad/s of yaw-rate error), times g_psi
    # Speed feedback k_v (0: off). The body runs at the load-weighted wheel speed, off v_cmd by
    # ~LTR (w/2) Omega in a turn; k_v divides that by 1 + k_v, but the MPC already closes the
    # speed loop at 10 Hz and k_v = 1-3 made no lap faster nor tighter on the L-track.
    speed_kp: float = 0.0
    # Wheel joint speed limit [rad/s]: Unitree's Go2-W URDF (unitree_ros go2w_description,
    # *_foot_joint velocity 30.1) = 2.59 m/s at the 0.086 m radius (go2w.wheel_radius_m).
    wheel_speed_max: float = 30.1


@dataclass(frozen=True)
class Go2WModelParams:
    """Our Go2-W MJCF (controller/plants/go2w_model.py), from the robot's public facts.

    Sources: [U] numbers read off Unitree's compiled Go2-W MuJoCo model (unitree_mujoco,
    BSD-3; reference copy in ../shared/models/unitree_go2w), link inertias rotated into the
    link frame; [S] Unitree's Go2-W SDK / spec (joint order, torque limits); [O] our own
    simulation choices, not facts of the robot. Lengths [m], angles [rad], masses [kg],
    inertias [kg m^2] as (ixx, iyy, izz, ixy, ixz, iyz) of the front-left link about its COM;
    the other legs are mirrored (y -> -y for right legs, hip x -> -x for rear legs).
    """

    # Kinematics [U]: joint-to-joint offsets of the front-left leg.
    hip_offset_m: tuple[float, float] = (0.1934, 0.0465)  # trunk origin -> hip joint (x, y)
    thigh_offset_y_m: float = 0.0955  # hip joint -> thigh joint, outward
    thigh_length_m: float = 0.213  # thigh joint -> calf joint, along the link
    calf_length_m: float = 0.2264  # calf joint -> wheel axle, along the link
    wheel_offset_y_m: float = 0.0504  # wheel axle origin -> tire mid-plane, outward
    wheel_radius_m: float = 0.086  # [U][S]
    wheel_width_m: float = 0.052  # [U] tire width
    # Joint ranges [U] (no limit on the wheels: continuous).
    hip_range: tuple[float, float] = (-1.0472, 1.0472)
    front_thigh_range: tuple[float, float] = (-1.5708, 3.4907)
    rear_thigh_range: tuple[float, float] = (-0.5236, 4.5379)
    calf_range: tuple[float, float] = (-2.7227, -0.83776)
    # Torque limits [S][U] [N m]: the motors' ctrlrange (torque motors, PD runs in our code).
    hip_torque_nm: float = 23.7
    thigh_torque_nm: float = 23.7
    calf_torque_nm: float = 45.43
    wheel_torque_nm: float = 15.0
    # Joint dynamics [U], every joint (wheels too).
    joint_damping: float = 0.1  # [N m s/rad]
    joint_armature: float = 0.01  # [kg m^2]
    joint_frictionloss: float = 0.2  # [N m]
    # Masses, COMs (in the link frame) and inertias [U]; total 19.13 kg.
    trunk_mass_kg: float = 6.921
    trunk_com_m: tuple[float, float, float] = (0.021112, 0.0, -0.005366)
    trunk_inertia: tuple[float, float, float, float, float, float] = (
        0.024480, 0.098077, 0.107000, 0.000122, 0.001485, -0.000031)
    hip_mass_kg: float = 0.678
    hip_com_m: tuple[float, float, float] = (-0.0054, 0.00194, -0.000105)
    hip_inertia: tuple[float, float, float, float, float, float] = (
        0.00048, 0.00088, 0.00060, 0.0, 0.0, 0.0)
    thigh_mass_kg: float = 1.152
    thigh_com_m: tuple[float, float, float] = (-0.00374, -0.0223, -0.0327)
    thigh_inertia: tuple[float, float, float, float, float, float] = (
        0.005842, 0.005798, 0.001030, 0.000087, -0.000289, 0.000808)
    calf_mass_kg: float = 0.241352
    calf_com_m: tuple[float, float, float] = (0.006296, -0.000622, -0.141417)
    calf_inertia: tuple[float, float, float, float, float, float] = (
        0.001464, 0.001490, 0.0000531, 0.0, 0.000006, 0.000012)
    wheel_mass_kg: float = 0.98
    wheel_com_m: tuple[float, float, float] = (0.0, 0.04, 0.0)
    wheel_inertia: tuple[float, float, float, float, float, float] = (
        0.0016, 0.0030, 0.0016, 0.0, 0.0, 0.0)
    # Collision shapes [U sizes, our primitives]: trunk box half sizes, head sphere,
    # hip motor cylinder (radius, half length, outward offset), link capsule radii.
    trunk_half_size_m: tuple[float, float, float] = (0.1881, 0.04675, 0.057)
    head_sphere_m: tuple[float, float, float, float] = (0.29, 0.0, -0.02, 0.05)  # x, y, z, r
    hip_cylinder_m: tuple[float, float, float] = (0.046, 0.02, 0.08)
    thigh_radius_m: float = 0.017
    calf_radius_m: float = 0.012
    calf_collision_length_m: float = 0.18  # the calf capsule stops above the tire
    # Trunk IMU site [U] (x, y, z in the trunk frame).
    imu_pos_m: tuple[float, float, float] = (-0.02557, 0.0, 0.04232)
    # Wheel-floor contact [O]: sliding friction 0.8 as [U]'s foot; condim 3 carries drive and
    # lateral forces; elliptic cone with a high impratio keeps tires from creeping.
    wheel_friction: tuple[float, float, float] = (0.8, 0.02, 0.01)  # sliding, torsion, rolling
    wheel_condim: int = 3
    cone: str = "elliptic"
    impratio: float = 10.0
    self_collision: bool = False  # [O] robot geoms collide with the world only
    stance: tuple[float, float, float] = (0.0, 0.67, -1.3)  # hip, thigh, calf [rad]


@dataclass(frozen=True)
class MujocoParams:
    """MuJoCo Go2-W plant (controller/plants/mujoco_go2w.py)."""

    timestep_s: float = 0.002  # physics step (500 Hz, the firmware PD rate) or finer
    # Contact overrides (0: keep the model's own value).
    impratio: float = 0.0  # friction-to-normal impedance ratio (MuJoCo opt.impratio)
    # Tire sliding friction. Skid steering scrubs every tire at full Coulomb friction whenever
    # the robot yaws; at the models' 0.8 (Unitree's foot) the legs' thigh and hip motors saturate
    # in the L-track's corners (traction limit or not) and the robot folds over. 0.6 is a rubber-on-lab-floor
    # value inside the paper's randomization range (0.3-1.0).
    wheel_friction: float = 0.6  # (0: keep the model's)
    # Tire compliance: MuJoCo's default contact is hard (solimp d0 = 0.9), and skid-steer
    # scrubbing then makes rigid wheels hop (loads jump 0 <-> 3x, seen on ours, Unitree's and a
    # plain 4-wheel box). A soft onset (d0 = 0: impedance grows over the first width m of
    # penetration, like a tire's deflection) keeps all four loaded. soft_tires false: the model's.
    soft_tires: bool = True
    tire_solimp: tuple[float, float, float, float, float] = (0.0, 0.95, 0.01, 0.5, 2.0)
    tire_solref: tuple[float, float] = (0.02, 1.0)  # time constant [s], damping ratio
    initial_penetration_m: float = 0.0005  # reset: tires this far into the floor (contacts act at once)
    contact_every: int = 5  # physics steps between contact checks (events, a_y filter): 100 Hz
    accel_filter_s: float = 0.04  # low-pass time constant of the measured a_y [s]
    rollover_angle_rad: float = 1.0  # |roll| or |pitch| beyond this is a rollover
    lift_off_n: float = 1.0  # a tire below this load is off the floor [N]
    lift_off_s: float = 0.02  # ... for at least this long [s]
    lift_off_min_speed: float = 0.3  # ... while the trunk moves at least this fast [m/s]


@dataclass(frozen=True)
class DDSParams:
    """The link to the Go2-W over DDS (controller/plants/go2w_dds.py) and `rollrace robot-sim`."""

    domain: int = 0  # DDS domain of the robot (the simulator defaults to 1, see robot-sim)
    interface: str = ""  # network interface to bind ("" = cyclonedds' choice; "lo" for a local sim)
    cmd_every: int = 1  # send LowCmd every this many plant steps (1: 500 Hz, as the firmware expects)
    connect_timeout_s: float = 3.0  # reset waits this long for the first LowState and mocap sample
    state_timeout_s: float = 0.25  # no LowState / mocap for this long during a run: the link is lost
    stand_s: float = 1.0  # reset moves the legs from where they are to the stance over this long
    damping_kd: float = 2.0  # end of run: every joint damped with this Kd (Kp 0), a soft stop
    damping_s: float = 0.2  # ... sent for this long
    foot_force_min_n: float = 1.0  # foot_force all below this: the robot reports no wheel loads


@dataclass(frozen=True)
class ModelBasedParams:
    """Model-based low level (controller/lowlevel/model_based.py): joint targets and PD."""

    # Firmware PD gains (eq. PD), per joint kind.
    # Damping: the trunk rides on the legs' PD springs. Laterally (hip springs through the ~0.44 m
    # leg lever, ~775 N/m per leg) Kd 6 left the trunk's sway mode at ~2 Hz with a damping ratio
    # of ~0.26, and skid-steer scrub kept it ringing (measured LTR swinging +-0.25 at 2-3 Hz);
    # 15 gives ~0.65. The thigh and calf get 10 for the same reason in heave and pitch.
    kp_leg: float = 100.0  # thigh and calf [N m/rad]
    kd_leg: float = 10.0  # [N m s/rad]
    kp_hip: float = 150.0  # hip abduction: carries the tires' lateral forces [N m/rad]
    kd_hip: float = 15.0
    kd_wheel: float = 4.0  # [N m s/rad] wheels are velocity-controlled (Kp = 0)
    # Traction limit: a tire's longitudinal force F_x = tau_w / r loads the thigh motor through
    # the leg's lever (axle depth + r), so a wheel torque above tau_thigh_max r / (h + r) asks
    # for a force the leg cannot hold: the thigh saturates and the leg folds (what rolled the
    # roll-OFF robot over at v_max 3). Each wheel's PD torque is capped at this share of that
    # bound, at the leg's measured depth (0: off, the wheel motor's own limit only).
    traction_share: float = 1.0
    # Low-pass time constant on the lean, speed and yaw-rate targets [s] (0: off): what is left
    # of the plan's 10 Hz replan steps (a new plan starts from the measured state) would jolt
    # the leg lengths and wheel loads. 0.1 s: the theta* lean follows the yaw rate at once, and
    # at 0.05 s it lifted a wheel 2-3 times per 10 laps at every v_max >= 2.5 m/s; at 0.1 s none
    # up to 3.5 m/s.
    target_filter_s: float = 0.1
    # Skid steer: v_i = v - psi_dot * k_w * y_i, plus PI trims on measured speed and yaw rate.
    skid_width_factor: float = 2.0  # k_w: effective / kinematic track width
    v_kp: float = 0.5
    v_ki: float = 1.0  # [1/s]
    v_i_max: float = 0.5  # [m/s]
    yaw_kp: float = 0.5
    yaw_kp_over: float = 2.5  # P gain while over-rotating (|psi_dot| > |psi_dot_ref|, same sign)
    yaw_ki: float = 1.0  # [1/s]
    yaw_i_max: float = 1.5  # [rad/s]
    wheel_accel_max: float = 3.0  # rate limit on the speed command [m/s^2]
    grip_accel_max: float = 4.0  # friction circle A: |dv/dt| <= sqrt(A^2 - a_y^2) [m/s^2] (0: off)
    grip_accel_min: float = 0.5  # ... but never below this [m/s^2]
    # Lean: legs' IK at the roll command, PI trim on measured roll.
    roll_kp: float = 0.5
    roll_ki: float = 2.0  # [1/s]
    roll_i_max: float = 0.15  # [rad]
    lean_max: float = 0.45  # [rad] clamp on the roll command
    knee_margin: float = 0.05  # [rad] kept from the calf joint limits
    gravity_comp: float = 1.0  # share of m g / 4 per leg precompensated in the targets (0: off)
    leg_ki: float = 2.0  # integral on the thigh and calf position errors [1/s] (0: off)
    leg_i_max: float = 0.3  # [rad]
    # Warp: diagonal leg-depth offset that balances the lightest wheel of each diagonal (loads
    # estimated from the leg PD torques). 0: off.
    warp_ki: float = 0.002  # [m / (N s)]
    warp_max: float = 0.03  # [m]


@dataclass(frozen=True)
class RacelineParams:
    """Offline minimum-time raceline settings (not in the paper)."""

    ds: float = 0.1  # spatial discretization [m]
    max_iter: int = 500
    tol: float = 1e-6


@dataclass(frozen=True)
class LapParams:
    """Lap metrics settings."""

    ltr_bin_width: float = 0.2  # |a_y| bin width [m/s^2]
    ltr_bin_min_samples: int = 20


@dataclass(frozen=True)
class PolicyNetwork:
    hidden: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    num_envs: int = 4096
    obs_dim: int = 53
    action_dim: int = 16


@dataclass(frozen=True)
class ObservationNoise:
    ang_vel: float = 0.2  # +- rad/s
    lin_vel: float = 0.1  # +- m/s
    joint_pos: float = 0.01  # +- rad
    joint_vel: float = 1.5  # +- rad/s


@dataclass(frozen=True)
class RewardWeights:
    a_x_tracking: float = 3.0
    m_psi_tracking: float = 1.5
    m_theta_tracking: float = 1.5
    upright: float = 1.0
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.05
    leg_torques_l2: float = -2.5e-5
    leg_power: float = -2.0e-5
    diagonal_symmetry: float = -0.05
    action_rate_l2: float = -0.01
    non_foot_contact: float = -12.0
    foot_contact_force: float = -1.5e-4


@dataclass(frozen=True)
class Randomization:
    static_friction: tuple[float, float] = (0.3, 1.0)
    dynamic_friction: tuple[float, float] = (0.3, 0.8)
    base_mass_offset_kg: tuple[float, float] = (-1.0, 3.0)
    other_mass_scale: tuple[float, float] = (0.7, 1.3)
    com_offset_m: tuple[float, float] = (-0.05, 0.05)
    stiffness_scale: tuple[float, float] = (0.5, 2.0)
    damping_scale: tuple[float, float] = (0.5, 2.0)
    impulse_force_n: tuple[float, float] = (-10.0, 10.0)
    impulse_torque_nm: tuple[float, float] = (-10.0, 10.0)
    push_velocity_mps: tuple[float, float] = (-0.5, 0.5)
    push_interval_s: tuple[float, float] = (10.0, 15.0)


@dataclass(frozen=True)
class RLParams:
    """Table 'RL low-level policy parameters'."""

    network: PolicyNetwork = field(default_factory=PolicyNetwork)
    obs_noise: ObservationNoise = field(default_factory=ObservationNoise)
    rewards: RewardWeights = field(default_factory=RewardWeights)
    randomization: Randomization = field(default_factory=Randomization)


@dataclass(frozen=True)
class Params:
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    mpc: MPCParams = field(default_factory=MPCParams)
    rates: Rates = field(default_factory=Rates)
    delivery: DeliveryGains = field(default_factory=DeliveryGains)
    plant: PlantParams = field(default_factory=PlantParams)
    fourwheel: FourWheelParams = field(default_factory=FourWheelParams)
    go2w: Go2WModelParams = field(default_factory=Go2WModelParams)
    mujoco: MujocoParams = field(default_factory=MujocoParams)
    model_based: ModelBasedParams = field(default_factory=ModelBasedParams)
    dds: DDSParams = field(default_factory=DDSParams)
    raceline: RacelineParams = field(default_factory=RacelineParams)
    laps: LapParams = field(default_factory=LapParams)
    rl: RLParams = field(default_factory=RLParams)


def to_dict(obj: Any) -> dict[str, Any]:
    """Nested plain dict (JSON/TOML-ready) of a params object."""
    out = dataclasses.asdict(obj)
    return json.loads(json.dumps(out))  # tuples -> lists, plain floats


def _apply(obj: Any, overrides: dict[str, Any], where: str) -> Any:
    if not isinstance(overrides, dict):
        raise ParamsError(f"{where or 'params'}: expected a table, got {type(overrides).__name__}")
    known = {f.name: f for f in fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in known:
            raise ParamsError(f"unknown parameter '{where + key}' (known: {', '.join(known)})")
        current = getattr(obj, key)
        name = where + key
        if is_dataclass(current):
            changes[key] = _apply(current, value, name + ".")
        else:
            changes[key] = _coerce(current, value, name)
    return replace(obj, **changes)


# Parameters that take one of a few words: an override with another word is refused when read
# (the modules that use them take their lists from here).
CHOICES: dict[str, tuple[str, ...]] = {
    "plant.roll_model": ("suspension", "paper"),
    "plant.lean_source": ("predicted", "theta_star"),
    "plant.targets": ("interpolated", "step"),
}


def _coerce(current: Any, value: Any, name: str) -> Any:
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ParamsError(f"parameter '{name}' must be true or false")
        return value
    if isinstance(current, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"parameter '{name}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamsError(f"parameter '{name}' must be finite")
        if isinstance(current, int) and not isinstance(current, bool):
            if int(value) != value:
                raise ParamsError(f"parameter '{name}' must be an integer")
            return int(value)
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ParamsError(f"parameter '{name}' must be a string")
        if name in CHOICES and value not in CHOICES[name]:
            raise ParamsError(f"parameter '{name}' must be one of {', '.join(CHOICES[name])}, got {value!r}")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(current):
            raise ParamsError(f"parameter '{name}' must be a list of {len(current)} values")
        return tuple(_coerce(c, v, name) for c, v in zip(current, value))
    raise ParamsError(f"parameter '{name}' cannot be overridden")


def with_overrides(params: Params, overrides: dict[str, Any] | None) -> Params:
    """A copy of `params` with the nested `overrides` applied (validated)."""
    if not overrides:
        return params
    return _apply(params, overrides, "")


def load_params(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Params:
    """Defaults, then the TOML/JSON file at `path`, then `overrides`."""
    params = Params()
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise ParamsError(f"cannot read parameter file {p}: {exc.strerror}") from None
        try:
            data = json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ParamsError(f"parameter file {p} is not valid {p.suffix[1:] or 'TOML'}: {exc}") from None
        params = with_overrides(params, data)
    return with_overrides(params, overrides)


def dump_params(params: Params, path: str | Path) -> None:
    p = Path(path)
    data = to_dict(params)
    if p.suffix == ".json":
        p.write_text(json.dumps(data, indent=2))
    else:
        import tomli_w

        p.write_text(tomli_w.dumps(data))
