"""The state estimator (controller.link.estimator) against MuJoCo's ground truth: a lap of the
L-track driven by the real MPC on the MuJoCo Go2-W, the trunk's pose sampled at 100 Hz (the
paper's OptiTrack rate) with the noise robot-sim's NatNet server adds (1 mm, 1 mrad per axis),
the gyro at 500 Hz with 0.01 rad/s; the estimate compared with the true state at each pose."""

import math

import numpy as np
import pytest

from controller.link import estimator as est
from controller.link.natnet_sim import noisy_pose
from controller.loop import run_laps
from controller.model import BETA, PSI, PSI_DOT, THETA, THETA_DOT, V, X, Y
from controller.mpc.solver import MPC
from controller.params import Params
from controller.plants.mujoco_go2w import MujocoGo2WPlant
from controller.plants.pose import euler_to_quat, trunk_state

P = Params()
NOISE_M, NOISE_RAD, NOISE_GYRO = 0.001, 0.001, 0.01
POSE_EVERY = 5  # plant steps (500 Hz) per pose: 100 Hz


class RecordingPlant(MujocoGo2WPlant):
    """The MuJoCo plant that keeps its trunk's truth: the gyro (body rates) at every 500 Hz step,
    the pose and the true state at every fifth."""

    def __init__(self, params):
        super().__init__(params)
        self.poses, self.gyros, self._k = [], [], 0

    def step(self, target, dt):
        super().step(target, dt)
        self._k += 1
        d, b, dv = self.data, self.base_q, self.base_v
        self.gyros.append((self.t, d.qvel[dv + 3:dv + 6].copy()))
        if self._k % POSE_EVERY == 0:
            self.poses.append((self.t, d.qpos[b:b + 3].copy(), d.qpos[b + 3:b + 7].copy(), self.state))


@pytest.fixture(scope="module")
def lap(l_track, l_raceline):
    plant = RecordingPlant(P)
    res = run_laps(l_track, l_raceline, plant, P, roll=True, laps=1, mpc=MPC(P, roll=True), max_time_s=30.0)
    assert res.status == "completed", res.events
    return plant


def estimate(lap, gyro: bool, seed: int = 7):
    """The estimator's z right after each pose, and the true z there."""
    rng = np.random.default_rng(seed)
    e = est.Estimator()
    out, truth, g = [], [], 0
    for t, pos, quat, z in lap.poses:
        while gyro and g < len(lap.gyros) and lap.gyros[g][0] < t - 1e-9:
            e.gyro(lap.gyros[g][0], lap.gyros[g][1] + rng.normal(0.0, NOISE_GYRO, 3))
            g += 1
        e.pose(t, *noisy_pose(rng, pos, quat, NOISE_M, NOISE_RAD))
        out.append(e.state())
        truth.append(z)
    return np.array(out), np.array(truth), e


def rms_errors(z, truth) -> dict[str, float]:
    k = slice(20, None)  # from 0.2 s on: the filter has settled on the standing robot
    d = z[k] - truth[k]
    return {"position_m": float(np.sqrt(np.mean(d[:, X] ** 2 + d[:, Y] ** 2))),
            "psi_rad": float(np.sqrt(np.mean(d[:, PSI] ** 2))),
            "psi_dot_rad_s": float(np.sqrt(np.mean(d[:, PSI_DOT] ** 2))),
            "v_m_s": float(np.sqrt(np.mean(d[:, V] ** 2))),
            "beta_rad": float(np.sqrt(np.mean(d[:, BETA] ** 2))),
            "theta_rad": float(np.sqrt(np.mean(d[:, THETA] ** 2))),
            "theta_dot_rad_s": float(np.sqrt(np.mean(d[:, THETA_DOT] ** 2)))}


# Bounds: the measured errors (in the test's output) with some margin for another seed.
BOUNDS = {
    False: {"position_m": 0.0015, "psi_dot_rad_s": 0.07, "v_m_s": 0.045, "theta_rad": 0.0012, "theta_dot_rad_s": 0.065,
            "beta_rad": 0.04},
    True: {"position_m": 0.0015, "psi_dot_rad_s": 0.016, "v_m_s": 0.045, "theta_rad": 0.0006, "theta_dot_rad_s": 0.016,
           "beta_rad": 0.04},
}


@pytest.mark.parametrize("gyro", [False, True], ids=["pose-only", "pose+gyro"])
def test_estimator_against_mujoco_truth_over_a_lap(lap, gyro):
    z, truth, e = estimate(lap, gyro)
    err = rms_errors(z, truth)
    spread = {k: float(np.std(truth[20:, i])) for k, i in (("psi_dot", PSI_DOT), ("v", V), ("theta", THETA))}
    print(f"\nestimator RMS errors, 100 Hz poses, noise {NOISE_M} m / {NOISE_RAD} rad"
          f"{f', gyro 500 Hz {NOISE_GYRO} rad/s' if gyro else ''}, {len(z)} poses over a lap: "
          + ", ".join(f"{k} {v:.4f}" for k, v in err.items()) + f" (truth's spread: {spread})")
    for name, bound in BOUNDS[gyro].items():
        assert err[name] < bound, (name, err)
    assert e.counts["rejected"] == 0 and e.counts["restarted"] == 1  # the first pose only
    # the lap's own scale: errors a small part of what the state does
    assert err["v_m_s"] < 0.15 * spread["v"] and err["psi_dot_rad_s"] < 0.15 * spread["psi_dot"]


def test_the_stated_lag():
    lag = est.steady_lag_s()
    assert lag["v"] == pytest.approx(0.021, abs=0.001)
    assert lag["psi_dot"] == pytest.approx(0.015, abs=0.001) and lag["theta_dot"] == pytest.approx(0.015, abs=0.001)
    with_gyro = est.steady_lag_s(gyro_hz=500.0)
    assert with_gyro["psi_dot"] == pytest.approx(0.002, abs=0.001) and with_gyro["v"] == pytest.approx(lag["v"])


def test_the_twist_and_the_state_agree():
    """A feed hands the plant (position, quaternion, twist): trunk_state of those is mpc_state."""
    rng = np.random.default_rng(3)
    s = est.start(est.EstimatorParams(), 0.0, (0, 0, 0.3), euler_to_quat(0.1, -0.05, 2.0))
    s = est.EstimatorState(t=0.0, value=np.r_[1.0, 2.0, 0.3, 0.1, -0.05, 2.0], rate=rng.normal(0, 0.5, 6),
                           p00=s.p00, p01=s.p01, p11=s.p11)
    v, w = est.twist(s)
    z = trunk_state(s.value[:3], est.quaternion(s), v, w, psi_prev=2.0)
    assert np.allclose(z, est.mpc_state(s, est.EstimatorParams()), atol=1e-9)
    for roll, pitch in ((0.0, 0.0), (0.3, -0.2), (-1.0, 0.7)):
        w = rng.normal(0, 1, 3)
        assert np.allclose(est.body_rates(roll, pitch, est.euler_rates(roll, pitch, w)), w)


def test_a_still_robot_and_a_turn_across_pi():
    p = est.EstimatorParams()
    e = est.Estimator(p)
    rng = np.random.default_rng(0)
    for k in range(300):  # turning at 1 rad/s through yaw = pi, standing still
        yaw = math.pi - 1.0 + 0.01 * k
        e.pose(0.01 * k, *noisy_pose(rng, (1.0, 2.0, 0.3), euler_to_quat(0.0, 0.0, yaw), NOISE_M, NOISE_RAD))
    z = e.state()
    assert z[PSI] == pytest.approx(math.pi + 1.99, abs=0.005)  # continuous, past pi
    assert z[PSI_DOT] == pytest.approx(1.0, abs=0.1)
    assert abs(z[V]) < 0.05 and z[BETA] == 0.0  # below beta_min_speed beta is 0


def test_outliers_are_gated_and_a_lasting_jump_restarts_the_filter():
    p = est.EstimatorParams()
    e = est.Estimator(p)
    q = euler_to_quat(0.0, 0.0, 0.0)
    for k in range(50):
        e.pose(0.01 * k, (0.01 * k, 0.0, 0.3), q)  # 1 m/s along x
    assert not e.pose(0.50, (3.0, 0.0, 0.3), q)  # a marker swap: 2.5 m off
    assert e.pose(0.51, (0.51, 0.0, 0.3), q)  # the next good pose is taken
    assert e.state()[V] == pytest.approx(1.0, abs=0.02)
    for k in range(p.reset_after):  # the robot really is elsewhere now (carried): start there
        e.pose(0.52 + 0.01 * k, (5.0, 5.0, 0.3), q)
    assert e.counts["restarted"] == 2 and e.state()[X] == pytest.approx(5.0)
    assert e.pose(5.0, (5.0, 5.0, 0.3), q) and e.counts["restarted"] == 3  # a gap past max_gap_s
    assert e.state()[V] == 0.0  # ... restarts at rest: the old velocity is not trusted
    assert not e.pose(5.01, (float("nan"), 0.0, 0.3), q)
