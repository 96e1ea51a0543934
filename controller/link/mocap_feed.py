"""What the go2w plant reads for the trunk: a mocap source's poses through the state estimator,
as `MocapState_` samples, so the plant reads any source as it reads today's DDS topic.

  feed = MocapFeed.open("natnet:10.0.0.5:go2w", timeout_s=3.0, domain=..., interface=...)
  feed.newest()    -> MocapState_ | None: every pose since the last call into the estimator,
                      the newest out as one sample, stamped with the pose's own stamp (so a source that freezes or goes silent shows
                      as a frozen stamp or as silence, never hidden by the estimator);
                      position and quaternion filtered, velocity (world) and angular_velocity
                      (body) estimated, so trunk_state(sample) is the estimator's z;
  feed.imu(gyro)   the IMU's body rates (LowState_.imu_state.gyroscope) as they arrive: fused
                      into the angles' rates, timed on the poses' clock (the newest pose's stamp
                      plus the local time since it arrived);
  feed.state()     -> the MPC's state z now (gyro samples since the last pose included), or None;
  feed.counts      the source's counts and the estimator's; feed.close().
A source that measures the twist itself (`dds`: robot-sim's MocapState_) is passed through
as it is (the estimator still runs, for state() and its counts), so `--mocap dds` keeps today's
behaviour exactly.
"""

from __future__ import annotations

import time

import numpy as np

from controller.link import estimator as est
from controller.link.mocap import MocapSource, Pose, open_source
from controller.link.mocap_spec import MocapSpec
from controller.link.msgs import MocapState_


class MocapFeed:
    def __init__(self, source: MocapSource, params: est.EstimatorParams = est.EstimatorParams(),
                 passthrough_twist: bool = True):
        self.source = source
        self.estimator = est.Estimator(params)
        self.passthrough_twist = passthrough_twist
        self._last: Pose | None = None

    @classmethod
    def open(cls, spec: MocapSpec | str, timeout_s: float = 3.0, domain: int = 0, interface: str = "",
             params: est.EstimatorParams = est.EstimatorParams()) -> "MocapFeed":
        """The feed of the source `spec` names, opened (MocapError, a PlantError, if it cannot be)."""
        return cls(open_source(spec, timeout_s=timeout_s, domain=domain, interface=interface), params)

    def where(self) -> str:
        return self.source.where()

    def newest(self) -> MocapState_ | None:
        poses = self.source.drain()
        if not poses:
            return None
        for pose in poses:  # every pose into the filter, the newest out
            used = self.estimator.pose(pose.stamp, pose.position, pose.quaternion)
        self._last = pose
        if self.passthrough_twist and pose.velocity is not None and pose.angular_velocity is not None:
            return MocapState_(stamp=pose.stamp, position=[float(x) for x in pose.position],
                               quaternion=[float(c) for c in pose.quaternion],
                               velocity=[float(v) for v in pose.velocity],
                               angular_velocity=[float(w) for w in pose.angular_velocity])
        if not used:
            return None  # off the estimator's gate (a marker swap): as if the frame had not come
        s = self.estimator.s
        v_world, w_body = est.twist(s)
        return MocapState_(stamp=pose.stamp, position=[float(x) for x in s.value[:3]],
                           quaternion=[float(c) for c in est.quaternion(s)],
                           velocity=[float(v) for v in v_world], angular_velocity=[float(w) for w in w_body])

    def imu(self, gyroscope, received: float | None = None) -> None:
        """Fuse one gyro sample (body rates [rad/s]) that arrived at `received` (monotonic; now
        if None). Ignored before the first pose and once the newest is older than max_gap_s:
        the gyro refines the poses' rates, it never stands in for them."""
        last = self._last
        if last is None or self.estimator.s is None:
            return
        now = time.monotonic() if received is None else received
        age = now - last.received
        if age > self.estimator.params.max_gap_s:
            return
        self.estimator.gyro(last.stamp + max(0.0, age), np.asarray(gyroscope, dtype=float))

    def state(self) -> np.ndarray | None:
        return self.estimator.state()

    @property
    def counts(self) -> dict:
        return {**self.source.counts, **{f"estimator_{k}": v for k, v in self.estimator.counts.items()}}

    def close(self) -> None:
        self.source.close()
