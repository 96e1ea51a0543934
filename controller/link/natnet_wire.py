"""OptiTrack NatNet 4.1 packets, built as a Motive server sends them (pure functions, no sockets).

Our own encoding, written from the protocol's published facts (NatNet SDK documentation, and
the layout the `natnet` client on PyPI parses):
  * every packet: u16 message id, u16 payload size, payload; little-endian throughout;
  * ids: CONNECT 0 -> SERVERINFO 1; REQUEST 2 -> RESPONSE 3; REQUEST_MODELDEF 4 -> MODELDEF 5;
    REQUEST_FRAMEOFDATA 6 -> FRAMEOFDATA 7; DISCONNECT 9; KEEPALIVE 10; an unknown request is
    answered UNRECOGNIZED_REQUEST 100;
  * SERVERINFO: application name (256 bytes, NUL padded), server version and NatNet version
    (4 bytes each), then the connection info of sSender_Server: high-resolution clock
    frequency (u64), data port (u16), multicast (u8), multicast group (4 bytes);
  * from NatNet 4.1 on, each data set of a MODELDEF and each section of a frame carries its
    size in bytes after its type or count (so a client can skip what it does not know);
  * a frame: frame number, marker sets, legacy unlabeled markers, rigid bodies, skeletons,
    assets (4.1), labeled markers, force plates, devices, then the suffix: timecode, subframe,
    timestamp (f64, seconds since the server started), three high-resolution stamps (u64:
    camera mid-exposure, data received, transmit, in ticks of the clock frequency), the
    precision (PTP) timestamp's seconds and fraction (u32 each, 0 without an eSync), params (u16);
  * a rigid body in a frame: id, position (3 f32, metres), orientation (4 f32 x, y, z, w),
    mean marker error (f32, metres), params (u16, bit 0: tracking valid);
  * a rigid body's description (4.x): name, id, parent id (-1: none), offset (3 f32), then its
    markers: count, positions (relative to the body), active labels (u32, 0 passive), names.

Quaternions are (w, x, y, z) on our side, as everywhere in the project, and turned into NatNet's
(x, y, z, w) here only.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

CONNECT, SERVERINFO, REQUEST, RESPONSE = 0, 1, 2, 3
REQUEST_MODELDEF, MODELDEF, REQUEST_FRAMEOFDATA, FRAMEOFDATA = 4, 5, 6, 7
MESSAGESTRING, DISCONNECT, KEEPALIVE, UNRECOGNIZED_REQUEST = 8, 9, 10, 100

NATNET_VERSION = (4, 1, 0, 0)
SERVER_VERSION = (3, 1, 0, 0)  # Motive 3.1 streams NatNet 4.1
APP_NAME = "rollrace robot-sim"
MAX_PACKET = 65503  # a UDP datagram's payload; the u16 size field cannot say more anyway

DATASET_MARKERSET, DATASET_RIGIDBODY = 0, 1
RB_TRACKING_VALID = 0x01


@dataclass(frozen=True)
class RigidBodyModel:
    """A rigid body as Motive defines it: name, id and its markers in its own frame [m]."""

    name: str
    id: int
    markers: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class RigidBodySample:
    """One rigid body in one frame: world position [m], orientation (w, x, y, z)."""

    id: int
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    valid: bool = True
    mean_error_m: float = 0.0


def _cstr(s: str) -> bytes:
    return s.encode("utf-8") + b"\0"


def packet(message_id: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PACKET:
        raise ValueError(f"NatNet payload of {len(payload)} bytes does not fit a datagram")
    return struct.pack("<HH", message_id, len(payload)) + payload


def parse_header(data: bytes) -> tuple[int, bytes] | None:
    """(message id, payload) of a packet, or None when it is too short to be one."""
    if len(data) < 4:
        return None
    message_id, size = struct.unpack_from("<HH", data)
    return message_id, bytes(data[4:4 + size])


def server_info(data_port: int, multicast_group: str | None, clock_hz: int,
                app: str = APP_NAME) -> bytes:
    """SERVERINFO: who we are, the NatNet version frames are in, and where frames go."""
    name = app.encode("utf-8")[:255].ljust(256, b"\0")
    group = bytes(int(b) for b in (multicast_group or "0.0.0.0").split("."))
    payload = (name + bytes(SERVER_VERSION) + bytes(NATNET_VERSION)
               + struct.pack("<QHB", clock_hz, data_port, 1 if multicast_group else 0) + group)
    return packet(SERVERINFO, payload)


def _rigid_body_description(body: RigidBodyModel) -> bytes:
    n = len(body.markers)
    out = [_cstr(body.name), struct.pack("<Ii3f", body.id, -1, 0.0, 0.0, 0.0), struct.pack("<I", n)]
    out += [struct.pack("<3f", *m) for m in body.markers]
    out += [struct.pack("<I", 0) for _ in body.markers]  # passive markers: no active label
    out += [_cstr(f"Marker{i + 1}") for i in range(n)]
    return b"".join(out)


def _marker_set_description(body: RigidBodyModel) -> bytes:
    names = [_cstr(f"Marker{i + 1}") for i in range(len(body.markers))]
    return _cstr(body.name) + struct.pack("<I", len(names)) + b"".join(names)


def model_definitions(bodies: tuple[RigidBodyModel, ...]) -> bytes:
    """MODELDEF: a marker set and a rigid body per body, as Motive lists a rigid body's markers."""
    sets = [(DATASET_MARKERSET, _marker_set_description(b)) for b in bodies]
    sets += [(DATASET_RIGIDBODY, _rigid_body_description(b)) for b in bodies]
    payload = struct.pack("<I", len(sets)) + b"".join(struct.pack("<II", kind, len(d)) + d for kind, d in sets)
    return packet(MODELDEF, payload)


def _section(items: list[bytes]) -> bytes:
    body = b"".join(items)
    return struct.pack("<II", len(items), len(body)) + body


def quat_rotate(q_wxyz, v) -> np.ndarray:
    """v rotated by the unit quaternion q (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return rot @ np.asarray(v, dtype=float)


def frame_of_data(frame_number: int, timestamp_s: float, bodies: tuple[RigidBodyModel, ...],
                  samples: tuple[RigidBodySample, ...], stamp_ticks: int = 0) -> bytes:
    """FRAMEOFDATA of one mocap frame: each body's markers (where it is tracked) and pose.

    A body whose tracking is invalid is sent as Motive does, with the flag cleared and no pose
    (zeros), and its markers are left out of the frame."""
    by_id = {b.id: b for b in bodies}
    marker_sets, labeled, rigid = [], [], []
    for s in samples:
        model = by_id.get(s.id)
        markers = []
        if s.valid and model is not None:
            markers = [np.asarray(s.position) + quat_rotate(s.quaternion, m) for m in model.markers]
        if model is not None:
            marker_sets.append(_cstr(model.name) + struct.pack("<I", len(markers))
                               + b"".join(struct.pack("<3f", *m) for m in markers))
        for i, m in enumerate(markers):
            # a labeled marker's id: the model's id in the upper 16 bits, the marker's in the lower
            labeled.append(struct.pack("<I3ffHf", (s.id << 16) | (i + 1), *m, 0.014, 0x08, s.mean_error_m))
        if s.valid:
            w, x, y, z = s.quaternion
            pose = (*s.position, x, y, z, w)
        else:
            pose = (0.0,) * 6 + (1.0,)
        rigid.append(struct.pack("<I3f4ffH", s.id, *pose, s.mean_error_m if s.valid else 0.0,
                                 RB_TRACKING_VALID if s.valid else 0))
    payload = b"".join([
        struct.pack("<I", frame_number & 0xFFFFFFFF),
        _section(marker_sets),
        _section([]),  # legacy unlabeled markers
        _section(rigid),
        _section([]),  # skeletons
        _section([]),  # assets
        _section(labeled),
        _section([]),  # force plates
        _section([]),  # devices
        # suffix: no SMPTE timecode, the timestamp, three high-resolution stamps (the frame is
        # made, received and sent at once here), no precision (PTP) time, params 0 (not recording)
        struct.pack("<IIdQQQIIH", 0, 0, float(timestamp_s), stamp_ticks, stamp_ticks, stamp_ticks, 0, 0, 0),
    ])
    return packet(FRAMEOFDATA, payload)


def unrecognized() -> bytes:
    return packet(UNRECOGNIZED_REQUEST)
