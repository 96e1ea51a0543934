"""Raceline benchmark: cold solves of a track (no cache) vs the same NLP from a naive guess.

Every solve builds the NLP from scratch (CasADi derivatives included), as `rollrace raceline`
does. The first solve of the process also loads the IPOPT plugin; it is reported on its own.
Warm-start and naive solves alternate so that a busy machine slows both alike.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from controller.params import Params

GOAL_S = 5.0


def _resolve(track_path: str) -> Path:
    p = Path(track_path)
    if not p.exists() and not p.is_absolute():
        repo = Path(__file__).resolve().parents[1] / p  # `rollrace bench` from another directory
        if repo.exists():
            return repo
    return p


def bench_raceline(track_path: str = "tracks/l_track.json", runs: int = 3, params: Params = Params()) -> dict:
    from controller.raceline.solve import RADAU_DEGREE, nlp_grid, optimize_raceline
    from controller.raceline.warm_start import warm_guess
    from controller.track.geometry import load_track

    track = load_track(_resolve(track_path))
    warm_t, naive_t, warm_it, naive_it = [], [], [], []
    for _ in range(runs):
        for guess, times, its in (("warm", warm_t, warm_it), ("naive", naive_t, naive_it)):
            t0 = time.perf_counter()
            rl = optimize_raceline(track, params, initial_guess=guess)
            times.append(time.perf_counter() - t0)
            its.append(rl.iterations)
            if guess == "warm":
                lap = rl.lap_time_s
            else:
                lap_naive = rl.lap_time_s

    # The warm-start stage alone, on the nodes the NLP uses.
    grid, d = nlp_grid(track, params), RADAU_DEGREE
    stage = []
    for _ in range(5):
        t0 = time.perf_counter()
        warm_guess(*grid.center, grid.n_lo[::d], grid.n_hi[::d], params)
        stage.append(time.perf_counter() - t0)

    median, naive_median = statistics.median(warm_t), statistics.median(naive_t)
    return {
        "median_s": median,
        "min_s": min(warm_t),
        "first_s": warm_t[0],
        "runs": runs,
        "lap_time_s": lap,
        "goal_s": GOAL_S,
        "ok": median <= GOAL_S,
        "n_intervals": grid.n_int,
        "collocation": f"radau-{RADAU_DEGREE}",
        "iterations": int(statistics.median(warm_it)),
        "warm_start_s": statistics.median(stage),
        "naive_median_s": naive_median,
        "naive_iterations": int(statistics.median(naive_it)),
        "naive_lap_time_s": lap_naive,
        "naive_over_warm": naive_median / median,
    }
