"""A run's telemetry on ROS 2, beside the run: `Ros2Bridge` takes what the loop hands its
callbacks (on_sample: the 50 Hz telemetry row; on_plan: each new MPC plan) and writes
`/rollrace/odom`, `/plan`, `/ltr` and `/command` (ros2_topics) as standard ROS 2 messages
(ros2_msgs) on a DDS participant of its own, on ROS_DOMAIN_ID.

The loop never waits for it: a callback only notes the values and queues them (no message is
built, nothing is written on the loop's thread); a thread of the bridge builds and writes. Past
`queue_max` waiting, the oldest is dropped and counted (`dropped`), so a stalled publisher costs
the loop nothing but the count. Writes never block either (QOS); a refused one is counted
(`failed`).

Stamps: the run's clock t (the loop's, simulated in lockstep) either mapped onto the wall
clock, "wall" (the default: epoch of the run's t = 0, taken at the first callback, plus t; a
realtime run's stamps are then the wall-clock times of its ticks, a lockstep run's run ahead of
the wall clock at its own pace) or as it is, "sim" (seconds since the run's start, as a ROS 2
node with use_sim_time would want them).

Frames: the pose in `world` (z = 0: the MPC's state is planar), orientation yaw psi then roll
theta (ZYX, pitch 0); the twist in `base` (the trunk's frame), as nav_msgs/Odometry asks.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.topic import Topic

from controller.link import ros2_msgs as m
from controller.link.dds import participant
from controller.link.ros2_topics import BASE_FRAME, COMMAND, LTR, ODOM, PLAN, RATES_HZ, TOPICS, WORLD_FRAME, ros_domain_id
from controller.model import PSI, THETA, X, Y

# ROS 2's default subscription is reliable, and a best-effort writer never matches a reliable
# reader: so reliable, keeping the last few. max_blocking_time 0: a write that would wait for a
# slow reader's acknowledgements fails at once instead; cyclonedds' write holds the GIL while
# it waits, which would stop the loop's thread too.
QOS = Qos(Policy.Reliability.Reliable(max_blocking_time=0), Policy.History.KeepLast(10),
          Policy.Durability.Volatile)
QUEUE_MAX = 512  # items waiting for the publisher thread (a 3 s backlog of a realtime run)
STAMPS = ("wall", "sim")
TYPES = {ODOM: m.Odometry_, PLAN: m.Path_, LTR: m.Float64_, COMMAND: m.Vector3Stamped_}
_ODOM_KEYS = ("x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta")
_CMD_KEYS = ("a_x_cmd", "m_psi_cmd", "m_theta_cmd")


# --------------------------------------------------------------------------- the messages


def pose(x: float, y: float, psi: float, theta: float) -> m.Pose_:
    """The trunk at (x, y, 0), yawed psi then rolled theta (controller.plants.pose's ZYX
    angles with pitch 0, so the quaternion is Rz(psi) Rx(theta)'s)."""
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    cr, sr = math.cos(theta / 2), math.sin(theta / 2)
    return m.Pose_(position=m.Point_(x=float(x), y=float(y), z=0.0),
                   orientation=m.Quaternion_(x=sr * cy, y=sr * sy, z=cr * sy, w=cr * cy))


def odometry(stamp: m.Time_, x, y, psi, psi_dot, theta, theta_dot, v, beta) -> m.Odometry_:
    """The MPC's state as nav_msgs/Odometry: the pose in world, the twist in base.

    Twist: the CG's velocity v at slip beta in the heading frame, (v cos beta, v sin beta, 0),
    turned into the rolled trunk's frame; the angular velocity from the Euler rates,
    (theta_dot, psi_dot sin theta, psi_dot cos theta) (pose.trunk_state's inverse)."""
    st, ct = math.sin(theta), math.cos(theta)
    vx, vy = v * math.cos(beta), v * math.sin(beta)
    twist = m.Twist_(linear=m.Vector3_(x=vx, y=vy * ct, z=-vy * st),
                     angular=m.Vector3_(x=float(theta_dot), y=psi_dot * st, z=psi_dot * ct))
    return m.Odometry_(header=m.Header_(stamp=stamp, frame_id=WORLD_FRAME), child_frame_id=BASE_FRAME,
                       pose=m.PoseWithCovariance_(pose=pose(x, y, psi, theta)),
                       twist=m.TwistWithCovariance_(twist=twist))


def path(t0_stamp_s: float, Z, dt: float) -> m.Path_:
    """The MPC's predicted horizon: a pose per node k of Z, stamped t0 + k dt."""
    poses = [m.PoseStamped_(header=m.Header_(stamp=m.time_msg(t0_stamp_s + k * dt), frame_id=WORLD_FRAME),
                            pose=pose(z[X], z[Y], z[PSI], z[THETA])) for k, z in enumerate(Z)]
    return m.Path_(header=m.Header_(stamp=m.time_msg(t0_stamp_s), frame_id=WORLD_FRAME), poses=poses)


def command(stamp: m.Time_, a_x: float, m_psi: float, m_theta: float) -> m.Vector3Stamped_:
    """u = (a_x, M_psi, M_theta) as x, y, z, in base (the body's acceleration and moments)."""
    return m.Vector3Stamped_(header=m.Header_(stamp=stamp, frame_id=BASE_FRAME),
                             vector=m.Vector3_(x=float(a_x), y=float(m_psi), z=float(m_theta)))


# --------------------------------------------------------------------------- the publisher


class Ros2Bridge:
    """Publishes one run; `on_sample` and `on_plan` are the loop's callbacks (RunLoop, run_laps).

    plan_dt: the plan's node spacing (params.mpc.dt). domain: None for ROS_DOMAIN_ID (0 unless
    set). interface: the network interface ("" for cyclonedds' choice; a run passes the robot
    link's, params.dds.interface). Use as a context manager, or call close() at the run's end.
    """

    def __init__(self, plan_dt: float, domain: int | None = None, interface: str = "", stamps: str = "wall",
                 queue_max: int = QUEUE_MAX):
        if stamps not in STAMPS:
            raise ValueError(f"stamps must be one of {', '.join(STAMPS)}, got {stamps!r}")
        self.plan_dt, self.stamps, self.queue_max = float(plan_dt), stamps, max(1, int(queue_max))
        self.domain = ros_domain_id() if domain is None else int(domain)
        self.epoch0: float | None = None  # the wall-clock time of the run's t = 0 ("wall" stamps)
        self.published = {name: 0 for name in TOPICS}
        self.dropped = 0  # queued items dropped because the publisher thread fell behind
        self.failed = 0  # writes refused or failed (the first reason in `error`)
        self.error: str | None = None
        self._period = {name: 1.0 / hz for name, hz in RATES_HZ.items()}
        self._last = {name: -math.inf for name in TOPICS}  # run time of each topic's last item
        self._q: deque[tuple] = deque()
        self._wake = threading.Event()
        self._closed = False
        self._dp = participant(self.domain, interface)
        self._writers = {name: DataWriter(self._dp, Topic(self._dp, m.ros_topic(name), typ), qos=QOS)
                         for name, typ in TYPES.items()}
        self._thread = threading.Thread(target=self._publish_loop, name="ros2-bridge", daemon=True)
        self._thread.start()

    # --- the loop's side: note, queue, return ---------------------------------------------------

    def on_sample(self, row: dict) -> None:
        """A telemetry row (controller.recording): the state, the LTR and the command at row["t"]."""
        t = row["t"]
        if self._due(ODOM, t):
            self._put((ODOM, t, tuple(row[k] for k in _ODOM_KEYS)))
        if self._due(LTR, t):
            self._put((LTR, t, row["ltr"]))
        if self._due(COMMAND, t):
            self._put((COMMAND, t, tuple(row[k] for k in _CMD_KEYS)))

    def on_plan(self, plan) -> None:
        """A new MPC plan (controller.mpc.worker.Plan): its states Z from its start time t."""
        if self._due(PLAN, plan.t):
            self._put((PLAN, plan.t, plan.Z))  # a plan's arrays are never changed after it is made

    def _due(self, name: str, t: float) -> bool:
        # The run's clock ticks on a fixed grid in both clocks, so a period is an exact count of
        # ticks; the tolerance only absorbs the float sums.
        if t - self._last[name] < self._period[name] - 1e-6:
            return False
        self._last[name] = t
        return True

    def _put(self, item: tuple) -> None:
        if self._closed:
            return
        if self.epoch0 is None:
            self.epoch0 = time.time() - item[1]
        if len(self._q) >= self.queue_max:
            try:
                self._q.popleft()  # the oldest goes: what a ROS 2 node wants is the newest state
                self.dropped += 1
            except IndexError:  # the publisher took it meanwhile
                pass
        self._q.append(item)
        self._wake.set()

    # --- the bridge's thread: build, write ------------------------------------------------------

    def stamp_s(self, t: float) -> float:
        return t if self.stamps == "sim" else self.epoch0 + t

    def _publish_loop(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            while self._q:
                self._publish(*self._q.popleft())
            if self._closed and not self._q:
                return

    def _publish(self, name: str, t: float, payload) -> None:
        try:
            stamp_s = self.stamp_s(t)
            if name == ODOM:
                msg = odometry(m.time_msg(stamp_s), *payload)
            elif name == LTR:
                msg = m.Float64_(data=float(payload))
            elif name == COMMAND:
                msg = command(m.time_msg(stamp_s), *payload)
            else:
                msg = path(stamp_s, payload, self.plan_dt)
            self._writers[name].write(msg)
            self.published[name] += 1
        except Exception as exc:  # noqa: BLE001 - the bridge never takes the run down; it counts
            self.failed += 1
            if self.error is None:
                self.error = f"{name}: {type(exc).__name__}: {' '.join(str(exc).split())}"

    # --- the end -------------------------------------------------------------------------------

    def close(self, timeout: float = 2.0) -> dict:
        """Publish what is queued (for at most `timeout`), then leave the domain; the stats."""
        self._closed = True
        self._wake.set()
        self._thread.join(timeout)
        if not self._thread.is_alive():  # entities go only once nothing writes to them
            self._writers.clear()
            self._dp = None
        return self.stats()

    def stats(self) -> dict:
        """What went out: per topic, the drops and the failed writes (a run's summary carries it)."""
        return {"domain": self.domain, "stamps": self.stamps, "published": dict(self.published),
                "dropped": self.dropped, "failed": self.failed, "error": self.error}

    def __enter__(self) -> "Ros2Bridge":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

