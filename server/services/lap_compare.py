"""Compare any number of laps of any runs against one reference lap, at equal distance.

Pure functions over run documents (server.services.documents.run_document: meta, samples, track):
laps are re-segmented from the samples as controller.laps.compare does, so lap numbers and
times are the A/B comparison's. Every lap is sampled on one grid of the fraction of the lap
u in [0, 1]; at u the reference has driven u L_ref, lap i u L_i. On one track that is equal
distance; across track versions of other lengths it is distance normalised to the reference
lap's length (the answer says so). Sectors are the compare page's: n of equal distance, the
last one taking what the lap time leaves. The theoretical best lap is the sum of the best
sector of each sector, its trace assembled from those sectors' laps.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping, Sequence

import numpy as np

from controller import channel_math
from controller.jsonsafe import clean
from controller.laps import LapsError, in_laps, lap_table, timed_run
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from controller.track.geometry import track_from_dict
from server.errors import InvalidInput

# The telemetry channels of channel math: every recorded column, the wheel loads where the
# plant measures them (controller.telemetry); not the store's bookkeeping (lap).
MATH_CHANNELS: tuple[str, ...] = (*SAMPLE_COLUMNS, *WHEEL_COLUMNS)
MAX_RUNS = 20
MAX_LAPS = 40
OUTLINE_POINTS = 400  # points per track edge sent to a page (a canvas map needs no more)
LENGTH_RTOL = 1e-6  # track lengths closer than this are one length: no normalisation

Pick = tuple[int, int]  # (run id, lap)


def parse_picks(text: str | None, what: str = "laps") -> list[Pick]:
    """'3:1,5:2' -> [(3, 1), (5, 2)], duplicates dropped in order (InvalidInput, one line)."""
    out: list[Pick] = []
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        run, sep, lap = part.partition(":")
        try:
            pick = (int(run), int(lap))
        except ValueError:
            pick = None
        if not sep or pick is None or pick[0] < 1 or pick[1] < 1:
            raise InvalidInput(f"{what}: '{part[:40]}' is not RUN:LAP (e.g. 3:1)")
        if pick not in out:
            out.append(pick)
    return out


def parse_runs(text: str | None) -> list[int]:
    out: list[int] = []
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or int(part) < 1:
            raise InvalidInput(f"runs: '{part[:40]}' is not a run id")
        if int(part) not in out:
            out.append(int(part))
    return out


@dataclass
class _Run:
    run_id: int
    meta: dict
    samples: dict
    laps: list  # controller.laps.Lap
    length: float
    p_max: np.ndarray
    table: dict  # lap -> lap_table row


def _prepare(run_id: int, doc: Mapping[str, Any]) -> _Run:
    try:
        samples, laps, length, meta = timed_run(doc, f"run {run_id}")
        rows = {r["lap"]: r for r in lap_table(samples, laps)}
    except LapsError as exc:
        raise InvalidInput(f"cannot compare laps of run {run_id}: {exc}") from None
    return _Run(run_id, meta, samples, laps, length, np.maximum.accumulate(samples["progress_m"]), rows)


@dataclass
class _LapData:
    run: _Run
    lap: int
    time_s: float
    sectors: list[float]
    t: np.ndarray  # time in lap on the grid
    value: np.ndarray
    x: np.ndarray
    y: np.ndarray


def _lap_data(run: _Run, lap, u: np.ndarray, values: np.ndarray, n_sectors: int) -> _LapData:
    """`lap` (a controller.laps.Lap of `run`) sampled on the grid `u`."""
    p0 = (run.meta.get("out_laps", 0) + lap.lap - 1) * run.length
    t = run.samples["t"]

    def time_at(frac):
        return np.interp(p0 + np.asarray(frac) * run.length, run.p_max, t) - lap.t_start

    tl = time_at(u)
    tl[0], tl[-1] = 0.0, lap.time_s  # the lap's own crossing times, interpolated as segment_laps does
    bounds = time_at(np.arange(1, n_sectors) / n_sectors)
    edges = np.concatenate([[0.0], bounds, [lap.time_s]])
    prog = p0 + u * run.length
    return _LapData(run, lap.lap, lap.time_s, [float(v) for v in np.diff(edges)], tl,
                    np.interp(prog, run.p_max, values), np.interp(prog, run.p_max, run.samples["x"]),
                    np.interp(prog, run.p_max, run.samples["y"]))


def _best(laps: Sequence[_LapData], u: np.ndarray, n: int) -> dict:
    """The theoretical best of `laps`: per sector the fastest, their sum, and the trace."""
    secs = np.array([lp.sectors for lp in laps])
    src = np.argmin(secs, axis=0)
    best = secs[src, np.arange(n)]
    start = np.concatenate([[0.0], np.cumsum(best)[:-1]])
    j = np.minimum((u * n).astype(int), n - 1)
    t = np.empty_like(u)
    value, x, y = np.empty_like(u), np.empty_like(u), np.empty_like(u)
    for k in range(n):
        m = j == k
        lp = laps[src[k]]
        t0 = np.interp(k / n, u, lp.t)
        t[m] = start[k] + lp.t[m] - t0
        value[m], x[m], y[m] = lp.value[m], lp.x[m], lp.y[m]
    t[-1] = float(best.sum())
    return {"total_s": float(best.sum()),
            "sectors": [{"time_s": float(best[k]), "run_id": laps[src[k]].run.run_id, "lap": laps[src[k]].lap}
                        for k in range(n)],
            "t": t, "value": value, "x": x, "y": y}


def _math(what: str, expr: str, fn, *args):
    """fn(expr, *args) of controller.channel_math, its error as InvalidInput naming `what`."""
    try:
        return fn(expr, *args)
    except channel_math.ChannelMathError as exc:
        raise InvalidInput(f"{what} '{expr[:60]}': {exc}") from None


def checked_expression(what: str, expr: str) -> str:
    """`expr` stripped, once it parses as channel math (InvalidInput naming `what` if not)."""
    _math(what, expr, channel_math.parse)
    return expr.strip()


def math_channels(samples: Mapping[str, Any]) -> dict[str, Any]:
    """The columns channel math may read, in MATH_CHANNELS' order: the one list the laps page
    shows (the answer's `math`) and an unknown channel's error names."""
    return {k: samples[k] for k in MATH_CHANNELS if k in samples}


def _values(run: _Run, expr: str, what: str = "channel") -> np.ndarray:
    return _math(what, expr, channel_math.evaluate, math_channels(run.samples))


def _histogram(runs: Sequence[_Run], expr: str, bins: int) -> dict:
    """`expr` over each run's completed laps, one set of bins for all, as shares of samples."""
    per = []
    for r in runs:
        v = _values(r, expr, "hist")
        per.append(v[in_laps(len(v), r.laps) & np.isfinite(v)])
    pooled = np.concatenate(per) if per else np.array([])
    if not len(pooled):
        return {"expr": expr, "edges": [], "runs": [{"run_id": r.run_id, "n": 0, "share": []} for r in runs]}
    lo, hi = float(pooled.min()), float(pooled.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, bins + 1)
    out = []
    for r, v in zip(runs, per):
        counts, _ = np.histogram(v, bins=edges)
        out.append({"run_id": r.run_id, "roll": r.meta.get("roll"), "n": int(len(v)),
                    "share": (counts / len(v)).tolist() if len(v) else [0.0] * bins})
    return {"expr": expr, "edges": edges.tolist(), "runs": out}


@lru_cache(maxsize=32)
def _outline(data_json: str) -> dict:
    track = track_from_dict(json.loads(data_json))
    left, right = track.boundaries()
    step = max(1, len(track.s) // OUTLINE_POINTS)
    r = lambda a: np.round(a[::step], 3).tolist()  # noqa: E731
    return {"length_m": track.length_m, "left": r(left), "right": r(right), "center": r(np.column_stack([track.x, track.y])),
            # the start line and the direction of travel (s increasing) for the map's arrow
            "start": [float(track.x[0]), float(track.y[0]), float(track.psi[0])]}


def track_outline(track: Mapping[str, Any]) -> dict:
    """Both edges, the centerline (decimated) and the start pose of a stored track's data."""
    data = {k: v for k, v in track.items() if k != "name"}
    return _outline(json.dumps(data, sort_keys=True))


def compare_laps(docs: Mapping[int, Mapping[str, Any]], picks: Sequence[Pick], ref: Pick | None = None,
                 channel: str = "v", hist: str = "abs(ltr)", n_sectors: int = 3, points: int = 500,
                 bins: int = 30, tracks: Mapping[int, Mapping[str, Any]] | None = None) -> dict:
    """Picked laps (run, lap) of the runs `docs` (run id -> run document; runs with no pick
    still get their laps listed, a histogram and a theoretical best) against the reference
    `ref` (default: the fastest pick). `tracks`: run id -> its stored track {id, version} for the labels."""
    if len(docs) > MAX_RUNS:
        raise InvalidInput(f"at most {MAX_RUNS} runs at once, got {len(docs)}")
    if len(picks) > MAX_LAPS:
        raise InvalidInput(f"at most {MAX_LAPS} laps at once, got {len(picks)}")
    runs = {rid: _prepare(rid, doc) for rid, doc in docs.items()}
    if not picks:  # the fastest lap of each run
        picks = [(rid, min(r.laps, key=lambda lp: lp.time_s).lap) for rid, r in runs.items() if r.laps]
    for rid, lap in picks:
        run = runs[rid]
        if not run.laps:
            raise InvalidInput(f"run {rid} completed no lap: nothing to compare")
        if lap not in run.table:
            raise InvalidInput(f"run {rid} has no completed lap {lap} (its laps: 1-{len(run.laps)})")
    if not picks:
        raise InvalidInput("no lap to compare: none of the runs completed a lap")
    u = np.linspace(0.0, 1.0, points + 1)
    values = {rid: _values(r, channel) for rid, r in runs.items()}
    data = {(rid, lp.lap): _lap_data(r, lp, u, values[rid], n_sectors) for rid, r in runs.items() for lp in r.laps}
    picked = [data[p] for p in picks]
    if ref is None:
        ref = min(picks, key=lambda p: data[p].time_s)
    elif ref not in data or ref not in picks:
        raise InvalidInput(f"reference {ref[0]}:{ref[1]} is not one of the picked laps")
    r0 = data[ref]
    ref_len = r0.run.length
    lengths = sorted({round(r.length, 6) for r in runs.values()})
    normalised = any(abs(d.run.length - ref_len) > LENGTH_RTOL * ref_len for d in picked)
    tracks = tracks or {}

    def track_of(run: _Run) -> dict:
        info = tracks.get(run.run_id) or {}
        return {"track_id": info.get("id"), "track_name": run.meta.get("track"), "track_version": info.get("version"),
                "length_m": run.length}

    def lap_row(d: _LapData) -> dict:
        row = d.run.table[d.lap]
        return {"key": f"{d.run.run_id}:{d.lap}", "run_id": d.run.run_id, "lap": d.lap, "roll": d.run.meta.get("roll"),
                "plant": d.run.meta.get("plant"), **track_of(d.run), "time_s": d.time_s,
                "delta_s": d.time_s - r0.time_s, "sectors_s": d.sectors, "is_ref": (d.run.run_id, d.lap) == ref,
                "mean_abs_ltr": row["mean_abs_ltr"], "peak_abs_ltr": row["peak_abs_ltr"],
                "mean_speed_mps": row["mean_speed_mps"],
                "t": np.round(d.t, 4), "dt": np.round(d.t - r0.t, 4), "value": d.value,
                "x": np.round(d.x, 3), "y": np.round(d.y, 3)}

    def best_row(scope: str, laps: Sequence[_LapData], run_id: int | None = None) -> dict:
        b = _best(laps, u, n_sectors)
        label = "theoretical best of the picked laps" if scope == "picked" else f"theoretical best of run {run_id}"
        return {"scope": scope, "run_id": run_id, "label": label, "total_s": b["total_s"],
                "delta_s": b["total_s"] - r0.time_s, "laps_used": len(laps), "sectors": b["sectors"],
                "t": np.round(b["t"], 4), "dt": np.round(b["t"] - r0.t, 4), "value": b["value"],
                "x": np.round(b["x"], 3), "y": np.round(b["y"], 3)}

    best = [best_row("picked", picked)]
    for rid, r in runs.items():
        if r.laps:
            best.append(best_row("run", [data[(rid, lp.lap)] for lp in r.laps], rid))
    note = None
    if normalised:
        note = (f"track lengths differ ({', '.join(f'{x:.2f}' for x in lengths)} m): distance is normalised to the "
                f"reference lap's length, {ref_len:.2f} m (each lap at the same fraction of its own lap)")
    return clean({
        "ref": {"run_id": ref[0], "lap": ref[1], "key": f"{ref[0]}:{ref[1]}", "time_s": r0.time_s},
        "channel": channel, "n_sectors": n_sectors, "points": points,
        "ref_length_m": ref_len, "normalised": normalised, "note": note,
        "s_m": np.round(u * ref_len, 4),
        "laps": [lap_row(d) for d in picked],
        "best": best,
        "hist": _histogram(list(runs.values()), hist, bins),
        # what channel math reads: the one list the page's hint shows and an unknown channel's error names
        "math": {"channels": list(MATH_CHANNELS), "wheel_channels": list(WHEEL_COLUMNS),
                 "functions": list(channel_math.FUNCTIONS)},
        "runs": [{"run_id": rid, "roll": r.meta.get("roll"), "plant": r.meta.get("plant"), **track_of(r),
                  "completed_laps": len(r.laps), "fastest_lap": min(r.laps, key=lambda lp: lp.time_s).lap if r.laps else None,
                  "laps": [{"lap": lp.lap, "time_s": lp.time_s} for lp in r.laps]} for rid, r in runs.items()],
    })
