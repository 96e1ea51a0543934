"""What the paper does not give and the 50 Hz low level needs: which low level a run uses, and the
model-based low level's gains, filters and limits."""

from __future__ import annotations

from dataclasses import dataclass

from controller.params.rules import RuleError, choice, non_negative, number_field_names


@dataclass(frozen=True)
class ModelBasedParams:
    """Model-based low level (controller/lowlevel/model_based.py): joint targets and PD.

    A run takes the PD gains only inside controller.run_inputs.SAFETY_RANGES; the robot link
    clamps every command's gains to those ranges' upper ends."""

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

    def __post_init__(self) -> None:
        # Every entry is a gain, a limit or a time constant, where 0 means off.
        non_negative(self, *number_field_names(self))


@dataclass(frozen=True)
class LowLevelParams:
    """Which 50 Hz low level turns the MPC's u = [a_x, M_psi, M_theta] into joint targets.

    "model": the model-based low level (controller/lowlevel/model_based.py); "policy": the
    paper's RL low level, a policy network (controller/lowlevel/policy.py). Only the joint-level
    plants (mujoco, go2w) take a low level; controller.run_inputs refuses "policy" on the others.
    """

    kind: str = "model"
    # A shipped policy's name (controller/policy/shipped/<name>/) or a policy file's path; "" with
    # kind "policy": the default shipped policy. Resolved and checked when a run starts, not
    # here: a parameter file must load on a machine without the policy's runtime.
    policy: str = ""

    def __post_init__(self) -> None:
        choice(self, "lowlevel", "kind")
        if self.policy and self.kind != "policy":
            # a policy the model-based low level never runs would be silently ignored
            raise RuleError(f"{{at}}policy ({self.policy!r}) applies to kind 'policy', not {self.kind!r}")
