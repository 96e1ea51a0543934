"""A comparison as plain-text tables in the paper's layout (`rollrace compare`)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from controller.laps.metrics import METRIC_LABELS


def _fmt(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _fmt_pct(x: float | None) -> str:
    return "-" if x is None else f"{x:+.1f}%"


# Decimal places per metric, as the paper prints them (LTR rows: three, like a_y).
_DIGITS = {"mean_lap_time_s": 2, "fastest_lap_s": 2, "slowest_lap_s": 2, "mean_speed_mps": 2, "peak_speed_mps": 2}


def format_compare(result: Mapping[str, Any]) -> str:
    """Plain-text tables in the paper's layout: Metric | B (baseline) | A (candidate) | Delta %."""
    a = result.get("a", {}).get("label", "A")
    b = result.get("b", {}).get("label", "B")
    head_b, head_a = f"B: {b}", f"A: {a}"
    rows = [
        (METRIC_LABELS.get(key, key), _fmt(m["b"], _DIGITS.get(key, 3)), _fmt(m["a"], _DIGITS.get(key, 3)), _fmt_pct(m["delta_pct"]))
        for key, m in result["metrics"].items()
    ]
    if "completed_laps" in result.get("a", {}) and "completed_laps" in result.get("b", {}):
        rows.append(("Completed laps", str(result["b"]["completed_laps"]), str(result["a"]["completed_laps"]), ""))
    widths = [max(len(r[i]) for r in rows + [("Metric", head_b, head_a, "Delta %")]) for i in range(4)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join([cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [line(("Metric", head_b, head_a, "Delta %")), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]

    out += ["", "Mean |LTR| at matched |a_y| (A vs B)"]
    bins = result.get("ltr_bins", [])
    if bins:
        bhead = ("|a_y| [m/s^2]", "n_a", "n_b", "LTR a", "LTR b", "reduction")
        brows = [
            (
                f"{x['ay_lo']:.2f}-{x['ay_hi']:.2f}",
                str(x["n_a"]),
                str(x["n_b"]),
                f"{x['ltr_a']:.3f}",
                f"{x['ltr_b']:.3f}",
                "-" if x["reduction_pct"] is None else f"{x['reduction_pct']:.1f}%",
            )
            for x in bins
        ]
        bw = [max(len(r[i]) for r in brows + [bhead]) for i in range(len(bhead))]
        out.append("  ".join(c.rjust(w) for c, w in zip(bhead, bw)))
        out.append("  ".join("-" * w for w in bw))
        out += ["  ".join(c.rjust(w) for c, w in zip(r, bw)) for r in brows]
    else:
        out.append("(no |a_y| bin has enough samples in both runs)")
    best = result.get("ltr_reduction_max_pct")
    out.append(f"Max mean |LTR| reduction: {'-' if best is None else f'{best:.1f}%'}")
    return "\n".join(out)
