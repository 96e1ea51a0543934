"""The report figures as matplotlib Figures (no pyplot: safe to build from server threads), and their
SVG text for inline HTML. Each figure takes one or two `RunView`s so run and compare reports share them.
"""

from __future__ import annotations

import contextlib
import io
import re
import threading
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")  # headless
import numpy as np  # noqa: E402
from matplotlib.backends.backend_pdf import PdfPages  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from controller.laps import LapsError, ltr_bins  # noqa: E402
from controller.ltr_kinds import headline_kind  # noqa: E402
from controller.plots import compare_bin_lines, ltr_figure  # noqa: E402
from controller.params import LapParams  # noqa: E402
from server.reports import _doc  # noqa: E402
from server.reports.colors import COLOR_A, COLOR_B, roll_color  # noqa: E402,F401 - the builders take them from here

LTR_CMAP = "viridis"


@dataclass
class RunView:
    """What the figures need of one run document."""

    tag: str  # "A", "B", or "" for a single run
    label: str
    color: str
    doc: Mapping[str, Any]
    cols: dict[str, np.ndarray]
    lap: _doc.LapView
    track: Any  # controller.track.Track or None

    @property
    def name(self) -> str:
        return f"{self.tag}: {self.label}" if self.tag else self.label

    def lap_col(self, name: str) -> np.ndarray | None:
        c = self.cols.get(name)
        return None if c is None else c[self.lap.index]

    def in_laps(self, name: str) -> np.ndarray:
        """Column `name` over the completed laps' samples (all samples when no lap completed)."""
        lap = _doc.lap_column(self.doc, self.cols)
        x = self.cols[name]
        return x[lap > 0] if np.any(lap > 0) else x

    @property
    def lap_title(self) -> str:
        if self.lap.lap is None:
            return "whole run (no completed lap)"
        return f"lap {self.lap.lap}, {self.lap.time_s:.2f} s"


def run_view(doc: Mapping[str, Any], tag: str = "", color: str = COLOR_A, track: Any = None) -> RunView:
    cols = _doc.samples(doc)
    return RunView(tag, _doc.label(doc), color, doc, cols, _doc.fastest_lap(doc, cols), _doc.track_geometry(doc, track))


# ----------------------------------------------------------------------------- figures


def lap_traces(runs: Sequence[RunView]) -> Figure:
    """Speed, LTR, roll angle and lateral acceleration vs distance over each run's fastest lap."""
    fig = Figure(figsize=(8, 7.5), dpi=100)
    axes = fig.subplots(4, 1, sharex=True)
    for r in runs:
        s = r.lap.s
        kw = dict(color=r.color, lw=1.4, label=f"{r.name} ({r.lap_title})")
        axes[0].plot(s, r.lap_col("v"), **kw)
        axes[1].plot(s, r.lap_col("ltr"), **kw)
        axes[2].plot(s, np.degrees(r.lap_col("theta")), **kw)
        if r.lap_col("theta_star") is not None:
            axes[2].plot(s, np.degrees(r.lap_col("theta_star")), color=r.color, lw=0.8, ls=":",
                         label=f"{r.tag or 'run'}: theta* = -v psi_dot / g")
        axes[3].plot(s, r.lap_col("a_y"), **kw)
    axes[0].set_ylabel("speed v [m/s]")
    axes[1].set_ylabel("LTR [-]")
    axes[1].axhline(0, color="0.6", lw=0.6)
    axes[2].set_ylabel("roll theta [deg]")
    axes[3].set_ylabel("a_y [m/s²]")
    axes[3].set_xlabel("distance along the lap [m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=7)
    axes[2].legend(loc="lower right", fontsize=7)
    fig.suptitle("Fastest lap: speed, load transfer, roll, lateral acceleration")
    fig.tight_layout()
    return fig


def _draw_track(ax, track) -> None:
    if track is None:
        return
    left, right = track.boundaries()
    for b in (left, right):
        ax.plot(np.r_[b[:, 0], b[:1, 0]], np.r_[b[:, 1], b[:1, 1]], color="0.35", lw=1.0)
    ax.plot(np.r_[track.x, track.x[:1]], np.r_[track.y, track.y[:1]], color="0.7", lw=0.6, ls="--")


def track_map(runs: Sequence[RunView]) -> Figure:
    """Each run's fastest lap on the track, colored by |LTR| (one color scale for all panels)."""
    fig = Figure(figsize=(5.2 * len(runs) + 1.0, 5.0), dpi=100)
    axes = np.atleast_1d(fig.subplots(1, len(runs), sharex=True, sharey=True))
    vmax = max(float(np.nanmax(np.abs(r.lap_col("ltr")))) if len(r.lap_col("ltr")) else 0.0 for r in runs) or 1.0
    norm = Normalize(0.0, vmax)
    lc = None
    for ax, r in zip(axes, runs):
        _draw_track(ax, r.track)
        x, y, ltr = r.lap_col("x"), r.lap_col("y"), np.abs(r.lap_col("ltr"))
        if r.track is None:  # no geometry: the whole driven path for context
            ax.plot(r.cols["x"], r.cols["y"], color="0.8", lw=0.8)
        pts = np.column_stack([x, y]).reshape(-1, 1, 2)
        segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
        lc = LineCollection(segs, cmap=LTR_CMAP, norm=norm, linewidths=3.0)
        lc.set_array(0.5 * (ltr[:-1] + ltr[1:]))
        ax.add_collection(lc)
        if len(x):
            ax.plot(x[0], y[0], marker="o", color="k", ms=5)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{r.name}\n{r.lap_title}", fontsize=9)
        ax.grid(True, alpha=0.2)
    if lc is not None:
        fig.colorbar(lc, ax=list(axes), label="|LTR| [-]", shrink=0.85)
    fig.suptitle("Track map colored by |LTR| (start/finish: black dot)")
    return fig


def _own_bins(r: RunView) -> list[dict[str, Any]]:
    lp = LapParams()
    s = {"a_y": r.in_laps("a_y"), "ltr": r.in_laps("ltr")}
    try:
        return ltr_bins(s, s, lp.ltr_bin_width, lp.ltr_bin_min_samples)
    except LapsError:
        return []


def ltr_vs_lateral_accel(runs: Sequence[RunView], bins: list[dict[str, Any]] | None = None) -> Figure:
    """controller.plots' figure for the report's runs: |LTR| against |a_y| over completed laps,
    with binned means (compare()'s ltr_bins for two runs; the run's own bins for one)."""
    series = [(f"{r.name}", r.color, r.in_laps("a_y"), r.in_laps("ltr")) for r in runs]
    if len(runs) == 2:
        lines = compare_bin_lines([(r.name, r.color) for r in runs], bins or [])
    else:
        own = _own_bins(runs[0]) if len(runs) == 1 else []
        lines = [("", runs[0].color, [0.5 * (b["ay_lo"] + b["ay_hi"]) for b in own], [b["ltr_a"] for b in own])] if own else []
    kinds = {headline_kind(r.doc) for r in runs}
    return ltr_figure(series, lines, kinds.pop() if len(kinds) == 1 else "mixed")


def own_bins(r: RunView) -> list[dict[str, Any]]:
    """Mean |LTR| per |a_y| bin of one run (LapParams' bin width and minimum count)."""
    return _own_bins(r)


# ----------------------------------------------------------------------------- SVG

_RENDER_LOCK = threading.RLock()  # rcParams are global: render one figure (or PDF) at a time


def svg_text(fig: Figure, name: str) -> str:
    """Inline-SVG text of `fig`: text kept as text, no XML prolog, metadata or namespace URIs
    (the HTML parser puts <svg> in the SVG namespace itself), ids salted by `name` so that
    several figures in one page cannot collide and the output is deterministic."""
    buf = io.StringIO()
    with _RENDER_LOCK, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": f"rollrace-{name}"}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None, "Format": None, "Type": None})
    s = buf.getvalue()
    s = re.sub(r"<\?xml[^>]*\?>\s*", "", s)
    s = re.sub(r"<!DOCTYPE[^>]*>\s*", "", s)
    s = re.sub(r"<metadata>.*?</metadata>\s*", "", s, flags=re.S)
    s = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", s)
    s = s.replace("<svg ", f'<svg class="fig" role="img" aria-label="{name}" ', 1)
    return s.strip()


PDF_RC = {"pdf.fonttype": 42}  # TrueType: extractable text. Fonts are written when PdfPages closes,
# so the setting must hold for the PdfPages' whole life: see pdf_document().


@contextlib.contextmanager
def pdf_document(buf, metadata: dict):
    """PdfPages on `buf` with PDF_RC in force (under the render lock) until it is closed."""
    with _RENDER_LOCK, matplotlib.rc_context(PDF_RC):
        with PdfPages(buf, metadata=metadata) as pdf:
            yield pdf


def pdf_page(pdf, fig: Figure) -> None:
    with _RENDER_LOCK:
        pdf.savefig(fig)
