"""The workstation <-> robot messages of the on-board split (cyclonedds IDL types, our own).

  * `Plan_` on `rt/rollrace/onboard/plan` (workstation -> robot, 10 Hz, newest only): the MPC's inputs
    U (N x 3) and predicted states Z ((N + 1) x 8), stamped with the wall-clock time (epoch
    seconds) of the state it starts from; the robot applies the input for "now" as the loop
    does (clocks synchronised, e.g. chrony, as the paper's OptiTrack set-up needs anyway);
  * `RunStart_` on `rt/rollrace/onboard/run` (reliable, the newest kept for a late reader): a run's id,
    roll flag and what the robot needs for it (parameters, the robot's leg geometry and motor
    limits as the workstation measured them off the MJCF: the robot needs no MuJoCo);
  * `Control_` on `rt/rollrace/onboard/control` (reliable): "end" (the soft stop) or "estop" (damping
    at once) for a run;
  * `Guard_` on `rt/rollrace/onboard/guard` (robot -> workstation, reliable): "ready" (stood up, waiting
    for plans), "plan_timeout", "stopped" (braked, now damped), "estop", "end" (the soft stop
    begins), "link_lost" (the robot's own streams), "ended" (with the run's figures), "refused".
"""

# no `from __future__ import annotations`: cyclonedds reads the field types at run time
import json
from dataclasses import asdict, dataclass, field

import numpy as np
from cyclonedds.qos import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32

PLAN_TOPIC = "rt/rollrace/onboard/plan"  # not rt/rollrace/plan: that is ROS 2's /rollrace/plan (a Path)
RUN_TOPIC = "rt/rollrace/onboard/run"
CONTROL_TOPIC = "rt/rollrace/onboard/control"
GUARD_TOPIC = "rt/rollrace/onboard/guard"

# Control and guard messages must arrive (a write blocks at most 0.1 s [ns]); a reader that joins
# late still gets the run's start.
RELIABLE_QOS = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(16))
LATCHED_QOS = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(1),
                  Policy.Durability.TransientLocal)
N_U, N_Z = 3, 8


@dataclass
class Plan_(IdlStruct, typename="rollrace.msg.dds_.Plan_"):
    run_id: int32 = 0
    seq: uint32 = 0
    stamp: float64 = 0.0  # epoch seconds of the state Z[0]
    dt: float64 = 0.1
    u: sequence[float64] = field(default_factory=list)  # N x 3, row-major
    z: sequence[float64] = field(default_factory=list)  # (N + 1) x 8


@dataclass
class RunStart_(IdlStruct, typename="rollrace.msg.dds_.RunStart_"):
    run_id: int32 = 0
    roll: uint8 = 1
    config: str = "{}"  # JSON: params, geometry, tau_max


@dataclass
class Control_(IdlStruct, typename="rollrace.msg.dds_.Control_"):
    run_id: int32 = 0
    kind: str = ""  # "end" | "estop"
    stamp: float64 = 0.0


@dataclass
class Guard_(IdlStruct, typename="rollrace.msg.dds_.Guard_"):
    run_id: int32 = 0
    kind: str = ""  # see the module's docstring
    stamp: float64 = 0.0
    detail: str = ""


@dataclass(frozen=True)
class OnboardPlan:
    """A received plan: what controller.mpc.worker.Plan is, on the robot's clock."""

    stamp: float
    dt: float
    U: np.ndarray
    Z: np.ndarray
    seq: int

    def command_at(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """(u_{k+j|k}, z_{k+j+1|k}) at wall time `now` (held past the plan's end)."""
        j = int(np.floor((now - self.stamp) / self.dt + 1e-9))
        j = min(max(j, 0), len(self.U) - 1)
        return self.U[j], self.Z[j + 1]

    def state_at(self, now: float) -> np.ndarray:
        s = min(max((now - self.stamp) / self.dt, 0.0), len(self.Z) - 1.0)
        j = min(int(np.floor(s)), len(self.Z) - 2)
        a = s - j
        return (1.0 - a) * self.Z[j] + a * self.Z[j + 1]


def plan_msg(run_id: int, seq: int, stamp: float, dt: float, U, Z) -> Plan_:
    U, Z = np.asarray(U, dtype=float), np.asarray(Z, dtype=float)
    return Plan_(run_id=int(run_id), seq=int(seq) & 0xFFFFFFFF, stamp=float(stamp), dt=float(dt),
                 u=U.ravel().tolist(), z=Z.ravel().tolist())


def plan_of(msg: Plan_) -> OnboardPlan | None:
    """The plan of a message, or None when its arrays do not fit together (refused, not guessed)."""
    u, z = np.asarray(msg.u, dtype=float), np.asarray(msg.z, dtype=float)
    if u.size == 0 or u.size % N_U or z.size != (u.size // N_U + 1) * N_Z or not msg.dt > 0:
        return None
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(z))):
        return None
    return OnboardPlan(float(msg.stamp), float(msg.dt), u.reshape(-1, N_U), z.reshape(-1, N_Z), int(msg.seq))


def run_config(params_dict: dict, geometry, tau_max) -> str:
    """RunStart_.config: the run's parameters (controller.params.to_dict), the leg geometry and
    the motor torque limits."""
    return json.dumps({"params": params_dict, "geometry": asdict(geometry),
                       "tau_max": [float(x) for x in np.asarray(tau_max, dtype=float)]})


def read_config(text: str):
    """(Params, LegGeometry, tau_max) of a RunStart_.config; ValueError if it does not parse."""
    from controller.params import ParamsError, Params, with_overrides
    from controller.robot.legs import LegGeometry

    try:
        doc = json.loads(text)
        params = with_overrides(Params(), doc["params"])
        g = doc["geometry"]
        geometry = LegGeometry(**{k: tuple(v) if isinstance(v, list) else v for k, v in g.items()})
        tau = np.asarray(doc["tau_max"], dtype=float)
    except (ValueError, KeyError, TypeError, ParamsError) as exc:
        raise ValueError(f"a run start the robot cannot read: {exc}") from None
    if tau.shape != (16,):
        raise ValueError(f"a run start the robot cannot read: {tau.size} torque limits, not 16")
    return params, geometry, tau
