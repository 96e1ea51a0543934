"""The simulated Go2-W with a motion-capture system beside it: `rollrace robot-sim --mocap natnet`.

The robot is `Go2WSimServer` unchanged (its DDS topics, `MocapState_` included, as before);
after each physics step the trunk's pose goes to the NatNet server, which sends a frame when one
is due on its own rate grid (simulated time). Sending from the stepping thread keeps the frame
and the physics in step: the pose is the one of that instant, never one torn by a concurrent step.
"""

from __future__ import annotations

from collections import deque

from controller.link.natnet_sim import NatNetConfig, NatNetServer
from controller.link.sim import Go2WSimServer
from controller.params import Params


class Go2WSimMocap(Go2WSimServer):
    def __init__(self, params: Params = Params(), model_path: str | None = None, domain: int = 1,
                 interface: str = "lo", start=(0.0, 0.0, 0.0), natnet: NatNetConfig = NatNetConfig()):
        super().__init__(params, model_path=model_path, domain=domain, interface=interface, start=start)
        self.natnet = NatNetServer(natnet)
        # the exact pose of each frame sent, newest last (t, position, quaternion): a test hook
        # to judge what a client decoded against the truth before the noise
        self.truth: deque = deque(maxlen=2000)

    def step(self) -> None:
        super().step()
        p = self.plant
        b = p.base_q
        pos, quat = p.data.qpos[b:b + 3], p.data.qpos[b + 3:b + 7]
        if self.natnet.publish(p.t, pos, quat):
            self.truth.append((p.t, pos.copy(), quat.copy()))

    def stop(self) -> None:
        super().stop()
        self.natnet.close()

    def close(self) -> None:
        """The NatNet sockets closed (after `run` returned in the CLI)."""
        self.natnet.close()
