"""The Go2-W's low-level DDS messages, in our own Python definitions (cyclonedds IDL types).

Wire facts (Unitree's public `unitree_go` message set): the robot reads `LowCmd_` on
`rt/lowcmd` and publishes `LowState_` on `rt/lowstate` at 500 Hz. Each has 20 motor slots:
0-11 the legs (FR, FL, RR, RL x hip, thigh, calf), 12-15 the wheels (FR, FL, RR, RL). A command
starts with head 0xFE 0xEF, level_flag 0xFF (low level); a motor slot with mode 0x01 runs the
firmware's PD, tau = tau_ff + kp (q - q_m) + kd (dq - dq_m). The robot drops a command whose
`crc` is not the CRC-32 (polynomial 0x04C11DB7, initial value 0xFFFFFFFF, MSB first, no final
xor) of the command laid out as the firmware's C struct (natural alignment, little-endian),
taken over its 32-bit words without the last one (the crc itself).

Motion capture is ours: `MocapState_` on `rt/rollrace/mocap` carries the trunk's pose and
twist (a lab bridge fills it from the mocap system; `rollrace robot-sim` from MuJoCo).
"""

# no `from __future__ import annotations`: cyclonedds reads the field types at run time
import struct
from dataclasses import dataclass, field

import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int8, int16, int32, uint8, uint16, uint32

LOWCMD_TOPIC = "rt/lowcmd"
LOWSTATE_TOPIC = "rt/lowstate"
MOCAP_TOPIC = "rt/rollrace/mocap"
N_MOTORS = 20  # slots in the message; the Go2-W uses 16
HEAD = (0xFE, 0xEF)
LEVEL_LOW = 0xFF
MODE_PD = 0x01  # the motor runs the firmware PD on (q, dq, kp, kd, tau)
MODE_OFF = 0x00


def _zeros(n: int):
    return field(default_factory=lambda: [0] * n)


@dataclass
class MotorCmd_(IdlStruct, typename="unitree_go.msg.dds_.MotorCmd_"):
    mode: uint8 = 0
    q: float32 = 0.0
    dq: float32 = 0.0
    tau: float32 = 0.0
    kp: float32 = 0.0
    kd: float32 = 0.0
    reserve: array[uint32, 3] = _zeros(3)


@dataclass
class BmsCmd_(IdlStruct, typename="unitree_go.msg.dds_.BmsCmd_"):
    off: uint8 = 0
    reserve: array[uint8, 3] = _zeros(3)


@dataclass
class LowCmd_(IdlStruct, typename="unitree_go.msg.dds_.LowCmd_"):
    head: array[uint8, 2] = field(default_factory=lambda: list(HEAD))
    level_flag: uint8 = LEVEL_LOW
    frame_reserve: uint8 = 0
    sn: array[uint32, 2] = _zeros(2)
    version: array[uint32, 2] = _zeros(2)
    bandwidth: uint16 = 0
    motor_cmd: array[MotorCmd_, 20] = field(default_factory=lambda: [MotorCmd_() for _ in range(N_MOTORS)])
    bms_cmd: BmsCmd_ = field(default_factory=BmsCmd_)
    wireless_remote: array[uint8, 40] = _zeros(40)
    led: array[uint8, 12] = _zeros(12)
    fan: array[uint8, 2] = _zeros(2)
    gpio: uint8 = 0
    reserve: uint32 = 0
    crc: uint32 = 0


@dataclass
class IMUState_(IdlStruct, typename="unitree_go.msg.dds_.IMUState_"):
    quaternion: array[float32, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])  # w, x, y, z
    gyroscope: array[float32, 3] = _zeros(3)  # body frame [rad/s]
    accelerometer: array[float32, 3] = _zeros(3)  # body frame specific force [m/s^2]
    rpy: array[float32, 3] = _zeros(3)
    temperature: int8 = 0


@dataclass
class MotorState_(IdlStruct, typename="unitree_go.msg.dds_.MotorState_"):
    mode: uint8 = 0
    q: float32 = 0.0
    dq: float32 = 0.0
    ddq: float32 = 0.0
    tau_est: float32 = 0.0
    q_raw: float32 = 0.0
    dq_raw: float32 = 0.0
    ddq_raw: float32 = 0.0
    temperature: int8 = 0
    lost: uint32 = 0
    reserve: array[uint32, 2] = _zeros(2)


@dataclass
class BmsState_(IdlStruct, typename="unitree_go.msg.dds_.BmsState_"):
    version_high: uint8 = 0
    version_low: uint8 = 0
    status: uint8 = 0
    soc: uint8 = 0
    current: int32 = 0
    cycle: uint16 = 0
    bq_ntc: array[int8, 2] = _zeros(2)
    mcu_ntc: array[int8, 2] = _zeros(2)
    cell_vol: array[uint16, 15] = _zeros(15)


@dataclass
class LowState_(IdlStruct, typename="unitree_go.msg.dds_.LowState_"):
    head: array[uint8, 2] = field(default_factory=lambda: list(HEAD))
    level_flag: uint8 = 0
    frame_reserve: uint8 = 0
    sn: array[uint32, 2] = _zeros(2)
    version: array[uint32, 2] = _zeros(2)
    bandwidth: uint16 = 0
    imu_state: IMUState_ = field(default_factory=IMUState_)
    motor_state: array[MotorState_, 20] = field(default_factory=lambda: [MotorState_() for _ in range(N_MOTORS)])
    bms_state: BmsState_ = field(default_factory=BmsState_)
    foot_force: array[int16, 4] = _zeros(4)  # FR, FL, RR, RL
    foot_force_est: array[int16, 4] = _zeros(4)
    tick: uint32 = 0  # [ms]
    wireless_remote: array[uint8, 40] = _zeros(40)
    bit_flag: uint8 = 0
    adc_reel: float32 = 0.0
    temperature_ntc1: int8 = 0
    temperature_ntc2: int8 = 0
    power_v: float32 = 0.0
    power_a: float32 = 0.0
    fan_frequency: array[uint16, 4] = _zeros(4)
    reserve: uint32 = 0
    crc: uint32 = 0


@dataclass
class MocapState_(IdlStruct, typename="rollrace.msg.dds_.MocapState_"):
    """The trunk as the mocap system sees it: world position, orientation, world linear velocity,
    body angular velocity, and the time of the measurement [s]."""

    stamp: float64 = 0.0
    position: array[float64, 3] = _zeros(3)
    quaternion: array[float64, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])  # w, x, y, z
    velocity: array[float64, 3] = _zeros(3)
    angular_velocity: array[float64, 3] = _zeros(3)


# --------------------------------------------------------------------------- the command's CRC

# The firmware's C struct: head[2], level_flag, frame_reserve, sn[2], version[2], bandwidth,
# 2 pad bytes, 20 x (mode, 3 pad, q, dq, tau, kp, kd, reserve[3]), bms (off, reserve[3]),
# wireless_remote[40], led[12], fan[2], gpio, 1 pad byte, reserve, crc: 812 bytes.
_HEAD_FMT = "<2BBB2I2IH2x"
_MOTOR_FMT = "<B3x5f3I"
_TAIL_FMT = "<B3B40B12B2BBxII"
LOWCMD_C_SIZE = struct.calcsize(_HEAD_FMT) + N_MOTORS * struct.calcsize(_MOTOR_FMT) + struct.calcsize(_TAIL_FMT)


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        c = byte << 24
        for _ in range(8):
            c = ((c << 1) ^ 0x04C11DB7) if c & 0x80000000 else (c << 1)
        table.append(c & 0xFFFFFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc32_words(words_be: bytes) -> int:
    """The firmware's CRC over 32-bit words fed most significant bit first (bytes given big-endian)."""
    crc = 0xFFFFFFFF
    table = _CRC_TABLE
    for b in words_be:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[(crc >> 24) ^ b]
    return crc


def pack_lowcmd(cmd: LowCmd_) -> bytes:
    """The command as the firmware's C struct (812 bytes, little-endian)."""
    parts = [struct.pack(_HEAD_FMT, *cmd.head, cmd.level_flag, cmd.frame_reserve, *cmd.sn, *cmd.version,
                         cmd.bandwidth)]
    for m in cmd.motor_cmd:
        parts.append(struct.pack(_MOTOR_FMT, m.mode, m.q, m.dq, m.tau, m.kp, m.kd, *m.reserve))
    parts.append(struct.pack(_TAIL_FMT, cmd.bms_cmd.off, *cmd.bms_cmd.reserve, *cmd.wireless_remote, *cmd.led,
                             *cmd.fan, cmd.gpio, cmd.reserve, cmd.crc))
    return b"".join(parts)


def lowcmd_crc(cmd: LowCmd_) -> int:
    raw = pack_lowcmd(cmd)[:-4]  # every word but the crc
    words = np.frombuffer(raw, dtype="<u4")
    return crc32_words(words.astype(">u4").tobytes())


def sign(cmd: LowCmd_) -> LowCmd_:
    cmd.crc = lowcmd_crc(cmd)
    return cmd


def crc_ok(cmd: LowCmd_) -> bool:
    return cmd.crc == lowcmd_crc(cmd)


# --------------------------------------------------------------------------- joint targets <-> messages


def lowcmd_from_targets(q_des, qd_des, kp, kd, tau_ff=None, n_joints: int = 16) -> LowCmd_:
    """A signed command: the first n_joints slots run the PD on the given targets (SDK order),
    the rest are off. q_des may hold only the 12 legs (wheels: q = 0 with kp = 0)."""
    q_des = np.concatenate([np.asarray(q_des, float), np.zeros(n_joints - len(q_des))])
    tau_ff = np.zeros(n_joints) if tau_ff is None else np.asarray(tau_ff, float)
    cmd = LowCmd_()
    for i in range(n_joints):
        cmd.motor_cmd[i] = MotorCmd_(mode=MODE_PD, q=float(q_des[i]), dq=float(qd_des[i]), tau=float(tau_ff[i]),
                                     kp=float(kp[i]), kd=float(kd[i]))
    return sign(cmd)


def damping_cmd(kd: float, n_joints: int = 16) -> LowCmd_:
    """A signed command that only damps every joint (kp = 0, dq = 0): a soft stop."""
    cmd = LowCmd_()
    for i in range(n_joints):
        cmd.motor_cmd[i] = MotorCmd_(mode=MODE_PD, kd=float(kd))
    return sign(cmd)
