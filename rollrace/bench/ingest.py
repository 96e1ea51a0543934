"""Telemetry ingest benchmark: how many 50 Hz samples per second `Store.add_lap` commits.

    python -m server.db.bench [URL] [N_SAMPLES]     # default: a temporary SQLite file

Laps of 400 samples (8 s at 50 Hz, the L-track's lap), each committed with its lap row in
one transaction, as the run manager does. It writes into a track and run of its own and
deletes them afterwards; on an empty URL it uses a throw-away SQLite file.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import uuid
from pathlib import Path

from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.store import Store

SAMPLES_PER_LAP = 400


def synthetic_lap(lap: int, n: int = SAMPLES_PER_LAP, wheel_loads: bool = True) -> tuple[dict, dict]:
    """A lap row and n samples of plausible telemetry (circle at 1.5 m/s, 50 Hz)."""
    t0 = (lap - 1) * n * 0.02
    cols: dict[str, list[float]] = {c: [] for c in SAMPLE_COLUMNS}
    if wheel_loads:
        cols.update({c: [] for c in WHEEL_COLUMNS})
    for i in range(n):
        t = t0 + i * 0.02
        th = 1.25 * t
        row = {
            "t": t, "x": 1.2 * math.sin(th), "y": 1.2 * (1 - math.cos(th)), "psi": th, "psi_dot": 1.25,
            "theta": -0.05, "theta_dot": 0.0, "v": 1.5, "beta": 0.01, "a_y": 1.875, "ltr": 0.3 + 0.01 * math.sin(t),
            "theta_star": -0.19, "progress_m": 1.5 * t, "cte": 0.02 * math.sin(3 * t), "a_x_cmd": 0.1,
            "m_psi_cmd": 0.5, "m_theta_cmd": -0.2, "lean_target": -0.05, "solve_ms": 4.2,
            "load_fr": 30.0, "load_fl": 45.0, "load_rr": 30.0, "load_rl": 45.0,
        }  # fmt: skip
        for c in cols:
            cols[c].append(row[c])
    lap_row = {"lap": lap, "time_s": n * 0.02, "mean_speed_mps": 1.5, "peak_speed_mps": 1.5,
               "mean_lateral_accel_mps2": 1.875, "peak_lateral_accel_mps2": 1.875, "mean_abs_cte_m": 0.013,
               "peak_abs_cte_m": 0.02, "mean_abs_ltr": 0.3, "peak_abs_ltr": 0.31}  # fmt: skip
    return lap_row, cols


def bench_ingest(url: str | None = None, n_samples: int = 20000) -> float:
    """Samples per second committed by add_lap (lap row + samples, one transaction per lap)."""
    tmp = None
    if not url:
        tmp = tempfile.TemporaryDirectory()
        url = f"sqlite:///{Path(tmp.name) / 'bench.db'}"
    store = Store(url)
    try:
        track = store.create_track(f"bench-{uuid.uuid4().hex[:12]}", {"width_m": 1.0, "segments": [[1.0, 0.0]]})
        run = store.create_run(track["id"], "bicycle", True, 1, None, 0, {}, "bench")
        n_laps = max(1, math.ceil(n_samples / SAMPLES_PER_LAP))
        laps = [synthetic_lap(k + 1) for k in range(n_laps)]  # built before the clock starts
        t0 = time.perf_counter()
        for lap_row, cols in laps:
            store.add_lap(run["id"], lap_row, cols)
        elapsed = time.perf_counter() - t0
        store.set_run_status(run["id"], "completed")
        store.delete_run(run["id"])
        store.delete_track(track["id"])
        return n_laps * SAMPLES_PER_LAP / elapsed
    finally:
        store.close()
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else None
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 20000
    rate = bench_ingest(target, n)
    print(f"{rate:,.0f} samples/s ({rate / 50:,.0f}x real time at 50 Hz)")
