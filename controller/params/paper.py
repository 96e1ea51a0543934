"""The paper's tables, one frozen dataclass per table: vehicle, MPC (bounds, soft thresholds,
stage and input weights, solver), rates, delivery gains, and the RL policy's table."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from controller.params.rules import RuleError, positive, non_negative, at_least_one, choice, number_field_names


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

    def __post_init__(self) -> None:
        positive(self, "m", "h", "w", "l_f", "l_r", "i_x", "i_z", "c_af", "c_ar", "g", "robot_width_m", "v_guard")
        # "Positive" lets a 1e-9 kg vehicle through, whose accelerations overflow the integrator:
        # a floor well below any wheeled robot this tool races (the Go2-W: 19 kg) refuses it.
        if self.m < 0.1 or min(self.i_x, self.i_z) < 1e-4:
            raise RuleError(f"{{at}}m ({self.m!r} kg) must be at least 0.1 kg and {{at}}i_x, {{at}}i_z "
                             f"({self.i_x!r}, {self.i_z!r}) at least 1e-4 kg m^2")


@dataclass(frozen=True)
class Bounds:
    """Table 'Hard Constraint Bounds'."""

    v_min: float = 0.30
    v_max: float = 3.0
    a_x_min: float = -2.0
    a_x_max: float = 2.0
    m_theta_max: float = 15.0

    def __post_init__(self) -> None:
        positive(self, "v_min")
        if not self.v_max > self.v_min:
            raise RuleError(f"{{at}}v_max ({self.v_max!r}) must exceed {{at}}v_min ({self.v_min!r})")
        if not self.a_x_min < 0 < self.a_x_max:
            raise RuleError(f"{{at}}a_x_min ({self.a_x_min!r}) must be negative and {{at}}a_x_max "
                             f"({self.a_x_max!r}) positive: the robot must be able to brake and to accelerate")
        non_negative(self, "m_theta_max")


@dataclass(frozen=True)
class SoftThresholds:
    """Table 'Soft Constraint Thresholds'."""

    beta_max: float = 0.30
    psi_dot_max: float = math.pi / 3
    theta_max: float = 0.50

    def __post_init__(self) -> None:
        positive(self, "beta_max", "psi_dot_max", "theta_max")


@dataclass(frozen=True)
class LTRBound:
    """Not in the paper: a soft bound on the model's |LTR| (eq. ltr of the predicted a_y = v psi_dot
    and theta), the fair roll-OFF baseline's rollover margin (controller/mpc/roll_off.py)."""

    ltr_max: float = 0.0  # 0 = no such term: the paper's FTOCP
    weight: float = 5000.0  # as the theta bound's

    def __post_init__(self) -> None:
        non_negative(self, "ltr_max", "weight")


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

    def __post_init__(self) -> None:
        non_negative(self, *number_field_names(self))


@dataclass(frozen=True)
class InputWeights:
    """R = diag(r_ax, r_Mpsi, r_Mtheta) (control regularization)."""

    a_x: float = 0.010
    m_psi: float = 0.001
    m_theta: float = 0.001

    def __post_init__(self) -> None:
        non_negative(self, *number_field_names(self))


@dataclass(frozen=True)
class RateWeights:
    """R_Delta = diag(...) (rate smoothing)."""

    a_x: float = 3.0
    m_psi: float = 1.0
    m_theta: float = 1.0

    def __post_init__(self) -> None:
        non_negative(self, *number_field_names(self))


@dataclass(frozen=True)
class ModelScheme:
    """How f_d integrates f over one MPC step (see controller.model.discrete_step).

    "exp-rk4": the stiff linear (beta, psi_dot) pair solved exactly at the step's mid speed,
    RK4 for the rest; stable for every v. "rk4": classic RK4 with `substeps` substeps (stable
    down to about 0.3 m/s with 16).
    """

    name: str = "exp-rk4"
    substeps: int = 1

    def __post_init__(self) -> None:
        choice(self, "mpc.scheme", "name")
        at_least_one(self, "substeps")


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

    def __post_init__(self) -> None:
        at_least_one(self, "sqp_iters", "ipopt_max_iter")
        choice(self, "mpc.solver", "hpipm_mode")
        positive(self, "deadline_s")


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
    # says lateral deviation. false = both sides (see controller.mpc.problem.tb_residuals).
    tb_one_sided: bool = False
    ltr_bound: LTRBound = field(default_factory=LTRBound)
    # Not in the paper: latency compensation. > 0: each solve starts from the measured state
    # predicted this far ahead [s] (the model, under the command now driving) and its plan is
    # timed from then, so u_0 is planned for the state it will meet. Set it to the identified
    # delay (plant.latency_s on the simulators); 0 = the paper's MPC.
    predict_s: float = 0.0

    def __post_init__(self) -> None:
        at_least_one(self, "n")
        positive(self, "dt")
        non_negative(self, "predict_s")


@dataclass(frozen=True)
class Rates:
    """The experimental architecture's rates [Hz]."""

    mocap_hz: float = 100.0
    mpc_hz: float = 10.0
    policy_hz: float = 50.0
    # The firmware PD rate (500 Hz) is the plant's step: plant.dt.

    def __post_init__(self) -> None:
        positive(self, *number_field_names(self))


@dataclass(frozen=True)
class DeliveryGains:
    """Identified command delivery gains (sec. MPC Gain Tuning)."""

    a_x: float = 0.95
    m_psi: float = 0.76
    m_theta: float = 1.05

    def __post_init__(self) -> None:
        positive(self, *number_field_names(self))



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

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            if not lo <= hi:
                raise RuleError(f"{{at}}{f.name} ({lo!r}, {hi!r}) must be a range: low <= high")


@dataclass(frozen=True)
class RLParams:
    """Table 'RL low-level policy parameters'."""

    network: PolicyNetwork = field(default_factory=PolicyNetwork)
    obs_noise: ObservationNoise = field(default_factory=ObservationNoise)
    rewards: RewardWeights = field(default_factory=RewardWeights)
    randomization: Randomization = field(default_factory=Randomization)
