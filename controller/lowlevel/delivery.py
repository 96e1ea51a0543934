"""A low level that delivers the MPC's command at given gains: the identified under- or
over-delivery of a real robot (the paper's 0.95 / 0.76 / 1.05, params.delivery), put on a
simulated one that would otherwise deliver what it is asked.

The moments a policy reads are scaled directly. The model-based low level reads the plan's
predicted states instead; its equivalents are scaled the way the four-wheel plant scales its
wheels' (controller/plants/fourwheel.py): the speed change asked for by the a_x gain, the yaw
rate by the M_psi gain, the lean by the M_theta gain.
"""

from __future__ import annotations

from dataclasses import replace

from controller.lowlevel.command import LowLevelCommand
from controller.model import V
from controller.params import DeliveryGains


class DeliveredLowLevel:
    def __init__(self, inner, gains: DeliveryGains):
        self.inner, self.gains = inner, gains

    def scaled(self, cmd: LowLevelCommand, v: float) -> LowLevelCommand:
        g = self.gains
        return replace(cmd, a_x=g.a_x * cmd.a_x, m_psi=g.m_psi * cmd.m_psi, m_theta=g.m_theta * cmd.m_theta,
                       v_target=v + g.a_x * (cmd.v_target - v), psi_dot_target=g.m_psi * cmd.psi_dot_target,
                       lean_target=g.m_theta * cmd.lean_target)

    def update(self, cmd: LowLevelCommand, plant):
        return self.inner.update(self.scaled(cmd, float(plant.state[V])), plant)

    def __getattr__(self, name):  # reset, kp, kd, last...: the wrapped low level's
        return getattr(self.inner, name)
