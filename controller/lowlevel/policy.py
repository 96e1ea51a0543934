"""The paper's RL low level (sec. Online RL Low-Level Control): a policy network at 50 Hz.

Each update builds the 53-vector observation from the plant's body twist, the MPC's command
[a_x, M_psi, M_theta], the joint state and the previous action, runs the network once and
turns its action into the firmware PD's joint targets (eq. PD, the spec's gains). Same
interface as ModelBasedLowLevel: update(cmd, plant) -> JointTargets.
"""

from __future__ import annotations

import time

import numpy as np

from controller.lowlevel.command import LowLevelCommand
from controller.params import Params
from controller.policy.action import action_to_joint
from controller.policy.files import load_policy, resolve_policy
from controller.policy.sensing import observe
from controller.robot.legs import JointTargets, LegGeometry, N_JOINT


class PolicyLowLevel:
    """50 Hz: LowLevelCommand (+ plant.joint_state(), body twist) -> JointTargets, by a policy.

    policy_path: a policy file or a shipped policy's name (None: params.lowlevel.policy).
    `.last` holds the newest obs (53,), action (16, policy order, clipped) and inference_s.
    """

    def __init__(self, params: Params, geometry: LegGeometry, tau_max=None, policy_path=None):
        self.params = params
        self.geom = geometry
        self.tau_max = np.full(N_JOINT, np.inf) if tau_max is None else np.asarray(tau_max, dtype=float)
        self.policy_path = resolve_policy(params.lowlevel.policy if policy_path is None else policy_path)
        self.policy = load_policy(self.policy_path)
        self.spec = self.policy.spec
        _, _, self.kp, self.kd = action_to_joint(np.zeros(self.spec.action_dim), self.spec)
        self.reset()

    def reset(self) -> None:
        # a_{t-1} at the first step: zero, as the training env starts its episodes
        self.last_action = np.zeros(self.spec.action_dim)
        self.last: dict = {}

    def observe(self, cmd: LowLevelCommand, plant) -> np.ndarray:
        """The observation of this step (53,)."""
        return observe(plant, cmd, self.last_action, self.spec)

    def update(self, cmd: LowLevelCommand, plant) -> JointTargets:
        obs = self.observe(cmd, plant)
        t0 = time.perf_counter()
        raw = self.policy.act(obs)
        inference_s = time.perf_counter() - t0
        clip = self.spec.action.clip
        action = np.clip(np.asarray(raw, dtype=float), -clip, clip)  # fed back as the policy saw it in training
        q_des, qd_des, kp, kd = action_to_joint(action, self.spec)
        self.last_action = action
        self.last = {"obs": obs, "action": action, "inference_s": inference_s}
        return JointTargets(q_des=q_des, qd_des=qd_des, kp=kp, kd=kd)
