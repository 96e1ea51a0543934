"""Figures of the paper's kind (matplotlib Figure objects, no pyplot: safe in threads)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

SCATTER_MAX = 2500  # scatter points drawn per series (an even subset beyond that)
# The product's run colours, the one source (server.reports.colors, the pages' CONFIG.colors read
# these): A / roll ON blue, B / roll OFF orange.
COLOR_A, COLOR_B = "#1f6fb4", "#e8780c"
COLORS = (COLOR_A, COLOR_B, "tab:green", "tab:purple")


KIND_LABELS = {"contact": "contact LTR (wheel loads)", "formula": "formula LTR (eq. ltr)",
               "mixed": "A, B: different LTR kinds"}


def ltr_figure(series: Sequence[tuple[str, str, np.ndarray, np.ndarray]],
               bin_lines: Sequence[tuple[str, str, list[float], list[float]]] = (), kind: str | None = None) -> Figure:
    """The paper's figure: |LTR| against |a_y| per series (label, color, a_y, ltr), plus binned
    means as lines (label, color, bin centers, mean |LTR|). kind (contact, formula, mixed) names
    which LTR the series are, on the axis."""
    fig = Figure(figsize=(7, 4.5), dpi=120)
    ax = fig.subplots()
    for label, color, ay, ltr in series:
        ay, ltr = np.abs(np.asarray(ay, dtype=float)), np.abs(np.asarray(ltr, dtype=float))
        if len(ay) > SCATTER_MAX:  # keeps files small; the bin means use every sample
            keep = np.linspace(0, len(ay) - 1, SCATTER_MAX).astype(int)
            ay, ltr = ay[keep], ltr[keep]
        ax.scatter(ay, ltr, s=3, alpha=0.25, color=color, label=f"{label} samples")
    for label, color, centers, means in bin_lines:
        ax.plot(centers, means, "-o", color=color, lw=2, ms=4, label=f"{label} mean per bin")
    ax.set_xlabel("|lateral acceleration| [m/s²]")
    ax.set_ylabel("|LTR| [-]" + (f", {KIND_LABELS.get(kind, kind)}" if kind else ""))
    ax.set_title("Load transfer ratio vs lateral acceleration")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def compare_bin_lines(labels_colors: Sequence[tuple[str, str]], bins: list[dict]) -> list:
    """compare()'s ltr_bins as the two runs' binned-mean lines (A first, then B)."""
    if not bins:
        return []
    centers = [0.5 * (b["ay_lo"] + b["ay_hi"]) for b in bins]
    return [(label, color, centers, [b[key] for b in bins]) for (label, color), key in zip(labels_colors, ("ltr_a", "ltr_b"))]


def ltr_vs_lateral_accel(runs: list[tuple[str, dict]], bins: list[dict], path_stem: Path,
                         kind: str | None = None) -> list[Path]:
    """Write the figure for runs (label, samples) A, B with compare()'s bins: stem.png and .svg."""
    series = [(label, color, s["a_y"], s["ltr"]) for (label, s), color in zip(runs, COLORS)]
    fig = ltr_figure(series, compare_bin_lines([(label, color) for (label, _), color in zip(runs, COLORS)], bins), kind)
    out = []
    for ext in ("png", "svg"):
        p = path_stem.with_suffix(f".{ext}")
        fig.savefig(p)
        out.append(p)
    return out
