"""The policy's action to joint targets (sec. Policy Architecture), pure and batched.

a = clip(a_t, +-clip) in the policy's joint order; the leg entries are position offsets
(q_d = q_default + leg_scale a_leg), the wheel entries velocities (qd_d = wheel_scale a_wheel),
as a_t = [q_l^d, qd_w^d]; the firmware PD (eq. PD) uses the spec's gains.
"""

from __future__ import annotations

import numpy as np

from controller.policy.spec import ACTION_DIM, PolicySpec
from controller.robot.legs import JointTargets, N_LEG


def action_to_joint(action, spec: PolicySpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q_des_leg (..., 12), qd_des (..., 16), kp (16,), kd (16,)), all SDK order."""
    a = np.asarray(action, dtype=float)
    if a.shape[-1:] != (ACTION_DIM,):
        raise ValueError(f"action_to_joint: the action needs {ACTION_DIM} entries on its last axis, got shape {a.shape}")
    s = spec.action
    a = np.clip(a, -s.clip, s.clip)
    q_pol = np.zeros(a.shape)
    qd_pol = np.zeros(a.shape)
    q_pol[..., spec.leg_slots] = spec.default_angles_array + s.leg_scale * a[..., spec.leg_slots]
    qd_pol[..., spec.wheel_slots] = s.wheel_scale * a[..., spec.wheel_slots]
    back = spec.policy_of_sdk
    kp = np.asarray(spec.pd.kp, dtype=float)[back]
    kd = np.asarray(spec.pd.kd, dtype=float)[back]
    return q_pol[..., back][..., :N_LEG], qd_pol[..., back], kp, kd


def targets_from_action(action, spec: PolicySpec) -> JointTargets:
    """JointTargets of one action (16,)."""
    q_des, qd_des, kp, kd = action_to_joint(action, spec)
    return JointTargets(q_des=q_des, qd_des=qd_des, kp=kp, kd=kd)
