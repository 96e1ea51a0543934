"""The policy's observation (sec. Policy Architecture): a pure, batched function of the state.

obs = [v_b * s_v, omega_b * s_w, (a_x, M_psi, M_theta) * s_u, (q_leg - q_default) * s_q,
       qd * s_qd, a_{t-1} * s_a], clipped to +-clip; 53 = 3 + 3 + 3 + 12 + 16 + 16, joints in
the policy's order (spec.joint_order), q and qd given in SDK order.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from controller.policy.spec import OBS_DIM, PolicySpec

_SIZES = (("lin_vel", 3), ("ang_vel", 3), ("command", 3), ("joint_pos", 12), ("joint_vel", 16), ("last_action", 16))


def _slices() -> MappingProxyType:
    out, start = {}, 0
    for name, n in _SIZES:
        out[name] = slice(start, start + n)
        start += n
    assert start == OBS_DIM
    return MappingProxyType(out)


OBS_SLICES = _slices()  # term name -> its slice of the 53-vector (read-only)


def build_observation(lin_vel_b, ang_vel_b, command, q, qd, last_action, spec: PolicySpec) -> np.ndarray:
    """(..., 53) observation. lin_vel_b, ang_vel_b: (..., 3) body-frame velocities; command:
    (..., 3) [a_x, M_psi, M_theta]; q, qd: (..., 16) SDK order (wheel q unused); last_action:
    (..., 16) in the policy's order, as the policy output it (after the action clip).
    Leading axes broadcast against each other."""
    o = spec.observation
    parts = (
        np.asarray(lin_vel_b, dtype=float) * o.lin_vel,
        np.asarray(ang_vel_b, dtype=float) * o.ang_vel,
        np.asarray(command, dtype=float) * np.asarray(o.command),
        (np.asarray(q, dtype=float)[..., spec.sdk_of_leg] - spec.default_angles_array) * o.joint_pos,
        np.asarray(qd, dtype=float)[..., spec.sdk_of_joint] * o.joint_vel,
        np.asarray(last_action, dtype=float) * o.last_action,
    )
    for (name, n), part in zip(_SIZES, parts):
        if part.shape[-1:] != (n,):
            raise ValueError(f"build_observation: {name} needs {n} entries on its last axis, got shape {part.shape}")
    leads = {p.shape[:-1] for p in parts}
    if len(leads) > 1:  # broadcast only when the batch shapes differ (50 Hz: one observation, no copies)
        lead = np.broadcast_shapes(*leads)
        parts = tuple(np.broadcast_to(p, lead + p.shape[-1:]) for p in parts)
    obs = np.concatenate(parts, axis=-1)
    return np.clip(obs, -o.clip, o.clip)
