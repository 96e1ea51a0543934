"""Figures for experiments and reports (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on servers or CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def ltr_vs_lateral_accel(runs: list[tuple[str, dict]], bins: list[dict], path_stem: Path) -> list[Path]:
    """The paper's figure: |LTR| against |a_y| for each run, with the binned means.

    runs: (label, samples) with samples columns a_y and ltr; bins: compare()'s ltr_bins.
    Writes path_stem.png and path_stem.svg.
    """
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    colors = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    for (label, s), color in zip(runs, colors):
        ay = np.abs(np.asarray(s["a_y"], dtype=float))
        ltr = np.abs(np.asarray(s["ltr"], dtype=float))
        ax.scatter(ay, ltr, s=3, alpha=0.25, color=color, label=f"{label} samples")
    if bins:
        centers = [0.5 * (b["ay_lo"] + b["ay_hi"]) for b in bins]
        for key, (label, _), color in zip(("ltr_a", "ltr_b"), runs, colors):
            ax.plot(centers, [b[key] for b in bins], "-o", color=color, lw=2, ms=4, label=f"{label} mean per bin")
    ax.set_xlabel("|lateral acceleration| [m/s$^2$]")
    ax.set_ylabel("|LTR| [-]")
    ax.set_title("Load transfer ratio vs lateral acceleration")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    out = []
    for ext in ("png", "svg"):
        p = path_stem.with_suffix(f".{ext}")
        fig.savefig(p)
        out.append(p)
    plt.close(fig)
    return out
