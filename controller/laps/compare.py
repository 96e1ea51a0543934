"""A candidate run against a baseline: the paper's metrics side by side, Delta %, LTR bins."""

from __future__ import annotations

from typing import Any, Mapping

from controller.laps.metrics import METRIC_KEYS, ltr_bins, summarize
from controller.laps.run_data import timed_run
from controller.params import LapParams


def delta_pct(a: float | None, b: float | None) -> float | None:
    """100 (a - b) / b as in the paper's Delta % column; None when undefined."""
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


def _run_label(meta: Mapping[str, Any]) -> str:
    """A short name for the run: meta 'label' if given, else roll mode and plant."""
    if isinstance(meta.get("label"), str) and meta["label"]:
        return meta["label"]
    parts = []
    roll = meta.get("roll")
    if isinstance(roll, bool):
        parts.append("roll ON" if roll else "roll OFF")
    elif isinstance(roll, str) and roll:
        parts.append(f"roll {roll.upper()}")
    if isinstance(meta.get("plant"), str) and meta["plant"]:
        parts.append(meta["plant"])
    return ", ".join(parts) or "run"


def compare(run_a: Mapping[str, Any], run_b: Mapping[str, Any], lap_params: LapParams = LapParams()) -> dict[str, Any]:
    """Candidate run a (roll ON) against baseline run b (roll OFF), recomputed from samples.

    Laps and metrics are recomputed from each run's telemetry (not its stored summary), so a
    summary written by an older version cannot disagree with the comparison.
    (LapParams is frozen, so the default instance is safe to share.)
    """
    samples_a, laps_a, length_a, meta_a = timed_run(run_a, "A")
    samples_b, laps_b, length_b, meta_b = timed_run(run_b, "B")
    summary_a = summarize(samples_a, laps_a)
    summary_b = summarize(samples_b, laps_b)
    metrics = {
        key: {"a": summary_a[key], "b": summary_b[key], "delta_pct": delta_pct(summary_a[key], summary_b[key])}
        for key in METRIC_KEYS
    }
    # Only completed laps' samples: the same samples the metrics use (all when none completed).
    bins = ltr_bins(
        samples_a,
        samples_b,
        lap_params.ltr_bin_width,
        lap_params.ltr_bin_min_samples,
        laps_a or None,
        laps_b or None,
    )
    reductions = [b["reduction_pct"] for b in bins if b["reduction_pct"] is not None]

    def side(meta: dict[str, Any], summary: dict[str, Any], length: float) -> dict[str, Any]:
        return {
            "label": _run_label(meta),
            "plant": meta.get("plant"),
            "roll": meta.get("roll"),
            "track_length_m": length,
            "completed_laps": summary["completed_laps"],
        }

    return {
        "metrics": metrics,
        "ltr_bins": bins,
        "ltr_reduction_max_pct": max(reductions) if reductions else None,
        "ltr_bin_width": lap_params.ltr_bin_width,
        "ltr_bin_min_samples": lap_params.ltr_bin_min_samples,
        "a": side(meta_a, summary_a, length_a),
        "b": side(meta_b, summary_b, length_b),
    }
