"""Lap segmentation and the paper's metrics on synthetic telemetry whose answers are known."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import typer.core
import typer.main
from typer.testing import CliRunner

from rollrace.cli import app
from controller.laps import (
    Lap,
    LapsError,
    compare,
    format_compare,
    lap_table,
    ltr_bins,
    segment_laps,
    solve_time_stats,
    summarize,
)
from controller.params import LapParams, VehicleParams

HZ = 50.0
SUMMARY_KEYS = {
    "mean_lap_time_s",
    "fastest_lap_s",
    "slowest_lap_s",
    "mean_speed_mps",
    "peak_speed_mps",
    "mean_lateral_accel_mps2",
    "peak_lateral_accel_mps2",
    "mean_abs_cte_m",
    "peak_abs_cte_m",
    "mean_abs_ltr",
    "peak_abs_ltr",
    "completed_laps",
}


def circle_run(radius: float, v: float, duration: float) -> tuple[dict[str, np.ndarray], float]:
    """A robot at constant speed on a circle: progress = v t, a_y = v^2 / R, LTR of eq. (ltr)."""
    vp = VehicleParams()
    t = np.arange(int(round(duration * HZ))) / HZ
    a_y = np.full_like(t, v**2 / radius)
    samples = {
        "t": t,
        "progress_m": v * t,
        "v": np.full_like(t, v),
        "a_y": a_y,
        "ltr": 2 * vp.h / vp.w * a_y / vp.g,  # eq. (ltr) at theta = 0
        "cte": 0.05 * np.sin(t),
        "x": radius * np.cos(v * t / radius),
    }
    return samples, 2 * math.pi * radius


# ---------------------------------------------------------------- segment_laps


def test_circle_lap_times_are_length_over_speed() -> None:
    radius, v = 2.0, 1.7  # lap time 7.39 s: not a multiple of the 20 ms sample period
    samples, length = circle_run(radius, v, duration=3.5 * 2 * math.pi * radius / v)
    laps = segment_laps(samples["t"], samples["progress_m"], length)
    assert [lap.lap for lap in laps] == [1, 2, 3]
    assert laps[0].t_start == 0.0 and laps[0].i_start == 0
    for k, lap in enumerate(laps, start=1):
        assert lap.time_s == pytest.approx(length / v, abs=1e-9)
        assert lap.t_end == pytest.approx(k * length / v, abs=1e-9)
    # Consecutive laps share their boundary and the index ranges partition the samples.
    t = samples["t"]
    for prev, nxt in zip(laps, laps[1:]):
        assert nxt.t_start == prev.t_end and nxt.i_start == prev.i_end
    for lap in laps:
        assert t[lap.i_start] >= lap.t_start and t[lap.i_end - 1] < lap.t_end
        assert lap.i_end == len(t) or t[lap.i_end] >= lap.t_end


def test_an_out_lap_is_driven_but_not_timed() -> None:
    radius, v = 2.0, 1.7
    samples, length = circle_run(radius, v, duration=3.5 * 2 * math.pi * radius / v)
    t, p = samples["t"], samples["progress_m"]
    every = segment_laps(t, p, length)
    timed = segment_laps(t, p, length, out_laps=1)
    assert [lap.lap for lap in timed] == [1, 2]  # numbered from 1 after the out-lap
    assert timed[0].t_start == every[1].t_start and timed[0].i_start == every[1].i_start > 0
    assert [lap.time_s for lap in timed] == [lap.time_s for lap in every[1:]]
    # the metrics see only the timed laps: a transient in the out-lap never reaches a peak
    spiky = dict(samples, a_y=samples["a_y"].copy())
    spiky["a_y"][5] = 9.0
    assert summarize(spiky, timed)["peak_lateral_accel_mps2"] == pytest.approx(v**2 / radius)
    assert summarize(spiky, every)["peak_lateral_accel_mps2"] == 9.0
    for bad in (-1, 0.5, True):
        with pytest.raises(LapsError, match="out_laps must be a non-negative integer"):
            segment_laps(t, p, length, out_laps=bad)


def test_first_lap_starts_at_run_start() -> None:
    t = np.arange(10) / HZ + 100.0  # a clock that does not start at zero
    progress = np.linspace(0.0, 1.2, 10)
    (lap,) = segment_laps(t, progress, 1.0)
    assert lap.t_start == 100.0 and lap.i_start == 0


def test_backward_dips_do_not_add_laps() -> None:
    radius, v = 1.5, 1.2
    samples, length = circle_run(radius, v, duration=2.6 * 2 * math.pi * radius / v)
    t, clean = samples["t"], samples["progress_m"]
    noisy = clean.copy()
    # Dip back across each line right after crossing it (noise of a few cm), then cross again.
    for k in (1, 2):
        j = int(np.searchsorted(clean, k * length))
        noisy[j + 1] = k * length - 0.03
        noisy[j + 3] = k * length - 0.01
    # Small dips everywhere else, away from the two samples around each crossing.
    rng = np.random.default_rng(0)
    far = np.ones(len(t), dtype=bool)
    for k in (1, 2):
        j = int(np.searchsorted(clean, k * length))
        far[j - 1 : j + 1] = False
    idx = np.flatnonzero(far)[3::7]
    noisy[idx] -= rng.uniform(0.0, 0.02, len(idx))
    # A long reversal after lap 1 (the robot backs up across the line for a second).
    j1 = int(np.searchsorted(clean, length))
    noisy[j1 + 10 : j1 + 60] = length - 0.05
    laps_clean = segment_laps(t, clean, length)
    laps_noisy = segment_laps(t, noisy, length)
    assert len(laps_clean) == len(laps_noisy) == 2
    for a, b in zip(laps_clean, laps_noisy):
        assert b.t_end == pytest.approx(a.t_end, abs=1e-9)  # the first crossing counts


def test_dip_at_end_of_run_keeps_the_lap() -> None:
    # The run ends just after crossing the line for the second time, with noise taking the
    # last samples back behind it: lap 2 was still completed.
    t = np.arange(12) / HZ
    progress = np.array([0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 1.8, 2.1, 1.99, 1.98, 2.01, 1.97])
    laps = segment_laps(t, progress, 1.0)
    assert len(laps) == 2
    assert laps[1].t_end == pytest.approx(t[6] + (2.0 - 1.8) / 0.3 * (t[7] - t[6]))


def test_incomplete_final_lap_not_counted() -> None:
    samples, length = circle_run(1.0, 1.0, duration=2.9 * 2 * math.pi)
    laps = segment_laps(samples["t"], samples["progress_m"], length)
    assert len(laps) == 2
    assert laps[-1].i_end < len(samples["t"])  # the partial lap's samples are left out
    assert summarize(samples, laps)["completed_laps"] == 2


def test_no_lap_when_short_of_the_line() -> None:
    samples, length = circle_run(1.0, 1.0, duration=0.9 * 2 * math.pi)
    assert segment_laps(samples["t"], samples["progress_m"], length) == []


def test_segment_laps_rejects_bad_input() -> None:
    with pytest.raises(LapsError):
        segment_laps(np.arange(5.0), np.arange(4.0), 1.0)
    with pytest.raises(LapsError):
        segment_laps(np.arange(5.0), np.arange(5.0), 0.0)
    with pytest.raises(LapsError):
        segment_laps(np.array([0.0, 1.0, 1.0]), np.arange(3.0), 1.0)


# ---------------------------------------------------------------- summarize / lap_table

# Track length 1 m, 1 s samples. Crossings: progress 0.5 -> 1.25 between t=1 and t=2 gives
# t = 1 + 0.5/0.75 = 5/3; 1.75 -> 2.5 between t=4 and t=5 gives t = 4 + 0.25/0.75 = 13/3.
# Lap 1 holds samples 0-1 (t < 5/3), lap 2 samples 2-4, samples 5-6 are an unfinished lap.
SMALL = {
    "t": np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
    "progress_m": np.array([0.0, 0.5, 1.25, 1.5, 1.75, 2.5, 2.6]),
    "v": np.array([1.0, 2.0, 3.0, 4.0, 5.0, 90.0, 90.0]),
    "a_y": np.array([-1.0, 2.0, -3.0, 0.5, 0.5, 80.0, -80.0]),
    "cte": np.array([0.1, -0.2, 0.0, 0.3, -0.4, 9.0, 9.0]),
    "ltr": np.array([-0.1, 0.2, -0.3, 0.1, 0.2, 7.0, -7.0]),
}


def test_small_array_laps() -> None:
    laps = segment_laps(SMALL["t"], SMALL["progress_m"], 1.0)
    assert len(laps) == 2
    assert laps[0].t_end == pytest.approx(5 / 3)
    assert laps[1].t_end == pytest.approx(13 / 3)
    assert laps[1].time_s == pytest.approx(13 / 3 - 5 / 3)
    assert (laps[0].i_start, laps[0].i_end, laps[1].i_start, laps[1].i_end) == (0, 2, 2, 5)


def test_summarize_keys_exact() -> None:
    laps = segment_laps(SMALL["t"], SMALL["progress_m"], 1.0)
    assert set(summarize(SMALL, laps)) == SUMMARY_KEYS
    assert set(summarize(SMALL, [])) == SUMMARY_KEYS


def test_summarize_against_hand_computation() -> None:
    laps = segment_laps(SMALL["t"], SMALL["progress_m"], 1.0)
    s = summarize(SMALL, laps)
    expected = {
        "mean_lap_time_s": (5 / 3 + 8 / 3) / 2,
        "fastest_lap_s": 5 / 3,
        "slowest_lap_s": 8 / 3,
        "mean_speed_mps": (1 + 2 + 3 + 4 + 5) / 5,
        "peak_speed_mps": 5.0,
        "mean_lateral_accel_mps2": (1 + 2 + 3 + 0.5 + 0.5) / 5,
        "peak_lateral_accel_mps2": 3.0,
        "mean_abs_cte_m": (0.1 + 0.2 + 0.0 + 0.3 + 0.4) / 5,
        "peak_abs_cte_m": 0.4,
        "mean_abs_ltr": (0.1 + 0.2 + 0.3 + 0.1 + 0.2) / 5,
        "peak_abs_ltr": 0.3,
    }
    for key, value in expected.items():
        assert s[key] == pytest.approx(value), key
    assert s["completed_laps"] == 2


def test_lap_table_against_hand_computation() -> None:
    laps = segment_laps(SMALL["t"], SMALL["progress_m"], 1.0)
    rows = lap_table(SMALL, laps)
    assert [r["lap"] for r in rows] == [1, 2]
    assert rows[0]["time_s"] == pytest.approx(5 / 3)
    assert rows[0]["mean_speed_mps"] == pytest.approx(1.5)
    assert rows[0]["peak_lateral_accel_mps2"] == pytest.approx(2.0)
    assert rows[1]["mean_speed_mps"] == pytest.approx(4.0)
    assert rows[1]["mean_lateral_accel_mps2"] == pytest.approx((3 + 0.5 + 0.5) / 3)
    assert rows[1]["peak_abs_cte_m"] == pytest.approx(0.4)
    assert rows[1]["mean_abs_ltr"] == pytest.approx(0.6 / 3)
    assert set(rows[0]) == {"lap", "time_s"} | (SUMMARY_KEYS - {"completed_laps", "mean_lap_time_s", "fastest_lap_s", "slowest_lap_s"})


def test_zero_laps_is_valid_json() -> None:
    s = summarize(SMALL, [])
    assert s["completed_laps"] == 0
    assert s["mean_lap_time_s"] is None and s["fastest_lap_s"] is None and s["slowest_lap_s"] is None
    assert s["peak_speed_mps"] == 90.0  # falls back to all samples
    json.dumps(s, allow_nan=False)
    empty = {k: np.array([]) for k in SMALL}
    s_empty = summarize(empty, [])
    assert all(v is None for k, v in s_empty.items() if k != "completed_laps")
    json.dumps(s_empty, allow_nan=False)


def test_summarize_rejects_nan() -> None:
    bad = dict(SMALL, v=np.array([1.0, np.nan, 3.0, 4.0, 5.0, 6.0, 7.0]))
    with pytest.raises(LapsError):
        summarize(bad, [])


# ---------------------------------------------------------------- ltr_bins


def binned_run(counts: list[int], ltr_per_ay: float, w: float) -> dict[str, np.ndarray]:
    """counts[k] samples in |a_y| bin k, alternating sign; LTR proportional to a_y."""
    a_y = np.concatenate([k * w + w * (np.arange(n) + 0.5) / n for k, n in enumerate(counts)])
    a_y = a_y * np.where(np.arange(len(a_y)) % 2 == 0, 1.0, -1.0)
    return {"a_y": a_y, "ltr": ltr_per_ay * a_y}


def test_ltr_bins_half_ltr_is_fifty_percent() -> None:
    params = LapParams()
    w, m = params.ltr_bin_width, params.ltr_bin_min_samples
    # Bin 1: exactly m samples in both (kept); bin 3: m - 1 in A (dropped); bin 4: only B.
    counts_a = [3 * m, m, 2 * m, m - 1]
    counts_b = [2 * m, m, 5 * m, 4 * m, 2 * m]
    # Same a_y values within a bin in both runs only when the counts match, so make LTR
    # constant in each bin to keep the expected ratio exact: LTR = c * bin centre.
    run_a = binned_run(counts_a, 0.0, w)
    run_b = binned_run(counts_b, 0.0, w)
    c = 0.3
    for run, scale in ((run_a, 0.5), (run_b, 1.0)):
        centre = (np.floor(np.abs(run["a_y"]) / w) + 0.5) * w
        run["ltr"] = scale * c * centre * np.sign(run["a_y"])
    bins = ltr_bins(run_a, run_b, w, m)
    assert [b["ay_lo"] for b in bins] == pytest.approx([0.0, w, 2 * w])
    assert [b["ay_hi"] for b in bins] == pytest.approx([w, 2 * w, 3 * w])
    assert [b["n_a"] for b in bins] == counts_a[:3]
    assert [b["n_b"] for b in bins] == counts_b[:3]
    for b in bins:
        assert b["reduction_pct"] == pytest.approx(50.0)
        assert b["ltr_a"] == pytest.approx(0.5 * b["ltr_b"])
        assert b["ltr_b"] == pytest.approx(c * (b["ay_lo"] + b["ay_hi"]) / 2)


def test_ltr_bins_uses_lap_samples_only() -> None:
    w = 0.2
    run = binned_run([40, 40], 0.2, w)
    n = len(run["a_y"])
    first_bin = [Lap(1, 0.0, 1.0, 1.0, 0, 40)]  # only the samples of bin 0
    assert len(ltr_bins(run, run, w, 20)) == 2
    bins = ltr_bins(run, run, w, 20, laps_a=first_bin, laps_b=first_bin)
    assert len(bins) == 1 and bins[0]["n_a"] == 40 and n == 80


def test_ltr_bins_of_extreme_values_are_bounded_by_the_samples() -> None:
    """A run with plant.dt = 10 reached |a_y| 2.4e8: its bins were counted up to 1.2e9 (minutes of
    CPU and 147 GB of address space for one report). Only bins holding samples are made now."""
    w = 0.2
    run = binned_run([40, 40], 0.2, w)
    wild = {k: np.concatenate([v, v[:40] * 0 + x]) for k, v in run.items()
            for x in [{"a_y": 2.4e8, "ltr": 0.9}[k]]}  # 40 samples far out, in one bin
    bins = ltr_bins(wild, wild, w, 20)
    assert [b["n_a"] for b in bins] == [40, 40, 40]  # the two bins near 0 and the far one
    assert bins[-1]["ay_lo"] == pytest.approx(2.4e8, rel=1e-9) and bins[-1]["ltr_a"] == pytest.approx(0.9)
    assert bins[:2] == ltr_bins(run, run, w, 20)  # the ordinary bins as before
    huge = {"a_y": np.array([1e308] * 30), "ltr": np.full(30, 0.5)}  # past 2^62 bins: the last one
    assert [b["n_a"] for b in ltr_bins(huge, huge, w, 20)] == [30]


def test_ltr_bins_rejects_bad_settings() -> None:
    run = binned_run([40], 0.2, 0.2)
    with pytest.raises(LapsError):
        ltr_bins(run, run, 0.0, 20)
    with pytest.raises(LapsError):
        ltr_bins(run, run, 0.2, 0)


# ---------------------------------------------------------------- compare


def as_run(samples: dict[str, np.ndarray], length: float, **meta: object) -> dict:
    return {
        "meta": {"track_length_m": length, **meta},
        "laps": [],
        "summary": {"mean_lap_time_s": 999.0},  # stale: compare must not trust it
        "samples": {k: v.tolist() for k, v in samples.items()},
    }


def speed_run(v: float, ltr_scale: float, length: float, duration: float) -> dict[str, np.ndarray]:
    """Straight-line progress at speed v; a_y cycles over four bin centres, LTR = scale a_y."""
    t = np.arange(int(round(duration * HZ))) / HZ
    a_y = np.tile([0.1, -0.3, 0.5, -0.7], len(t) // 4 + 1)[: len(t)]
    return {
        "t": t,
        "progress_m": v * t,
        "v": np.full_like(t, v),
        "a_y": a_y,
        "ltr": ltr_scale * a_y,
        "cte": np.full_like(t, 0.1 * v),
        "extra_flag": np.ones_like(t, dtype=bool),
    }


def test_compare_delta_sign_convention() -> None:
    length = 10.0
    samples_a = speed_run(2.0, 0.25, length, 26.0)
    samples_b = speed_run(1.6, 0.5, length, 26.0)
    for s in (samples_a, samples_b):
        # Both runs complete their last lap at t = 25 s; the unfinished lap after it corners
        # harder, in an |a_y| bin that must not appear (metrics use completed laps only).
        late = s["t"] >= 25.0 + 1.0 / HZ
        s["a_y"][late] = 1.5
        s["ltr"][late] = 0.9
    run_a = as_run(samples_a, length, roll="on", plant="bicycle")
    run_b = as_run(samples_b, length, roll="off", plant="bicycle")
    result = compare(run_a, run_b)
    m = result["metrics"]
    assert set(m) == SUMMARY_KEYS - {"completed_laps"}
    assert m["mean_lap_time_s"]["a"] == pytest.approx(length / 2.0)
    assert m["mean_lap_time_s"]["b"] == pytest.approx(length / 1.6)
    assert m["mean_lap_time_s"]["delta_pct"] == pytest.approx(100 * (1.6 / 2.0 - 1))  # faster: negative
    assert m["mean_speed_mps"]["delta_pct"] == pytest.approx(100 * (2.0 / 1.6 - 1))  # faster: positive
    assert m["mean_abs_ltr"]["delta_pct"] == pytest.approx(-50.0, abs=1.0)
    assert result["a"]["completed_laps"] == 5 and result["b"]["completed_laps"] == 4
    assert "roll ON" in result["a"]["label"] and "roll OFF" in result["b"]["label"]
    assert len(result["ltr_bins"]) == 4
    for b in result["ltr_bins"]:
        assert b["reduction_pct"] == pytest.approx(50.0)
    assert result["ltr_reduction_max_pct"] == pytest.approx(50.0)
    json.dumps(result, allow_nan=False)


def test_compare_leaves_out_the_out_laps_a_run_file_names() -> None:
    length = 10.0
    samples = speed_run(2.0, 0.25, length, 26.0)
    plain = compare(as_run(samples, length, roll="on"), as_run(samples, length, roll="off"))
    out = compare(as_run(samples, length, roll="on", out_laps=1), as_run(samples, length, roll="off"))
    assert plain["a"]["completed_laps"] == 5 and out["a"]["completed_laps"] == 4
    assert out["b"]["completed_laps"] == 5
    with pytest.raises(LapsError, match="meta.out_laps must be a non-negative integer"):
        compare(as_run(samples, length, out_laps="one"), as_run(samples, length))


def test_compare_delta_none_when_baseline_zero() -> None:
    length = 10.0
    samples_b = speed_run(1.6, 0.5, length, 20.0)
    samples_b["cte"] = np.zeros_like(samples_b["t"])
    result = compare(as_run(speed_run(2.0, 0.25, length, 20.0), length), as_run(samples_b, length))
    assert result["metrics"]["mean_abs_cte_m"]["b"] == 0.0
    assert result["metrics"]["mean_abs_cte_m"]["delta_pct"] is None
    assert result["metrics"]["peak_speed_mps"]["delta_pct"] is not None


def test_compare_zero_laps_is_valid_json() -> None:
    length = 100.0
    result = compare(as_run(speed_run(2.0, 0.25, length, 5.0), length), as_run(speed_run(1.6, 0.5, length, 5.0), length))
    assert result["metrics"]["mean_lap_time_s"] == {"a": None, "b": None, "delta_pct": None}
    assert result["metrics"]["mean_speed_mps"]["a"] == pytest.approx(2.0)
    text = json.dumps(result, allow_nan=False)
    assert "NaN" not in text
    assert "Mean lap time" in format_compare(result)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda r: r.pop("samples"),
        lambda r: r["samples"]["v"].pop(),
        lambda r: r["samples"]["v"].__setitem__(3, "fast"),
        lambda r: r["samples"]["a_y"].__setitem__(3, None),
        lambda r: r["samples"].pop("ltr"),
        lambda r: r["meta"].pop("track_length_m"),
    ],
    ids=["no-samples", "unequal-lengths", "string-value", "null-value", "missing-column", "no-length"],
)
def test_compare_validates_runs(mutate) -> None:
    length = 10.0
    good = as_run(speed_run(2.0, 0.25, length, 12.0), length)
    bad = as_run(speed_run(2.0, 0.25, length, 12.0), length)
    mutate(bad)
    compare(good, good)  # the unmutated run is accepted
    with pytest.raises(LapsError) as exc:
        compare(good, bad)
    assert "\n" not in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_format_compare_layout() -> None:
    length = 10.0
    result = compare(
        as_run(speed_run(2.0, 0.25, length, 26.0), length, label="roll ON"),
        as_run(speed_run(1.6, 0.5, length, 26.0), length, label="roll OFF"),
    )
    text = format_compare(result)
    header = text.splitlines()[0]
    assert header.index("Metric") < header.index("roll OFF") < header.index("roll ON") < header.index("Delta %")
    for label in ("Mean lap time [s]", "Fastest lap [s]", "Peak lateral accel.", "Mean |CTE| [m]", "Mean |LTR|"):
        assert label in text
    assert "-20.0%" in text  # mean lap time delta
    assert "Max mean |LTR| reduction: 50.0%" in text


# ---------------------------------------------------------------- solve_time_stats


def test_solve_time_stats() -> None:
    stats = solve_time_stats(np.arange(1.0, 101.0))
    assert stats == pytest.approx({"median": 50.5, "p90": 90.1, "p99": 99.01, "max": 100.0})
    assert solve_time_stats([]) == {"median": None, "p90": None, "p99": None, "max": None}
    assert solve_time_stats([3.0, float("nan"), 5.0])["max"] == 5.0


# ---------------------------------------------------------------- CLI


def invoke(args: list[str]):
    """Run `rollrace compare ...`. While `compare` is the app's only command, Typer collapses
    the app into that command (no subcommand name); other modules add theirs over time."""
    if not isinstance(typer.main.get_command(app), typer.core.TyperGroup):
        assert args[0] == "compare"
        args = args[1:]
    return CliRunner().invoke(app, args)


@pytest.fixture()
def run_files(tmp_path):
    length = 10.0
    a = tmp_path / "a.json"
    b = tmp_path / "b.json"
    a.write_text(json.dumps(as_run(speed_run(2.0, 0.25, length, 26.0), length, roll="on")))
    b.write_text(json.dumps(as_run(speed_run(1.6, 0.5, length, 26.0), length, roll="off")))
    return a, b


def test_cli_compare_json(run_files) -> None:
    a, b = run_files
    res = invoke(["compare", str(a), str(b), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out["metrics"]) == SUMMARY_KEYS - {"completed_laps"}
    for entry in out["metrics"].values():
        assert set(entry) == {"a", "b", "delta_pct"}
    assert out["metrics"]["mean_lap_time_s"]["delta_pct"] == pytest.approx(-20.0)
    assert out["ltr_reduction_max_pct"] == pytest.approx(50.0)
    assert isinstance(out["ltr_bins"], list) and out["ltr_bins"]


def test_cli_compare_text(run_files) -> None:
    a, b = run_files
    res = invoke(["compare", str(a), str(b)])
    assert res.exit_code == 0, res.output
    assert "Mean lap time" in res.stdout
    assert "roll ON" in res.stdout and "roll OFF" in res.stdout


def _one_line_error(res) -> str:
    assert res.exit_code == 2
    assert res.exception is None or isinstance(res.exception, SystemExit)
    err = res.stderr.strip()
    assert err and "\n" not in err and "Traceback" not in err
    return err


def test_cli_missing_file(run_files, tmp_path) -> None:
    a, _ = run_files
    res = invoke(["compare", str(a), str(tmp_path / "nope.json")])
    assert "not found" in _one_line_error(res)


def test_cli_malformed_json(run_files, tmp_path) -> None:
    a, _ = run_files
    bad = tmp_path / "bad.json"
    bad.write_text('{"meta": {"track_length_m": 10.0}, "samples": {')
    res = invoke(["compare", str(a), str(bad), "--json"])
    assert "not valid JSON" in _one_line_error(res)


def test_cli_missing_samples(run_files, tmp_path) -> None:
    a, _ = run_files
    bad = tmp_path / "nosamples.json"
    bad.write_text(json.dumps({"meta": {"track_length_m": 10.0}, "laps": [], "summary": {}}))
    res = invoke(["compare", str(a), str(bad)])
    assert "samples" in _one_line_error(res)
