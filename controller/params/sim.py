"""What the paper does not give and our plants and robot model need: plant settings, the
four-wheel, MuJoCo and DDS plants, our Go2-W model's facts. The low level's settings are in
`lowlevel`, the raceline's and the laps' in `race`."""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.params.rules import RuleError, positive, non_negative, at_least_one, choice, number_field_names

# The Go2-W's wheel joint speed limit [rad/s], the one number behind go2w.wheel_speed_max_rad_s
# (the robot link clamps every wheel speed target to it) and fourwheel.wheel_speed_max (the
# simulated wheels' default): Unitree's Go2-W URDF (unitree_ros go2w_description, *_foot_joint
# velocity 30.1) = 2.59 m/s at the 0.086 m radius (go2w.wheel_radius_m).
GO2W_WHEEL_SPEED_MAX_RAD_S = 30.1


@dataclass(frozen=True)
class SuspensionParams:
    """Leg suspension that tracks the low level's lean target (not in the paper).

    A damped second-order response theta_ddot = wn^2 (theta_ref - theta) - 2 zeta wn theta_dot.
    """

    wn: float = 12.0  # [rad/s]
    zeta: float = 0.8

    def __post_init__(self) -> None:
        positive(self, "wn")
        non_negative(self, "zeta")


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
    # (docs/physics.md). The predicted roll starts from the measured one, so legs that track it partly
    # track themselves and an over-lean outlives the corner: on the four-wheel plant it gave
    # roll ON a higher mean |LTR| than roll OFF (0.338 vs 0.201; theta*: 0.055), on MuJoCo a
    # lean of -0.39 rad at a corner exit where theta* was -0.08.
    lean_source: str = "theta_star"
    # How a plan becomes the low level's targets (v, psi_dot, theta): "interpolated" = the plan's
    # predicted state target_lead_s ahead of now, linear between its 0.1 s nodes; "step" =
    # z_{k+j+1|k} held over each MPC step (docs/physics.md). Step targets jump at every node and
    # replan (10 Hz): on the MuJoCo robot each jump of the lean target is a jump of leg length
    # that jolts the wheel loads at 10 and 20 Hz (lift-offs at the corners' exits).
    targets: str = "interpolated"
    target_lead_s: float = 0.05  # 0.05 s: the step targets' mean lead
    # Lockstep only: how long, in simulated time, a solve is taken to last. "none": a plan acts
    # latency_s after its state, whatever the solve took on this machine (same seed, same run,
    # loaded machine or not); "measured": a solve whose wall-clock time beat
    # mpc.solver.deadline_s acts after the latency alone, a slower one also waits out the MPC
    # periods it overran (the machine's load shows in the run: up to 13 misses a run were seen);
    # "fixed": every solve is taken to last solve_time_s, under the "measured" rule (a
    # repeatable deadline miss: within the deadline it changes nothing). Realtime runs always
    # act on a plan when it is there.
    solve_time_model: str = "none"
    solve_time_s: float = 0.0  # the "fixed" model's solve time [s]
    suspension: SuspensionParams = field(default_factory=SuspensionParams)

    def __post_init__(self) -> None:
        positive(self, "dt")
        non_negative(self, "latency_s", "noise_std", "mocap_noise_std", "rollover_s", "target_lead_s",
                      "solve_time_s")
        for name in ("roll_model", "lean_source", "targets", "solve_time_model"):
            choice(self, "plant", name)
        if self.solve_time_s > 0 and self.solve_time_model != "fixed":
            # a solve time no model reads would be silently ignored
            raise RuleError(f"{{at}}solve_time_s ({self.solve_time_s!r}) applies to solve_time_model 'fixed', "
                             f"not {self.solve_time_model!r}")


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
    # Wheel joint speed limit [rad/s] of the simulated wheels: the Go2-W's own
    # (GO2W_WHEEL_SPEED_MAX_RAD_S, Unitree's URDF); a plant setting of its own so a simulation
    # study may change it without touching the robot link's clamp (go2w.wheel_speed_max_rad_s).
    wheel_speed_max: float = GO2W_WHEEL_SPEED_MAX_RAD_S

    def __post_init__(self) -> None:
        positive(self, "mu", "roll_wn", "skid_factor", "wheel_speed_max")
        non_negative(self, "load_sensitivity", "roll_zeta", "lean_max", "yaw_kp", "speed_kp")


@dataclass(frozen=True)
class Go2WModelParams:
    """Our Go2-W MJCF (controller/robot/mjcf.py), from the robot's public facts.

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
    # Wheel joint speed limit [S] [rad/s]: the robot link clamps every wheel speed target to it.
    wheel_speed_max_rad_s: float = GO2W_WHEEL_SPEED_MAX_RAD_S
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

    def __post_init__(self) -> None:
        positive(self, *(n for n in number_field_names(self) if n.endswith(("_m", "_kg", "_nm", "_rad_s"))))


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
    # Wheel motors' limits, off by default (the numbers of issue 12's tables use none): the
    # MJCF gives the torque (ctrlrange 15 N m, tau_max), neither MJCF a speed; Unitree's URDF
    # says 30.1 rad/s (GO2W_WHEEL_SPEED_MAX_RAD_S). No public torque-speed curve: the knee
    # [rad/s] where motoring torque starts to fall linearly to 0 at the cap is a parameter
    # (0: full torque up to the cap).
    wheel_speed_max: float = 0.0  # [rad/s] 0: no cap; GO2W_WHEEL_SPEED_MAX_RAD_S is the robot's
    wheel_torque_knee: float = 0.0
    # The command delivered at params.delivery's gains (controller/lowlevel/delivery.py), as the
    # robot under-delivers it; off: the low level gets the MPC's command as it is.
    delivery_gains: bool = False

    def __post_init__(self) -> None:
        positive(self, "timestep_s", "rollover_angle_rad")
        non_negative(self, "wheel_speed_max", "wheel_torque_knee")
        if not isinstance(self.delivery_gains, bool):
            raise RuleError(f"parameter '{{at}}delivery_gains' must be true or false, got {self.delivery_gains!r}")
        at_least_one(self, "contact_every")
        non_negative(self, "impratio", "wheel_friction", "initial_penetration_m", "accel_filter_s", "lift_off_n",
                      "lift_off_s", "lift_off_min_speed")


@dataclass(frozen=True)
class DDSParams:
    """The link to the Go2-W over DDS (controller/link/plant.py) and `rollrace robot-sim`.

    A run takes these only inside the safety ranges of controller.run_inputs.SAFETY_RANGES."""

    domain: int = 0  # DDS domain of the robot (the simulator defaults to 1, see robot-sim)
    interface: str = ""  # network interface to bind ("" = cyclonedds' choice; "lo" for a local sim)
    cmd_every: int = 1  # send LowCmd every this many plant steps (1: 500 Hz, as the firmware expects)
    connect_timeout_s: float = 3.0  # reset waits this long for the first LowState and mocap sample
    # No LowState / mocap for this long, or a LowState tick / mocap stamp that has not changed for
    # this long (a stream that repeats itself), during a run: the link is lost.
    state_timeout_s: float = 0.25
    stand_s: float = 1.0  # reset moves the legs from where they are to the stance over this long
    damping_kd: float = 2.0  # end of run: every joint damped with this Kd (Kp 0), a soft stop
    damping_s: float = 0.2  # ... sent for this long
    foot_force_min_n: float = 1.0  # foot_force all below this: the robot reports no wheel loads
    # The paper's split: the low level runs on the robot (`rollrace onboard`), the workstation
    # sends the MPC's plans (controller/onboard). false: the low level runs here and LowCmd_
    # goes over the network (a wired set-up).
    onboard: bool = False
    # Where the trunk's pose comes from (controller.link.mocap_spec): "dds" (our MocapState_ topic:
    # robot-sim, a lab bridge), "natnet:SERVER[:RIGID_BODY]" (OptiTrack Motive), "ros2:TOPIC"
    # (a geometry_msgs/PoseStamped topic); all but "dds" through the state estimator.
    mocap: str = "dds"
    # On board: a plan older than this brakes the robot to a stop, then damps it, until a new
    # run starts (3 MPC periods: two late plans in a row are no loss).
    plan_timeout_s: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.onboard, bool):
            raise RuleError(f"parameter '{{at}}onboard' must be true or false, got {self.onboard!r}")
        positive(self, "plan_timeout_s")
        non_negative(self, "domain", "stand_s", "damping_kd", "damping_s", "foot_force_min_n")
        at_least_one(self, "cmd_every")
        positive(self, "connect_timeout_s", "state_timeout_s")
