"""PDF reports (matplotlib PdfPages): A4 portrait pages of tables drawn as matplotlib tables (the
results table first, on the title page), then the report figures, one per page, each scaled onto an
A4 page too, so every page of every report has the same size; each page says "page i of n". Text is
embedded as TrueType (pdf.fonttype 42, held while the PdfPages is open) so it can be searched and
extracted."""

from __future__ import annotations

import io
import textwrap
from typing import Any, Mapping, Sequence

from matplotlib.figure import Figure

from controller.laps import METRIC_KEYS, METRIC_LABELS, compare
from server.reports import _doc
from server.reports.figures import (
    COLOR_A,
    COLOR_B,
    RunView,
    lap_traces,
    ltr_vs_lateral_accel,
    own_bins,
    pdf_document,
    pdf_page,
    roll_color,
    run_view,
    track_map,
)
from server.reports.ltr_bins import headline_note, in_headline, ltr_headline
from server.reports.ltr_kinds import headline_text, kind_rows, with_ltr_kinds
from server.reports.run_text import cell_text, meta_pairs, results_rows, run_metrics, short_kind, side_head
from server.reports.tables import lap_rows

A4 = (8.27, 11.69)  # inches, portrait: every page, tables and figures alike
# One table style for every table of a PDF: the font size, the header and the grid.
TABLE_FONT = 8.0
TABLE_HEAD_BG, TABLE_EDGE = "#eef1f5", "#c8cdd5"
FOOTER_H = 0.035  # the page-number band at the bottom [fraction of the page]
COMPARE_TITLE = "rollrace comparison: roll ON vs. roll OFF"


class _Flow:
    """Tables and text laid out top to bottom on A4 pages; a table that does not fit starts a new page
    (and a table longer than a page is split across pages)."""

    LEFT, WIDTH, TOP, BOTTOM = 0.07, 0.86, 0.95, 0.04 + FOOTER_H

    def __init__(self) -> None:
        self.pages: list[Figure] = []
        self._new_page()

    def _new_page(self) -> None:
        self.fig = Figure(figsize=A4)
        self.pages.append(self.fig)
        self.y = self.TOP

    def _need(self, h: float) -> None:
        if self.y - h < self.BOTTOM and self.y < self.TOP:
            self._new_page()

    def text(self, s: str, size: float = 9.0, bold: bool = False, color: str = "black", gap: float = 0.4) -> None:
        h = size * (1.0 + gap) / 72 / A4[1]
        self._need(h)
        self.y -= h
        self.fig.text(self.LEFT, self.y, s, fontsize=size, fontweight="bold" if bold else "normal", color=color)

    def space(self, h: float = 0.012) -> None:
        self.y -= h

    def table(self, head: Sequence[str], rows: list[list[str]], title: str, col_widths: Sequence[float] | None = None) -> None:
        fontsize = TABLE_FONT
        row_h = fontsize * 1.9 / 72 / A4[1]
        title_h = 0.006 + 11 * 1.4 / 72 / A4[1]
        # the title goes with the table: a page that holds the title but not 3 rows starts anew
        if int((self.y - title_h - self.BOTTOM) / row_h) - 1 < min(len(rows), 3) and self.y < self.TOP:
            self._new_page()
        self.space(0.006)
        self.text(title, size=11, bold=True)
        if not rows:
            self.text("(none)", size=fontsize, color="0.4")
            return
        fit = max(1, int((self.y - self.BOTTOM) / row_h) - 1)
        chunk, rest = rows[:fit], rows[fit:]
        h = (len(chunk) + 1) * row_h
        self.y -= h + 0.004
        ax = self.fig.add_axes([self.LEFT, self.y, self.WIDTH, h])
        ax.axis("off")
        tbl = ax.table(cellText=chunk, colLabels=list(head), bbox=[0, 0, 1, 1], cellLoc="right", colLoc="center",
                       colWidths=list(col_widths) if col_widths else None)
        tbl.auto_set_font_size(False)
        tbl.set_fontsize(fontsize)
        for (r, c), cell in tbl.get_celld().items():
            cell.set_edgecolor(TABLE_EDGE)
            if r == 0:
                cell.set_facecolor(TABLE_HEAD_BG)
                cell.get_text().set_fontweight("bold")
            if c == 0:
                cell.get_text().set_horizontalalignment("left")
                cell.PAD = 0.02
        if rest:
            self._new_page()
            self.table(head, rest, f"{title} (continued)", col_widths)


def _meta_fields(doc: Mapping[str, Any]) -> list[tuple[str, Any]]:
    keep = ("Run id", "Track", "Plant", "Roll control", "Roll model", "Seed", "Clock", "Status",
            "MPC solve median / p99 / max [ms]", "Lift-offs / rollovers / off-track", "Code version", "Created")
    out = [(k, v) for k, v in meta_pairs(doc) if k in keep and v is not None]
    return out + _doc.param_summary(_doc.meta(doc))


def _clip(v: Any, n: int = 60) -> str:
    s = cell_text(v)
    return s if len(s) <= n else s[: n - 1] + "…"


def _subtitle(doc: Mapping[str, Any]) -> str:
    m = _doc.meta(doc)
    return " · ".join(str(x) for x in (m.get("track"), m.get("plant"), _doc.human_time(m.get("created_at")))
                      if x is not None)


_LAP_HEAD = ("Lap", "Time [s]", "Mean v", "Peak v", "Mean |a_y|", "Peak |a_y|", "Mean |CTE|", "Mean |LTR|", "Peak |LTR|")
_LAP_KEYS = ("time_s", "mean_speed_mps", "peak_speed_mps", "mean_lateral_accel_mps2", "peak_lateral_accel_mps2",
             "mean_abs_cte_m", "mean_abs_ltr", "peak_abs_ltr")


def _lap_cells(doc: Mapping[str, Any]) -> list[list[str]]:
    return [[str(r["lap"])] + [_doc.fnum(r[k]) for k in _LAP_KEYS] for r in lap_rows(doc)]


def on_a4(fig: Figure) -> Figure:
    """`fig` resized to an A4 page, its drawing kept at its own aspect ratio at the top of the
    page (above the page-number band): axes and figure texts moved into that box."""
    w, h = fig.get_size_inches()
    avail_w, avail_h = A4[0], A4[1] * (1.0 - FOOTER_H - 0.02)
    k = min(avail_w / w, avail_h / h)
    bw, bh = w * k / A4[0], h * k / A4[1]  # the drawing's box as page fractions
    x0, y0 = 0.5 * (1.0 - bw), 1.0 - 0.01 - bh
    boxes = [(ax, ax.get_position()) for ax in fig.axes]  # read all first: colorbars follow their axes
    fig.set_size_inches(A4)
    for ax, b in boxes:
        ax.set_position([x0 + b.x0 * bw, y0 + b.y0 * bh, b.width * bw, b.height * bh])
    for t in fig.texts + ([fig._suptitle] if getattr(fig, "_suptitle", None) is not None else []):
        tx, ty = t.get_position()
        t.set_position((x0 + tx * bw, y0 + ty * bh))
    return fig


def _figures(runs: Sequence[RunView], bins: list[dict] | None) -> list[Figure]:
    return [on_a4(f) for f in (lap_traces(runs), track_map(runs), ltr_vs_lateral_accel(runs, bins))]


def _number_pages(pages: Sequence[Figure], title: str) -> None:
    """A footer on every page: the report's title and "page i of n"."""
    n = len(pages)
    for i, fig in enumerate(pages, 1):
        fig.text(0.07, 0.018, title, fontsize=7, color="0.45", ha="left")
        fig.text(0.93, 0.018, f"page {i} of {n}", fontsize=7, color="0.45", ha="right")


def run_pages(doc: Mapping[str, Any], track: Any = None) -> list[Figure]:
    """The pages of run_report_pdf as Figures: results, laps, LTR bins, run and parameters, figures."""
    view = run_view(doc, "", roll_color(_doc.meta(doc).get("roll")), track)
    summ = run_metrics(doc, view)
    f = _Flow()
    f.text(f"rollrace run: {_doc.label(doc)}", size=16, bold=True)
    f.text(_subtitle(doc), size=9, color="0.35")
    rows = [[METRIC_LABELS[k], _doc.fnum(summ.get(k))] for k in METRIC_KEYS]
    rows.append(["Completed laps", cell_text(summ.get("completed_laps"))])
    f.table(("Metric", _doc.label(doc)), rows, "Results", [0.62, 0.38])
    f.text("Over the samples of completed laps; lateral acceleration, CTE and LTR as magnitudes.", size=7.5,
           color="0.35")
    f.table(_LAP_HEAD, _lap_cells(doc), "Laps")
    bins = own_bins(view)
    f.table(("|a_y| bin [m/s²]", "Samples", "Mean |LTR|"),
            [[f"{b['ay_lo']:.2f} - {b['ay_hi']:.2f}", str(b["n_a"]), _doc.fnum(b["ltr_a"])] for b in bins],
            "Mean |LTR| per |a_y| bin")
    f.table(("Run", "Value"), [[k, _clip(v)] for k, v in _meta_fields(doc)], "Run and parameters", [0.45, 0.55])
    return f.pages + _figures([view], None)


_KINDS_HEAD = ("LTR", "Mean B", "Mean A", "Delta %", "Peak B", "Peak A", "Delta %", "Best cut")


def _kind_cells(cmp: Mapping[str, Any]) -> list[list[str]]:
    """The rows of 'LTR by kind' (html._kinds_html's table); a missing kind's row is dashes (the note
    under the table says why: its words do not fit a cell)."""
    out = []
    for r in kind_rows(cmp):
        name = r["kind"] + (" (headline)" if r["headline"] else "")
        if not r["measured"]:
            out.append([name] + ["-"] * 7)
            continue
        m, p, cut = r["mean"], r["peak"], r["best_cut_pct"]
        out.append([name, _doc.fnum(m["b"]), _doc.fnum(m["a"]), _doc.fpct(m["delta_pct"]), _doc.fnum(p["b"]),
                    _doc.fnum(p["a"]), _doc.fpct(p["delta_pct"]), "-" if cut is None else f"{cut:.1f}%"])
    return out


def compare_pages(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any],
                  track: Any = None) -> list[Figure]:
    """The pages of compare_report_pdf as Figures: results table, LTR bins, LTR by kind, laps, runs, figures."""
    cmp = with_ltr_kinds(doc_a, doc_b, cmp)
    va, vb = run_view(doc_a, "A", COLOR_A, track), run_view(doc_b, "B", COLOR_B, track)
    f = _Flow()
    f.text(COMPARE_TITLE, size=16, bold=True)
    f.text(f"A: {va.label}    B: {vb.label}    {_subtitle(doc_a)}", size=9, color="0.35")
    rows = [[lab, _doc.fnum(b), _doc.fnum(a), _doc.fpct(d)] for _, lab, b, a, d in results_rows(cmp)]
    rows.append(["Completed laps", cell_text(cmp.get("b", {}).get("completed_laps")),
                 cell_text(cmp.get("a", {}).get("completed_laps")), ""])
    head = ("Metric", side_head(cmp.get("b", {}), "B"), side_head(cmp.get("a", {}), "A"), "Delta %")
    f.table(head, rows, "Results: baseline vs. active roll control", [0.4, 0.2, 0.2, 0.2])
    f.text("Delta % = 100 (A - B) / B, over completed laps, recomputed from the samples.", size=7.5, color="0.35")
    f.space()
    bins = cmp.get("ltr_bins") or []
    h = ltr_headline(bins)
    f.text(f"Max mean |LTR| reduction at matched |a_y| ({short_kind(cmp)}): {_doc.fnum(h['best_pct'], 1)}%"
           + ("" if h["best_bin"] is None else f" (bin {h['best_bin']['ay_lo']:.2f} - {h['best_bin']['ay_hi']:.2f} m/s²)"),
           size=11, bold=True)
    brows = [[f"{b['ay_lo']:.2f} - {b['ay_hi']:.2f}", str(b["n_b"]), _doc.fnum(b["ltr_b"]), str(b["n_a"]),
              _doc.fnum(b["ltr_a"]), "-" if b["reduction_pct"] is None else f"{b['reduction_pct']:.1f}%",
              in_headline(b)] for b in h["bins"]]
    f.table(("|a_y| bin [m/s²]", "n (B)", "|LTR| (B)", "n (A)", "|LTR| (A)", "Reduction", "In headline"), brows,
            "Mean |LTR| at matched |a_y| (reduction = 100 (B - A) / B)", [0.16, 0.08, 0.12, 0.08, 0.12, 0.12, 0.32])
    for line in textwrap.wrap(headline_note(h), 130):
        f.text(line, size=7.5, color="0.35", gap=0.2)
    f.table(_KINDS_HEAD, _kind_cells(cmp), "LTR by kind", [0.2, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.2])
    for line in textwrap.wrap(headline_text(cmp), 130):  # one text call is one line: wrap to the page
        f.text(line, size=7.5, color="0.35", gap=0.2)
    for r in kind_rows(cmp):
        f.text(f"{r['kind']}: {r['note']}" + ("" if r["measured"] else f" ({r['missing']})"), size=7.5, color="0.35",
               gap=0.2)
    f.table(_LAP_HEAD, _lap_cells(doc_b), f"Laps B: {vb.label}")
    f.table(_LAP_HEAD, _lap_cells(doc_a), f"Laps A: {va.label}")
    fa, fb = dict(_meta_fields(doc_a)), dict(_meta_fields(doc_b))
    f.table(("Run", "B", "A"), [[k, _clip(fb.get(k), 40), _clip(fa.get(k), 40)] for k in dict.fromkeys(list(fb) + list(fa))],
            "Runs and parameters", [0.36, 0.32, 0.32])
    return f.pages + _figures([va, vb], bins)


def _pdf_bytes(pages: Sequence[Figure], title: str) -> bytes:
    _number_pages(pages, title)
    buf = io.BytesIO()
    with pdf_document(buf, {"Title": title, "Creator": "rollrace", "CreationDate": None, "ModDate": None}) as pdf:
        for fig in pages:
            pdf_page(pdf, fig)
    return buf.getvalue()


def run_report_pdf(doc: Mapping[str, Any], track: Any = None) -> bytes:
    """One run: results, laps, LTR per |a_y| bin, run and parameters, then the figures (A4 portrait)."""
    return _pdf_bytes(run_pages(doc, track), f"rollrace run: {_doc.label(doc)}")


def compare_report_pdf(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any] | None = None,
                       track: Any = None) -> bytes:
    """A (roll ON) vs B (roll OFF): the results table on the title page, then bins, laps, runs, figures."""
    cmp = compare(doc_a, doc_b) if cmp is None else cmp
    return _pdf_bytes(compare_pages(doc_a, doc_b, cmp, track), COMPARE_TITLE)
