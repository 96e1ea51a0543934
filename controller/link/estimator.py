"""The MPC's state from a motion-capture pose stream (and the IMU's rates where the robot sends
them): a constant-velocity Kalman filter per channel, pure functions over typed parameters.

Channels: the trunk's position x, y, z [m] and its ZYX Euler angles roll, pitch, yaw [rad] (yaw
unwrapped, continuous). Each channel's state is (value, rate) with the model "the rate is a
random walk driven by white acceleration of spectral density q" (q_pos for positions, q_att for
angles): between two poses dt apart the covariance grows by q [dt^3/3, dt^2/2; dt^2/2, dt].
  * a pose measures the values (noise sigma_pos_m, sigma_att_rad: the mocap's jitter);
  * the IMU's gyro (body rates p, q, r), turned into Euler rates with the estimated roll and
    pitch, measures the rates of the angle channels (noise sigma_gyro_rad_s per sample); it is
    applied at the estimate's time (the newest pose's), the rates barely change within 10 ms.
The MPC's state z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] (controller.plants.pose's
order and definitions) is read off the filter: psi = yaw, theta = roll, their rates, v and beta
from the world velocity in the heading frame.

Lag (the price of smoothing): the steady-state filter passes a constant rate without bias, and
trails a rate ramp by a fixed time, `steady_lag_s` (at the defaults and 100 Hz poses: 0.021 s
for v, 0.015 s for psi_dot and theta_dot from poses alone, 0.002 s with the gyro at 500 Hz). The
estimate is of the newest pose's instant: the mocap's own latency (exposure to arrival, a few
ms on a lab network) comes on top.

Robustness: a pose further than gate_m / gate_rad from the prediction is rejected (a marker
swap or a reflection); reset_after rejections in a row restart the filter at the pose (the
robot really is there). No pose for max_gap_s restarts it too (velocities unknown again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from controller.plants.pose import euler_to_quat, quat_to_euler, wrap

POS, ATT = slice(0, 3), slice(3, 6)
ROLL, PITCH, YAW = 3, 4, 5


@dataclass(frozen=True)
class EstimatorParams:
    # The process noise, chosen on a MuJoCo lap at the default noise (tests/test_estimator.py):
    # lower passes more noise, higher lags more; the RMS errors are flat within a factor 3 of these.
    q_pos: float = 0.1  # [m^2/s^3] white acceleration of the trunk's position
    q_att: float = 0.3  # [rad^2/s^3] of its angles
    sigma_pos_m: float = 0.001  # the pose's position noise (1 sigma)
    sigma_att_rad: float = 0.001  # its angle noise
    sigma_gyro_rad_s: float = 0.01  # the gyro's noise per sample
    gate_m: float = 0.25  # a pose this far off the prediction is rejected ...
    gate_rad: float = 0.5
    reset_after: int = 5  # ... unless this many in a row are: then the filter restarts there
    max_gap_s: float = 0.5  # no pose for this long: restart at the next one
    beta_min_speed: float = 0.05  # [m/s] slower than this beta is 0 (as controller.plants.pose)
    rate_sigma0: float = 10.0  # a (re)started filter's rate uncertainty (m/s, rad/s)

    def __post_init__(self) -> None:
        for name in ("q_pos", "q_att", "sigma_pos_m", "sigma_att_rad", "sigma_gyro_rad_s", "gate_m", "gate_rad",
                     "max_gap_s", "rate_sigma0"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"estimator {name} ({v!r}) must be finite and > 0")
        if self.reset_after < 1:
            raise ValueError(f"estimator reset_after ({self.reset_after!r}) must be at least 1")


@dataclass(frozen=True)
class EstimatorState:
    """The filter at time t: per channel (x y z roll pitch yaw) the value and rate, and the 2x2
    covariance as its three entries (p00 value, p01 cross, p11 rate)."""

    t: float
    value: np.ndarray  # (6,)
    rate: np.ndarray  # (6,)
    p00: np.ndarray
    p01: np.ndarray
    p11: np.ndarray
    rejected: int = 0  # poses rejected in a row


def _noise(params: EstimatorParams) -> tuple[np.ndarray, np.ndarray]:
    q = np.r_[np.full(3, params.q_pos), np.full(3, params.q_att)]
    r = np.r_[np.full(3, params.sigma_pos_m ** 2), np.full(3, params.sigma_att_rad ** 2)]
    return q, r


def pose_values(position, quaternion, yaw_near: float | None = None) -> np.ndarray:
    """(x, y, z, roll, pitch, yaw) of a pose, yaw unwrapped to within pi of yaw_near."""
    roll, pitch, yaw = quat_to_euler(quaternion)
    if yaw_near is not None:
        yaw = yaw_near + wrap(yaw - yaw_near)
    return np.array([float(position[0]), float(position[1]), float(position[2]), roll, pitch, yaw])


def start(params: EstimatorParams, t: float, position, quaternion) -> EstimatorState:
    """A filter at the pose, at rest as far as it knows (rates 0, with rate_sigma0 of doubt)."""
    _, r = _noise(params)
    n = 6
    return EstimatorState(t=float(t), value=pose_values(position, quaternion), rate=np.zeros(n), p00=r.copy(),
                          p01=np.zeros(n), p11=np.full(n, params.rate_sigma0 ** 2))


def predict(s: EstimatorState, params: EstimatorParams, t: float) -> EstimatorState:
    """The filter carried forward to t (constant rates; covariance grown by the process noise)."""
    dt = float(t) - s.t
    if dt <= 0.0:
        return s
    q, _ = _noise(params)
    p00 = s.p00 + 2 * dt * s.p01 + dt * dt * s.p11 + q * dt ** 3 / 3
    p01 = s.p01 + dt * s.p11 + q * dt * dt / 2
    p11 = s.p11 + q * dt
    return replace(s, t=float(t), value=s.value + dt * s.rate, p00=p00, p01=p01, p11=p11)


def update_pose(s: EstimatorState | None, params: EstimatorParams, t: float, position,
                quaternion) -> tuple[EstimatorState, str]:
    """The filter after the pose of time t, and what became of the pose: "accepted", "rejected"
    (off the gate, or not finite) or "restarted" (no filter yet, a gap past max_gap_s, or
    reset_after rejections in a row: a fresh filter at the pose)."""
    if s is None or float(t) - s.t > params.max_gap_s:
        return start(params, t, position, quaternion), "restarted"
    s = predict(s, params, t)
    z = pose_values(position, quaternion, yaw_near=float(s.value[YAW]))
    if not np.all(np.isfinite(z)):
        return replace(s, rejected=s.rejected + 1), "rejected"
    innov = z - s.value
    innov[ROLL] = wrap(innov[ROLL])  # roll stays in (-pi, pi]: a jump across pi is a small turn
    if np.linalg.norm(innov[POS]) > params.gate_m or np.max(np.abs(innov[ATT])) > params.gate_rad:
        if s.rejected + 1 >= params.reset_after:
            return start(params, t, position, quaternion), "restarted"
        return replace(s, rejected=s.rejected + 1), "rejected"
    _, r = _noise(params)
    k0 = s.p00 / (s.p00 + r)
    k1 = s.p01 / (s.p00 + r)
    return replace(s, value=s.value + k0 * innov, rate=s.rate + k1 * innov, p00=(1 - k0) * s.p00,
                   p01=(1 - k0) * s.p01, p11=s.p11 - k1 * s.p01, rejected=0), "accepted"


def euler_rates(roll: float, pitch: float, omega_body) -> np.ndarray:
    """(roll_dot, pitch_dot, yaw_dot) of ZYX Euler angles from the body angular velocity."""
    p, q, r = (float(w) for w in omega_body)
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(math.cos(pitch), 1e-6)
    return np.array([p + (q * sr + r * cr) * math.tan(pitch), q * cr - r * sr, (q * sr + r * cr) / cp])


def body_rates(roll: float, pitch: float, rates) -> np.ndarray:
    """The body angular velocity (p, q, r) of ZYX Euler rates (the inverse of euler_rates)."""
    roll_dot, pitch_dot, yaw_dot = (float(x) for x in rates)
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return np.array([roll_dot - yaw_dot * sp, pitch_dot * cr + yaw_dot * sr * cp, -pitch_dot * sr + yaw_dot * cr * cp])


def update_gyro(s: EstimatorState, params: EstimatorParams, t: float, omega_body) -> EstimatorState:
    """The filter after the gyro sample (body rates [rad/s]) of time t (on the poses' clock): a
    measurement of the angles' rates. A sample older than the filter is taken as of its time."""
    w = np.asarray(omega_body, dtype=float)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        return s
    s = predict(s, params, t)
    z = euler_rates(float(s.value[ROLL]), float(s.value[PITCH]), w)
    r = params.sigma_gyro_rad_s ** 2
    a = ATT
    p00, p01, p11 = s.p00.copy(), s.p01.copy(), s.p11.copy()
    value, rate = s.value.copy(), s.rate.copy()
    innov = z - rate[a]
    k0 = p01[a] / (p11[a] + r)
    k1 = p11[a] / (p11[a] + r)
    value[a] += k0 * innov
    rate[a] += k1 * innov
    p00[a] = p00[a] - k0 * p01[a]
    p01[a] = (1 - k1) * p01[a]
    p11[a] = (1 - k1) * p11[a]
    return replace(s, value=value, rate=rate, p00=p00, p01=p01, p11=p11)


def mpc_state(s: EstimatorState, params: EstimatorParams) -> np.ndarray:
    """z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] of the filter."""
    psi = float(s.value[YAW])
    vx, vy = float(s.rate[0]), float(s.rate[1])
    v_long = math.cos(psi) * vx + math.sin(psi) * vy
    v_lat = -math.sin(psi) * vx + math.cos(psi) * vy
    beta = math.atan2(v_lat, v_long) if math.hypot(v_long, v_lat) > params.beta_min_speed else 0.0
    return np.array([s.value[0], s.value[1], psi, s.rate[YAW], s.value[ROLL], s.rate[ROLL], v_long, beta])


def twist(s: EstimatorState) -> tuple[np.ndarray, np.ndarray]:
    """(world linear velocity, body angular velocity) of the filter: what a mocap twist says."""
    return s.rate[POS].copy(), body_rates(float(s.value[ROLL]), float(s.value[PITCH]), s.rate[ATT])


def quaternion(s: EstimatorState) -> np.ndarray:
    """The filtered orientation (w, x, y, z)."""
    return euler_to_quat(float(s.value[ROLL]), float(s.value[PITCH]), float(s.value[YAW]))


def steady_lag_s(params: EstimatorParams = EstimatorParams(), pose_hz: float = 100.0,
                 gyro_hz: float | None = None) -> dict[str, float]:
    """How far each rate estimate trails a rate ramp at steady state [s]: noise-free poses of a
    constant acceleration (1 m/s^2 along x, 1e-3 rad/s^2 in roll and yaw), and the gyro, when
    gyro_hz is given, measuring the angles' rates too; read just after a pose, as it is read."""
    a_lin, a_ang = 1.0, 1e-3
    n_sub = 1 if gyro_hz is None else max(1, int(round(gyro_hz / pose_hz)))
    dt = 1.0 / (pose_hz * n_sub)
    s = None
    for k in range(int(round(5.0 / dt)) + 1):  # 5 s: the filter settles within 1
        t = k * dt
        if k % n_sub == 0:
            ang = 0.5 * a_ang * t * t
            s, _ = update_pose(s, params, t, (0.5 * a_lin * t * t, 0.0, 0.0), euler_to_quat(ang, 0.0, ang))
        elif gyro_hz is not None:
            w = body_rates(float(s.value[ROLL]), 0.0, (a_ang * t, 0.0, a_ang * t))
            s = update_gyro(s, params, t, w)
    return {"v": (a_lin * s.t - s.rate[0]) / a_lin, "psi_dot": (a_ang * s.t - s.rate[YAW]) / a_ang,
            "theta_dot": (a_ang * s.t - s.rate[ROLL]) / a_ang}


class Estimator:
    """The filter as one object (its state replaced at each update, never changed in place),
    with counts of what became of the poses."""

    def __init__(self, params: EstimatorParams = EstimatorParams()):
        self.params = params
        self.s: EstimatorState | None = None
        self.counts = {"poses": 0, "accepted": 0, "rejected": 0, "restarted": 0, "gyro": 0}

    def pose(self, t: float, position, quaternion) -> bool:
        """Take the pose of time t; True if it was used (accepted or restarted at)."""
        self.s, outcome = update_pose(self.s, self.params, t, position, quaternion)
        self.counts["poses"] += 1
        self.counts[outcome] += 1
        return outcome != "rejected"

    def gyro(self, t: float, omega_body) -> None:
        """Take a gyro sample (body rates) of time t on the poses' clock."""
        if self.s is not None:
            self.s = update_gyro(self.s, self.params, t, omega_body)
            self.counts["gyro"] += 1

    def state(self) -> np.ndarray | None:
        """The MPC's state at the filter's time, None before the first pose."""
        return None if self.s is None else mpc_state(self.s, self.params)
