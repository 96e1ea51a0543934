"""Motion-capture sources behind one small interface: the trunk's newest pose with its stamp.

Each source (`open_source(spec)`, the spec from controller.link.mocap_spec):
  * `open(timeout_s)`: connect; MocapError (a PlantError) naming what did not answer;
  * `newest()`: the newest `Pose` that arrived since the last call, or None (the DDS streams'
    rule, so a consumer sees a silent source as silence, not as a repeated pose);
  * `drain()`: every pose that arrived since the last call, oldest first (at most 256: an
    estimator wants each one, not only the newest);
  * `latest()`: the newest pose ever, or None;
  * `counts`: "frames" received (a polled DDS reader keeps only the newest sample: at most one
    a poll), "poses" delivered, "invalid" (frames whose body was there with
    tracking invalid: dropped), "missing" (frames without the body), "lost" (NatNet frame
    numbers skipped: datagrams lost on the way), "errors" (frames that could not be read);
  * `close()`.
Sources: `natnet` (OptiTrack Motive through the `natnet` client from PyPI, multicast or
unicast, the rigid body by name (resolved through the server's model definitions) or id),
`ros2` (geometry_msgs/PoseStamped over cyclonedds with ROS 2 naming: a best-effort reader, which
matches reliable and best-effort publishers alike), `dds` (our MocapState_ topic, which also
carries a measured twist).
Stamps are each source's own clock: NatNet's frame timestamp (seconds since Motive started),
the PoseStamped header's stamp, the MocapState_ stamp; `received` is time.monotonic() here.
"""

from __future__ import annotations

import socket
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from controller.link.dds import Stream, participant
from controller.link.mocap_spec import MocapSpec, parse_mocap
from controller.link.msgs import MOCAP_TOPIC, MocapState_
from controller.plants.base import PlantError


class MocapError(PlantError):
    """A motion-capture source that cannot be opened (nothing answered, no such rigid body)."""


@dataclass(frozen=True)
class Pose:
    stamp: float  # [s] on the source's clock
    received: float  # time.monotonic() when it arrived
    position: np.ndarray  # world [m], z up
    quaternion: np.ndarray  # (w, x, y, z)
    frame: int = 0  # the source's frame or sample number
    velocity: np.ndarray | None = None  # world [m/s], where the source measures it (dds)
    angular_velocity: np.ndarray | None = None  # body [rad/s], likewise


def _finite_pose(position, quaternion) -> bool:
    q = np.asarray(quaternion, dtype=float)
    return bool(np.all(np.isfinite(position)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 0.01)


class MocapSource:
    """The shared part: newest/latest under a lock (a client thread offers, the loop takes)."""

    spec: MocapSpec

    def __init__(self, spec: MocapSpec):
        self.spec = spec
        self._lock = threading.Lock()
        self._new: deque[Pose] = deque(maxlen=256)  # 2.5 s at 100 Hz: a consumer that slept that long wants the newest
        self._latest: Pose | None = None
        self.counts = {"frames": 0, "poses": 0, "invalid": 0, "missing": 0, "lost": 0, "errors": 0}

    def open(self, timeout_s: float) -> None:
        raise NotImplementedError

    def where(self) -> str:
        return str(self.spec)

    def _offer(self, pose: Pose) -> None:
        with self._lock:
            self._new.append(pose)
            self._latest = pose
            self.counts["poses"] += 1

    def _poll(self) -> None:
        """A polled source reads its reader here; a threaded one has offered already."""

    def drain(self) -> list[Pose]:
        self._poll()
        with self._lock:
            out = list(self._new)
            self._new.clear()
        return out

    def newest(self) -> Pose | None:
        got = self.drain()
        return got[-1] if got else None

    def latest(self) -> Pose | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        pass

    def __enter__(self) -> "MocapSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------- NatNet


def local_address_toward(host: str, port: int) -> str:
    """This machine's IPv4 address on the route to host (a UDP connect sends nothing)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect((host, port))
        return s.getsockname()[0]
    finally:
        s.close()


class NatNetSource(MocapSource):
    def __init__(self, spec: MocapSpec):
        super().__init__(spec)
        self._client = None
        self._body_id: int | None = spec.rigid_body if isinstance(spec.rigid_body, int) else None
        self.body_name: str | None = spec.rigid_body if isinstance(spec.rigid_body, str) else None
        self._models = threading.Event()
        self._bodies: dict[str, int] = {}  # the server's rigid bodies, name -> id
        self._last_frame: int | None = None
        self.server_info = None

    def open(self, timeout_s: float) -> None:
        from natnet import NatNetClient  # imported here: only a natnet source needs it

        sp = self.spec
        deadline = time.monotonic() + timeout_s
        try:
            server = socket.gethostbyname(sp.server)
            local = sp.local or local_address_toward(server, sp.command_port)
        except OSError as exc:
            raise MocapError(f"NatNet server {sp.server!r}: {exc.strerror or exc}") from None
        self._client = c = NatNetClient(server_ip_address=server, local_ip_address=local,
                                        multicast_address=sp.group, command_port=sp.command_port,
                                        data_port=sp.data_port, use_multicast=sp.multicast)
        c.on_data_frame_received_event.handlers.append(self._on_frame)
        c.on_data_description_received_event.handlers.append(self._on_models)
        # The client sends one CONNECT per connect(): ask again each second until the deadline
        # (a server that starts after us, a datagram lost).
        while True:
            try:
                c.connect(max(0.1, min(1.0, deadline - time.monotonic())))
                break
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise MocapError(f"no NatNet server answered at {server}:{sp.command_port} within "
                                     f"{timeout_s:.1f} s ({self.where()}, local address {local})") from None
            except Exception as exc:  # the client's socket errors (a port or group we cannot bind)
                raise MocapError(f"NatNet client could not start ({self.where()}): {exc}") from None
        self.server_info = c.server_info
        # The client's receiving threads inherit daemon-ness from the thread that starts them:
        # started from a daemon thread they can never hold the process at exit.
        starter = threading.Thread(target=c.run_async, name="natnet-start", daemon=True)
        starter.start()
        starter.join()
        while not self._models.is_set():
            c.request_modeldef()
            if self._models.wait(min(0.5, max(0.0, deadline - time.monotonic()))):
                break
            if time.monotonic() >= deadline:
                self.close()
                raise MocapError(f"the NatNet server at {server}:{sp.command_port} sent no model definitions "
                                 f"within {timeout_s:.1f} s ({self.where()})")
        known = ", ".join(f"{n} (id {i})" for n, i in sorted(self._bodies.items())) or "none"
        if self.body_name is not None and self.body_name not in self._bodies:
            self.close()
            raise MocapError(f"the NatNet server has no rigid body named {self.body_name!r} (it has: {known})")
        if self._body_id is not None and self._body_id not in self._bodies.values():
            self.close()
            raise MocapError(f"the NatNet server has no rigid body with id {self._body_id} (it has: {known})")

    def _on_models(self, descriptions) -> None:
        try:
            bodies = {rb.name: int(rb.id_num) for rb in descriptions.rigid_bodies}
        except Exception:
            self.counts["errors"] += 1
            return
        self._bodies = bodies
        if self.body_name is not None and self.body_name in bodies:
            self._body_id = bodies[self.body_name]
        elif self._body_id is not None:
            self.body_name = next((n for n, i in bodies.items() if i == self._body_id), None)
        self._models.set()

    def _on_frame(self, frame) -> None:
        # Runs on the client's thread: an exception here would end that thread (and the stream)
        # silently, so every failure is counted instead.
        received = time.monotonic()
        try:
            self.counts["frames"] += 1
            number = int(frame.prefix.frame_number)
            if self._last_frame is not None and number > self._last_frame + 1:
                self.counts["lost"] += number - self._last_frame - 1
            self._last_frame = number
            if self._body_id is None:  # before the model definitions name our body's id
                return
            rb = next((b for b in frame.rigid_bodies if b.id_num == self._body_id), None)
            if rb is None:
                self.counts["missing"] += 1
                return
            x, y, z, w = rb.rot
            if rb.tracking_valid is False or not _finite_pose(rb.pos, (w, x, y, z)):
                self.counts["invalid"] += 1
                return
            self._offer(Pose(stamp=float(frame.suffix.timestamp), received=received,
                             position=np.array(rb.pos, dtype=float), quaternion=np.array([w, x, y, z], dtype=float),
                             frame=number))
        except Exception:
            self.counts["errors"] += 1

    def where(self) -> str:
        return f"{self.spec}, {'multicast ' + self.spec.group if self.spec.multicast else 'unicast'}"

    def close(self) -> None:
        if self._client is not None:
            client, self._client = self._client, None
            client.shutdown()


# --------------------------------------------------------------------------- DDS (ROS 2 and ours)


class Ros2PoseSource(MocapSource):
    """geometry_msgs/PoseStamped on `rt/<topic>` (polled: the reader keeps the newest)."""

    def __init__(self, spec: MocapSpec):
        super().__init__(spec)
        self._stream: Stream | None = None
        self.frame_id = ""

    def open(self, timeout_s: float) -> None:
        from controller.link.ros2_msgs import PoseStamped_, ros_topic

        dp = participant(self.spec.ros_domain(), self.spec.interface)
        self._stream = Stream(dp, ros_topic(self.spec.topic), PoseStamped_, write=False)

    def _poll(self) -> None:
        msg = self._stream.newest() if self._stream is not None else None
        if msg is not None:
            self.counts["frames"] += 1
            p, o = msg.pose.position, msg.pose.orientation
            pos, quat = (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)
            if not _finite_pose(pos, quat):
                self.counts["invalid"] += 1
            else:
                self.frame_id = msg.header.frame_id
                st = msg.header.stamp
                self._offer(Pose(stamp=st.sec + 1e-9 * st.nanosec, received=time.monotonic(),
                                 position=np.array(pos, dtype=float), quaternion=np.array(quat, dtype=float),
                                 frame=self.counts["frames"]))

    def where(self) -> str:
        return f"{self.spec} (ROS 2 domain {self.spec.ros_domain()})"


class DdsMocapSource(MocapSource):
    """Our MocapState_ on rt/rollrace/mocap, on the robot link's domain and interface."""

    def __init__(self, spec: MocapSpec, domain: int = 0, interface: str = ""):
        super().__init__(spec)
        self.domain, self.interface = domain, interface
        self._stream: Stream | None = None

    def open(self, timeout_s: float) -> None:
        self._stream = Stream(participant(self.domain, self.interface), MOCAP_TOPIC, MocapState_, write=False)

    def _poll(self) -> None:
        msg = self._stream.newest() if self._stream is not None else None
        if msg is not None:
            self.counts["frames"] += 1
            if not _finite_pose(msg.position, msg.quaternion):
                self.counts["invalid"] += 1
            else:
                self._offer(Pose(stamp=float(msg.stamp), received=time.monotonic(),
                                 position=np.array(msg.position, dtype=float),
                                 quaternion=np.array(msg.quaternion, dtype=float), frame=self.counts["frames"],
                                 velocity=np.array(msg.velocity, dtype=float),
                                 angular_velocity=np.array(msg.angular_velocity, dtype=float)))

    def where(self) -> str:
        return f"dds ({MOCAP_TOPIC}, DDS domain {self.domain}{', interface ' + self.interface if self.interface else ''})"


def open_source(spec: MocapSpec | str, timeout_s: float = 3.0, domain: int = 0, interface: str = "") -> MocapSource:
    """The source a spec names, opened (MocapError when it cannot be). domain and interface are
    the robot link's (params.dds), which the `dds` source shares."""
    if isinstance(spec, str):
        spec = parse_mocap(spec)
    if spec.kind == "natnet":
        src: MocapSource = NatNetSource(spec)
    elif spec.kind == "ros2":
        src = Ros2PoseSource(spec)
    else:
        src = DdsMocapSource(spec, domain, interface)
    src.open(timeout_s)
    return src

