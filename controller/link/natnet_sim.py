"""A NatNet 4.1 server streaming the simulated trunk, as OptiTrack Motive streams a rigid body.

What `rollrace robot-sim --mocap natnet` runs beside its DDS topics, so a real NatNet client
(the workstation's `natnet:SERVER` mocap source) is tested against a server on this machine:
  * the command socket (default port 1510) answers CONNECT with SERVERINFO, REQUEST_MODELDEF
    with MODELDEF (rigid body `go2w`, id 1, four markers on the trunk), REQUEST_FRAMEOFDATA
    with the newest frame, and anything else with UNRECOGNIZED_REQUEST;
  * frames go to the multicast group (default 239.255.42.99, data port 1511) or, in unicast
    mode, to every client that sent CONNECT, at the address it sent it from (that is where a
    NatNet client listens in unicast); a unicast client silent (no KEEPALIVE) for
    `client_timeout_s` is dropped, as Motive drops it;
  * a frame is sent each 1 / rate_hz of simulated time (default 100 Hz, the paper's OptiTrack
    rate), carrying the trunk's pose with white noise: each position axis N(0, noise_m), the
    orientation turned by a rotation vector of N(0, noise_rad) per axis; the frame's timestamp
    is the simulated time, Z up, metres.
Test hooks (it is our simulator): `set_tracking(False)` sends the body with tracking invalid
(Motive's lost rigid body), `freeze()` repeats the last frame unchanged (a hung Motive still
sending), `silence()` sends nothing; `resume()` undoes both.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

from controller.link import natnet_wire as wire

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_GROUP = "239.255.42.99"
CLOCK_HZ = 1_000_000_000  # our high-resolution stamps are time.monotonic_ns()
# Markers on the trunk [m] in its frame: an asymmetric pattern, as a rigid body needs one to be
# told apart from its mirror image.
TRUNK_MARKERS = ((0.16, 0.06, 0.06), (0.16, -0.06, 0.06), (-0.14, 0.07, 0.06), (-0.10, -0.07, 0.07))


@dataclass(frozen=True)
class NatNetConfig:
    """Where and how the server streams (all of it settable, so tests use free ports)."""

    address: str = "127.0.0.1"  # the interface to bind and to multicast from
    command_port: int = DEFAULT_COMMAND_PORT
    data_port: int = DEFAULT_DATA_PORT
    multicast_group: str | None = DEFAULT_GROUP  # None: unicast to each connected client
    rate_hz: float = 100.0
    noise_m: float = 0.001
    noise_rad: float = 0.001
    body_name: str = "go2w"
    body_id: int = 1
    client_timeout_s: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.rate_hz <= 1000:
            raise ValueError(f"NatNet rate {self.rate_hz!r} Hz must be in (0, 1000]")
        if self.noise_m < 0 or self.noise_rad < 0 or not (math.isfinite(self.noise_m) and math.isfinite(self.noise_rad)):
            raise ValueError("NatNet noise must be finite and >= 0")
        for port in (self.command_port, self.data_port):
            if not 0 < port < 65536:
                raise ValueError(f"NatNet port {port!r} must be in 1..65535")


def noisy_pose(rng: np.random.Generator, position, quaternion, noise_m: float, noise_rad: float):
    """The pose as a mocap system measures it: position + N(0, noise_m) per axis, orientation
    turned by a small rotation of N(0, noise_rad) per axis (applied in the world frame)."""
    p = np.asarray(position, dtype=float) + (rng.normal(0.0, noise_m, 3) if noise_m > 0 else 0.0)
    q = np.asarray(quaternion, dtype=float)
    if noise_rad > 0:
        rv = rng.normal(0.0, noise_rad, 3)
        angle = float(np.linalg.norm(rv))
        if angle > 0:
            axis = rv / angle
            dq = np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]
            w1, x1, y1, z1 = dq
            w2, x2, y2, z2 = q
            q = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                          w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    return p, q / np.linalg.norm(q)


class NatNetServer:
    """The server: a command thread answering requests, and `publish` sending frames (called
    by the simulator's stepping thread, so a frame leaves the moment its pose is known)."""

    def __init__(self, config: NatNetConfig = NatNetConfig()):
        self.config = c = config
        self.body = wire.RigidBodyModel(c.body_name, c.body_id, TRUNK_MARKERS)
        self._rng = np.random.default_rng(c.seed)
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self._cmd.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._cmd.bind((c.address, c.command_port))
        self._cmd.settimeout(0.1)  # so the command thread sees close() within 0.1 s
        self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self._data.bind((c.address, 0))
        if c.multicast_group:
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(c.address))
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)  # the lab's subnet only
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)  # clients on this host too
        self._clients: dict[tuple[str, int], float] = {}  # unicast client -> monotonic time last heard
        self._lock = threading.Lock()
        self._frame_no = 0
        self._next_t: float | None = None
        self._last_packet: bytes | None = None
        self._tracking = True
        self._frozen = self._silent = False
        self.stats = {"frames": 0, "sent": 0, "requests": 0, "connects": 0, "modeldefs": 0, "unrecognized": 0,
                      "send_errors": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="natnet-server", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ test hooks

    def set_tracking(self, valid: bool) -> None:
        self._tracking = bool(valid)

    def freeze(self) -> None:
        self._frozen = True

    def silence(self) -> None:
        self._silent = True

    def resume(self) -> None:
        self._frozen = self._silent = False

    # ------------------------------------------------------------------ frames

    def due(self, t: float) -> bool:
        """True when simulated time t has reached the next frame (rate_hz of simulated time)."""
        if self._next_t is None:
            self._next_t = t
        return t >= self._next_t - 1e-9

    def publish(self, t: float, position, quaternion) -> bool:
        """Send the frame of simulated time t if one is due; True if a new frame went out (a
        frozen server's repeat is not one)."""
        if not self.due(t):
            return False
        period = 1.0 / self.config.rate_hz
        while self._next_t <= t + 1e-9:  # the next frame on the fixed grid: a late call does not shift it
            self._next_t += period
        if self._silent:
            return False
        if self._frozen and self._last_packet is not None:
            self._send_frame(self._last_packet)
            return False
        c = self.config
        if self._tracking:
            p, q = noisy_pose(self._rng, position, quaternion, c.noise_m, c.noise_rad)
            sample = wire.RigidBodySample(c.body_id, tuple(float(x) for x in p), tuple(float(x) for x in q),
                                          valid=True, mean_error_m=max(c.noise_m, 1e-4))
        else:
            sample = wire.RigidBodySample(c.body_id, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), valid=False)
        self._frame_no += 1
        pkt = wire.frame_of_data(self._frame_no, t, (self.body,), (sample,), stamp_ticks=time.monotonic_ns())
        self._last_packet = pkt
        self.stats["frames"] += 1
        self._send_frame(pkt)
        return True

    def _send_frame(self, pkt: bytes) -> None:
        c = self.config
        if c.multicast_group:
            targets = [(c.multicast_group, c.data_port)]
            sock = self._data
        else:
            now = time.monotonic()
            with self._lock:
                for addr in [a for a, at in self._clients.items() if now - at > c.client_timeout_s]:
                    del self._clients[addr]
                targets = list(self._clients)
            sock = self._cmd  # from the port the client talks to, where it listens in unicast
        for addr in targets:
            try:
                sock.sendto(pkt, addr)
                self.stats["sent"] += 1
            except OSError:  # a blacked-out link: the frame is lost, as on a real network
                self.stats["send_errors"] += 1

    # ------------------------------------------------------------------ requests

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._cmd.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.05)  # the interface went down: try again, as a server keeps running
                continue
            self._answer(data, addr)

    def _answer(self, data: bytes, addr: tuple[str, int]) -> None:
        head = wire.parse_header(data)
        if head is None:
            return
        message_id, _ = head
        c = self.config
        reply = None
        self.stats["requests"] += 1
        if message_id == wire.CONNECT:
            self.stats["connects"] += 1
            self._heard(addr)
            reply = wire.server_info(c.data_port, c.multicast_group, CLOCK_HZ)
        elif message_id == wire.KEEPALIVE:
            self._heard(addr)
        elif message_id == wire.DISCONNECT:
            with self._lock:
                self._clients.pop(addr, None)
        elif message_id == wire.REQUEST_MODELDEF:
            self.stats["modeldefs"] += 1
            reply = wire.model_definitions((self.body,))
        elif message_id == wire.REQUEST_FRAMEOFDATA:
            reply = self._last_packet
        else:
            self.stats["unrecognized"] += 1
            reply = wire.unrecognized()
        if reply is not None:
            try:
                self._cmd.sendto(reply, addr)
            except OSError:
                self.stats["send_errors"] += 1

    def _heard(self, addr: tuple[str, int]) -> None:
        if self.config.multicast_group is None:
            with self._lock:
                self._clients[addr] = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._cmd.close()
        self._data.close()
