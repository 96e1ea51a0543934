"""The training env's commands u = [a_x, M_psi, M_theta] over the MPC's operating envelope.

Two sources, mixed per command by EnvConfig.trace_share:
  (a) the MPC's own: `record_mpc_traces` drives the MPC round the L-track on the bicycle plant
      (controller.loop.run_laps, roll ON and roll OFF, as the paper's experiments do) and keeps
      the command the low level got at every 50 Hz tick; the env replays random windows of them
      (`sample_windows`, `trace_commands`), so the policy sees the MPC's real mix of braking,
      turning and leaning, with its timing;
  (b) uniform over EnvConfig's ranges (`sample_uniform`), each held for a random interval
      (`sample_hold_steps`), so it also sees combinations a lap does not contain.
The traces are computed here (a few seconds) and cached as .npz under a directory the caller
names; nothing is downloaded. Everything else is pure, seeded NumPy.

`guard_a_x` keeps the speed inside the MPC's bounds [v_min, v_max]: the MPC never asks a robot
at v_max to speed up nor one below v_min to brake, and neither does the env.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.params import Params, ParamsError, to_dict

L_TRACK = Path(__file__).resolve().parents[2] / "tracks" / "l_track.json"
_COLUMNS = ("a_x_cmd", "m_psi_cmd", "m_theta_cmd")


@dataclass(frozen=True)
class Traces:
    """Commands recorded at the policy rate: u (N, 3), the speed v (N,) when each was given, and
    segment (N,) numbering the runs (a window never spans two)."""

    u: np.ndarray
    v: np.ndarray
    segment: np.ndarray
    dt: float  # sample period [s]

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """(start index, length) of each run."""
        starts = np.flatnonzero(np.r_[True, np.diff(self.segment) != 0])
        lengths = np.diff(np.r_[starts, len(self.segment)])
        return starts, lengths


def traces_key(params: Params, track_text: str, laps: int) -> str:
    blob = json.dumps({"params": to_dict(params), "track": track_text, "laps": laps}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def save_traces(traces: Traces, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.stem}.tmp.npz")  # numpy would append .npz to any other suffix
    np.savez(tmp, u=traces.u, v=traces.v, segment=traces.segment, dt=traces.dt)
    tmp.replace(p)
    return p


def load_traces(path: str | Path) -> Traces:
    p = Path(path)
    try:
        with np.load(p) as f:
            t = Traces(u=np.asarray(f["u"], float), v=np.asarray(f["v"], float),
                       segment=np.asarray(f["segment"], int), dt=float(f["dt"]))
    except (OSError, KeyError, ValueError) as exc:
        raise ParamsError(f"{p}: not a command trace file ({' '.join(str(exc).split())})") from None
    if t.u.ndim != 2 or t.u.shape[1] != 3 or len(t.u) == 0 or len(t.v) != len(t.u) or len(t.segment) != len(t.u):
        raise ParamsError(f"{p}: a trace file needs u (N, 3), v (N,) and segment (N,), N > 0")
    return t


def record_mpc_traces(cache_dir: str | Path, params: Params = Params(), laps: int = 2,
                      track_path: str | Path = L_TRACK) -> Path:
    """The cached trace file of (params, track, laps) under cache_dir, recorded first if absent:
    `laps` laps with roll ON and `laps` with roll OFF on the bicycle plant."""
    from controller.loop import run_laps
    from controller.plants.bicycle import BicyclePlant
    from controller.raceline.cache import cached_raceline
    from controller.track.geometry import load_track

    cache = Path(cache_dir)
    track_text = Path(track_path).read_text()
    path = cache / f"mpc_traces_{traces_key(params, track_text, laps)}.npz"
    if path.is_file():
        return path
    track = load_track(Path(track_path))
    raceline = cached_raceline(track, params, cache_dir=cache / "racelines")
    us, vs, segs = [], [], []
    for k, roll in enumerate((True, False)):
        res = run_laps(track, raceline, BicyclePlant(params), params, roll=roll, laps=laps)
        s = res.samples
        us.append(np.stack([s[c] for c in _COLUMNS], axis=1))
        vs.append(np.asarray(s["v"], float))
        segs.append(np.full(len(vs[-1]), k))
    dt = 1.0 / params.rates.policy_hz
    return save_traces(Traces(np.concatenate(us), np.concatenate(vs), np.concatenate(segs), dt), path)


def find_traces(cache_dir: str | Path) -> Path | None:
    """The newest trace file under cache_dir, None when there is none."""
    files = sorted(Path(cache_dir).glob("mpc_traces_*.npz"), key=lambda p: p.stat().st_mtime)
    return files[-1] if files else None


# --------------------------------------------------------------------------- sampling (pure)


def sample_hold_steps(rng: np.random.Generator, n: int, resample_s, dt: float) -> np.ndarray:
    """(n,) policy steps each new command is held: U(resample_s) seconds, at least one step."""
    lo, hi = resample_s
    return np.maximum(1, np.round(rng.uniform(lo, hi, n) / dt)).astype(int)


def sample_uniform(rng: np.random.Generator, n: int, ranges) -> np.ndarray:
    """(n, 3) commands uniform in ranges (3, 2) [low, high]."""
    r = np.asarray(ranges, dtype=float)
    return rng.uniform(r[:, 0], r[:, 1], size=(n, 3))


def sample_windows(rng: np.random.Generator, n: int, traces: Traces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, length, offset) per draw: a run chosen by its length, a random first sample in it."""
    starts, lengths = traces.segments()
    seg = rng.choice(len(starts), size=n, p=lengths / lengths.sum())
    offset = (rng.uniform(0.0, 1.0, n) * lengths[seg]).astype(int)
    return starts[seg], lengths[seg], offset


def trace_commands(traces: Traces, start, length, k) -> np.ndarray:
    """(n, 3) the trace command k samples (a float: the env advances it by its dt / traces.dt
    per step) into each run from `start`; past the run's end it wraps round to the run's start
    (a lap's end meets the next lap's start)."""
    i = np.floor(np.asarray(k, dtype=float) + 1e-9).astype(int)
    return traces.u[np.asarray(start) + i % np.asarray(length)]


def guard_a_x(u, v, v_min: float, v_max: float) -> np.ndarray:
    """u with a_x >= 0 where v < v_min and a_x <= 0 where v > v_max."""
    out = np.array(u, dtype=float, copy=True)
    v = np.asarray(v, dtype=float)
    out[..., 0] = np.where(v < v_min, np.maximum(out[..., 0], 0.0), out[..., 0])
    out[..., 0] = np.where(v > v_max, np.minimum(out[..., 0], 0.0), out[..., 0])
    return out
