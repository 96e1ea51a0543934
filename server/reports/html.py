"""Self-contained HTML reports of one run and of a roll ON / roll OFF comparison.

Everything is inline: CSS, figures as SVG text from matplotlib, the lap replay as SVG plus plain
JavaScript, and the 3D replay (server.reports.replay3d: viser's self-contained player page with the
recorded scene) as the `srcdoc` of an iframe. Nothing is loaded from the network, so a report opens
from disk on an offline machine.
Numbers print with 3 decimals (Delta % with 1, signed); every number cell of the results tables
also carries its exact value in `data-value`.
"""

from __future__ import annotations

import html as _html
import json
import logging
from typing import Any, Iterable, Mapping, Sequence

from controller.laps import METRIC_KEYS, METRIC_LABELS, compare
from server.reports import _doc
from server.reports.figures import (
    COLOR_A,
    COLOR_B,
    RunView,
    lap_traces,
    ltr_vs_lateral_accel,
    own_bins,
    roll_color,
    run_view,
    svg_text,
    track_map,
)
from server.reports.ltr_bins import headline_note, in_headline, ltr_headline
from server.reports.ltr_kinds import headline_text, kind_rows, with_ltr_kinds
from server.reports.replay import replay_html
from server.reports.run_text import cell_text, meta_pairs, results_rows, run_metrics, short_kind, side_head
from server.reports.replay3d import replay3d_html
from server.reports.tables import lap_rows

_CSS = """
:root { --fg:#1d2430; --muted:#5b6472; --line:#d8dde5; --head:#f2f4f7; --a:__A__; --b:__B__; }
* { box-sizing: border-box; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--fg);
       margin: 0 auto; padding: 24px; max-width: 1100px; }
h1 { font-size: 1.6em; margin: 0 0 4px; } h2 { font-size: 1.2em; margin: 28px 0 8px; border-bottom: 1px solid var(--line); padding-bottom: 4px; }
.sub { color: var(--muted); margin: 0 0 12px; }
table.report-table { border-collapse: collapse; margin: 6px 0 10px; font-variant-numeric: tabular-nums; font-size: 13px; }
.report-table th, .report-table td { border: 1px solid var(--line); padding: 3px 9px; text-align: right; }
.report-table th { background: var(--head); font-weight: 600; }
.report-table td.k, .report-table th.k { text-align: left; }
.report-table tr.aux td { color: var(--muted); }
td.pos { color: #1a7f37; } td.neg { color: #b3261e; }
.fig { max-width: 100%; height: auto; display: block; }
figure { margin: 10px 0 18px; } figcaption { color: var(--muted); font-size: .92em; }
.note { color: var(--muted); font-size: .92em; }
.replay-svg { width: 100%; max-height: 520px; background: #fafbfc; border: 1px solid var(--line); }
.replay .bound { fill: none; stroke: #555; stroke-width: .03; }
.replay .center { fill: none; stroke: #aaa; stroke-width: .015; stroke-dasharray: .1 .08; }
.replay .ghost { fill: none; stroke: #ccc; stroke-width: .02; }
.replay .trail { fill: none; stroke-width: .025; opacity: .55; }
.replay .robot rect { stroke-width: .04; }
.replay-controls { display: flex; gap: 10px; align-items: center; margin: 6px 0; }
.replay-controls .scrub { flex: 1; }
.replay3d { width: 100%; height: 560px; border: 1px solid var(--line); display: block; background: #fff; }
.readout { font: 12px/1.4 ui-monospace, "DejaVu Sans Mono", monospace; background: var(--head); padding: 6px 8px; margin: 0; white-space: pre-wrap; }
details pre { font: 11px/1.35 ui-monospace, "DejaVu Sans Mono", monospace; max-height: 420px; overflow: auto; background: var(--head); padding: 8px; }
footer { margin-top: 32px; color: var(--muted); font-size: .85em; }
@media print { .replay, .replay3d { display: none; } h2 { break-after: avoid; } figure { break-inside: avoid; } }
""".replace("__A__", COLOR_A).replace("__B__", COLOR_B)

TABLE_CLASS = "report-table"
e = _html.escape
log = logging.getLogger("rollrace.reports")


def _num_td(x: Any, digits: int = 3, cls: str = "") -> str:
    val = "" if x is None else f' data-value="{e(repr(float(x)))}"'
    c = f' class="{cls}"' if cls else ""
    return f"<td{c}{val}>{_doc.fnum(x, digits)}</td>"


def _pct_td(x: Any) -> str:
    if x is None:
        return "<td>-</td>"
    return f'<td data-value="{e(repr(float(x)))}">{_doc.fpct(x)}</td>'


def _table(head: Sequence[str], rows: Iterable[str], table_id: str = "", left: int = 1) -> str:
    k_cls = ' class="k"'
    ths = "".join(f"<th{k_cls if i < left else ''}>{e(h)}</th>" for i, h in enumerate(head))
    tid = f' id="{e(table_id)}"' if table_id else ""
    # one class for every table of a report: one look, whatever the table holds
    return f'<table class="{TABLE_CLASS}"{tid}><thead><tr>{ths}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _kv_rows(pairs: Iterable[tuple[str, Any]]) -> list[str]:
    return [f'<tr><td class="k">{e(str(k))}</td><td class="k">{e(cell_text(v))}</td></tr>' for k, v in pairs]


def _page(title: str, subtitle: str, body: str, footer: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{e(title)}</title><style>{_CSS}</style></head><body>"
        f"<header><h1>{e(title)}</h1><p class=\"sub\">{e(subtitle)}</p></header>"
        f"{body}<footer>{e(footer)}</footer></body></html>\n"
    )


def _figure(svg: str, caption: str) -> str:
    return f"<figure>{svg}<figcaption>{e(caption)}</figcaption></figure>"


def _figures(runs: Sequence[RunView], bins: list[dict] | None) -> str:
    what = "each run's" if len(runs) > 1 else "the run's"
    parts = [
        _figure(svg_text(lap_traces(runs), "lap-traces"),
                f"Speed, LTR, roll angle [deg] (dotted: the steady-state roll theta* = -v psi_dot / g) and lateral "
                f"acceleration against distance along {what} fastest lap."),
        _figure(svg_text(track_map(runs), "track-map"),
                f"{what.capitalize()} fastest lap on the track, colored by |LTR| on one scale."),
        _figure(svg_text(ltr_vs_lateral_accel(runs, bins), "ltr-vs-ay"),
                "|LTR| against |a_y| over the samples of completed laps, with the mean |LTR| per |a_y| bin "
                "(bins with too few samples left out)."),
    ]
    return "<section id=\"figures\"><h2>Figures</h2>" + "".join(parts) + "</section>"


def _replay_section(runs: Sequence[RunView]) -> str:
    return ("<section id=\"replay-section\"><h2>Replay of the fastest lap</h2>"
            "<p class=\"note\">2D replay (inline SVG and JavaScript, no libraries): robot outline in the run's color, "
            "fill colored by |LTR| on the track map's scale.</p>" + replay_html(runs) + "</section>")


def _replay3d_section(runs: Sequence[RunView], enabled: bool = True) -> str:
    """The 3D replay (viser's player page) in an iframe's srcdoc; a note where it cannot be built."""
    if not enabled:
        return ""
    head = '<section id="replay3d-section"><h2>3D replay of the fastest lap</h2>'
    try:
        page = replay3d_html(runs)
    except Exception as exc:  # noqa: BLE001 - an optional view must not cost the user the report
        log.exception("3D replay failed")
        return head + f'<p class="note">The 3D replay could not be built ({e(type(exc).__name__)}).</p></section>'
    if page is None:
        return head + '<p class="note">No 3D replay: viser is not installed where this report was built.</p></section>'
    who = "each run's robot, its color on the trunk," if len(runs) > 1 else "the robot"
    note = (f'<p class="note">viser scene recorded at up to 20 frames per second: {who} driving its fastest lap, '
            "legs leaned for the roll by MuJoCo kinematics; paths colored by |LTR| on the track map's scale. "
            "Drag to orbit, scroll to zoom; play, pause and scrub with the timeline at the bottom.</p>")
    # sandbox: the player gets its own opaque origin (and, in Chromium, its own renderer process,
    # so the 2D replay's animation does not slow it down); it needs scripts only
    return (head + note + '<iframe class="replay3d" title="3D replay of the fastest lap" sandbox="allow-scripts" '
            f'srcdoc="{e(page)}"></iframe></section>')


_LAP_HEAD = ("Lap", "Time [s]", "Start [s]", "End [s]", "Mean v [m/s]", "Peak v [m/s]", "Mean |a_y| [m/s²]",
             "Peak |a_y| [m/s²]", "Mean |CTE| [m]", "Peak |CTE| [m]", "Mean |LTR|", "Peak |LTR|")
_LAP_KEYS = ("time_s", "t_start", "t_end", "mean_speed_mps", "peak_speed_mps", "mean_lateral_accel_mps2",
             "peak_lateral_accel_mps2", "mean_abs_cte_m", "peak_abs_cte_m", "mean_abs_ltr", "peak_abs_ltr")


def _lap_table(doc: Mapping[str, Any], table_id: str, fastest: int | None) -> str:
    rows = lap_rows(doc)
    if not rows:
        return '<p class="note">No completed lap.</p>'
    out = []
    for r in rows:
        mark = " (fastest)" if r["lap"] == fastest else ""
        out.append(f'<tr><td class="k">{r["lap"]}{mark}</td>' + "".join(_num_td(r[k]) for k in _LAP_KEYS) + "</tr>")
    return _table(_LAP_HEAD, out, table_id)


_DELIVERY_INPUTS = (("a_x", "a_x"), ("m_psi", "M_psi"), ("m_theta", "M_theta"))


def _delivery_section(doc: Mapping[str, Any]) -> str:
    """The delivered command identified from the run's own telemetry (as GET /api/runs/{id}/delivery
    and the run page), each gain that the run cannot identify named as such, with why."""
    from controller.params import Params, ParamsError, with_overrides
    from controller.sysid.delivery import run_delivery

    m = _doc.meta(doc)
    try:
        params = with_overrides(Params(), m.get("params") or {})
    except ParamsError:
        params = Params()
    cols = {k: v.tolist() for k, v in _doc.samples(doc).items()}
    d = run_delivery(cols, params, m.get("plant"), m.get("roll_model"))
    head = '<section id="delivery"><h2>Delivered command</h2>'
    if d["inputs"] is None:
        return head + f'<p class="note">{e(d["note"])}.</p></section>'
    rows, why = [], []
    for key, label in _DELIVERY_INPUTS:
        x = d["inputs"][key]
        ci = x.get("gain_ci") or [None, None]
        ok = x["identifiable"]
        name = e(label) + ("" if ok else " (not identifiable)")
        rows.append(f'<tr data-key="{key}" data-identifiable="{str(ok).lower()}"><td class="k">{name}</td>'
                    f'{_num_td(x["gain"], 2)}<td>{_doc.fnum(ci[0], 2)} - {_doc.fnum(ci[1], 2)}</td>'
                    f'{_num_td(x["delay_s"], 2)}{_num_td(d["paper"][key], 2)}</tr>')
        if not ok:
            why.append(f'<li data-key="{key}">{e(label)}: {e(x["why_not"])}</li>')
    table = _table(("Input", "Gain", "Gain 95 %", "Delay [s]", "Paper gain"), rows, "delivery-table")
    note = ('<p class="note">Delivered vs commanded, identified from this run (the paper\'s tuning method): delay by '
            'cross-correlation, gain through the origin, 95 % block-bootstrap intervals.</p>')
    return head + table + note + (f'<p>Not identifiable from this run:</p><ul>{"".join(why)}</ul>' if why else "") \
        + "</section>"


def _params_details(m: Mapping[str, Any]) -> str:
    params = m.get("params")
    if not params:
        return ""
    return ("<details><summary>All parameters (as recorded with the run: SI units, angles in rad)</summary><pre>"
            + e(json.dumps(params, indent=2, sort_keys=False, default=str)) + "</pre></details>")


def _events(doc: Mapping[str, Any], table_id: str = "events-table") -> str:
    ev = doc.get("events") or []
    if not ev:
        return '<p class="note">No events (lift-off, rollover, off-track, deadline miss).</p>'
    rows = []
    for x in ev[:200]:
        x = dict(x) if isinstance(x, Mapping) else {"event": x}
        t = x.pop("t", None)
        kind = x.pop("kind", None) or x.pop("type", None) or x.pop("event", None)
        rows.append(f'<tr>{_num_td(t, 2)}<td class="k">{e(cell_text(kind))}</td><td class="k">{e(json.dumps(x, default=str))}</td></tr>')
    more = f'<p class="note">{len(ev) - 200} more not shown.</p>' if len(ev) > 200 else ""
    return _table(("t [s]", "Event", "Detail"), rows, table_id, left=0) + more


# ----------------------------------------------------------------------------- run report


def run_report_html(doc: Mapping[str, Any], track: Any = None, replay3d: bool = True) -> str:
    """One run: results, replays (2D and 3D), figures, per-lap table, LTR bins, events, metadata.

    track: a controller.track.Track or track dict for the map (default doc['track'] if present;
    without one the map shows the driven path only). replay3d=False leaves the 3D replay out
    (about 0.9 MB and half a second less).
    """
    view = run_view(doc, "", roll_color(_doc.meta(doc).get("roll")), track)
    m = _doc.meta(doc)
    summ = run_metrics(doc, view)
    rows = [f'<tr data-key="{k}"><td class="k">{e(METRIC_LABELS[k])}</td>{_num_td(summ.get(k))}</tr>' for k in METRIC_KEYS]
    rows.append(f'<tr class="aux" data-key="completed_laps"><td class="k">Completed laps</td><td>{summ.get("completed_laps", "-")}</td></tr>')
    results = _table(("Metric", _doc.label(doc)), rows, "results")

    bins = own_bins(view)
    brows = [f'<tr><td class="k">{b["ay_lo"]:.2f} - {b["ay_hi"]:.2f}</td><td>{b["n_a"]}</td>{_num_td(b["ltr_a"])}</tr>' for b in bins]
    bins_html = _table(("|a_y| bin [m/s²]", "Samples", "Mean |LTR|"), brows, "ltr-bins") if bins else \
        '<p class="note">No |a_y| bin has enough samples.</p>'

    body = (
        f'<section id="summary"><h2>Results</h2>{results}'
        f'<p class="note">Over the samples of completed laps (the whole run when none completed); lateral '
        f'acceleration, CTE and LTR as magnitudes.</p></section>'
        + _replay_section([view]) + _replay3d_section([view], replay3d) + _figures([view], None)
        + f'<section id="laps"><h2>Laps</h2>{_lap_table(doc, "laps-table", view.lap.lap)}</section>'
        + f'<section id="bins"><h2>Mean |LTR| per |a_y| bin</h2>{bins_html}</section>'
        + f'<section id="events"><h2>Events</h2>{_events(doc)}</section>' + _delivery_section(doc)
        + '<section id="meta"><h2>Run</h2>' + _table(("Field", "Value"), _kv_rows(meta_pairs(doc)), "meta-table", 2)
        + "<h2>Parameters</h2>" + _table(("Parameter", "Value"), _kv_rows(_doc.param_summary(m)), "params-table", 2)
        + _params_details(m) + "</section>"
    )
    subtitle = " · ".join(str(x) for x in (m.get("track"), m.get("plant"), f"roll {_doc.roll_name(m.get('roll'))}",
                                             f"seed {m.get('seed')}", _doc.human_time(m.get("created_at"))) if x is not None)
    return _page(f"rollrace run: {_doc.label(doc)}", subtitle, body,
                 f"rollrace report · code version {m.get('code_version', 'unknown')}")


# ----------------------------------------------------------------------------- compare report


_KINDS_HEAD = ("LTR", "Mean |LTR| (B)", "Mean |LTR| (A)", "Delta %", "Peak |LTR| (B)", "Peak |LTR| (A)", "Delta %",
               "Best cut at matched |a_y|")


def _kinds_html(cmp: Mapping[str, Any]) -> str:
    """The table 'LTR by kind': formula and contact side by side, the headline's kind marked."""
    rows = []
    for r in kind_rows(cmp):
        name = f'{e(r["kind"])}{" (headline)" if r["headline"] else ""}'
        if not r["measured"]:
            rows.append(f'<tr class="aux" data-kind="{e(r["kind"])}"><td class="k">{name}</td>'
                        f'<td class="k" colspan="7">{e(r["missing"])}</td></tr>')
            continue
        m, p, cut = r["mean"], r["peak"], r["best_cut_pct"]
        rows.append(f'<tr data-kind="{e(r["kind"])}"><td class="k">{name}</td>{_num_td(m["b"])}{_num_td(m["a"])}'
                    f'{_pct_td(m["delta_pct"])}{_num_td(p["b"])}{_num_td(p["a"])}{_pct_td(p["delta_pct"])}'
                    + (f'<td data-value="{e(repr(float(cut)))}">{cut:.1f}%</td>' if cut is not None else "<td>-</td>")
                    + "</tr>")
    notes = "; ".join(f'{r["kind"]}: {r["note"]}' for r in kind_rows(cmp))
    return (_table(_KINDS_HEAD, rows, "ltr-kinds")
            + f'<p class="note">{e(notes)}. Over the completed laps; best cut = the largest (B - A) / B of the '
              f'stable matched |a_y| bins of that kind (the rule above). {e(headline_text(cmp))}</p>')


_BINS_HEAD = ("|a_y| bin [m/s²]", "n (B)", "Mean |LTR| (B)", "n (A)", "Mean |LTR| (A)", "Reduction", "In headline")


def _bins_html(cmp: Mapping[str, Any], bins: list[dict]) -> str:
    """The matched-|a_y| bins (B, then A, then the reduction) with the bins the headline leaves
    out marked (server.reports.ltr_bins), and the headline under them."""
    if not bins:
        return '<p class="note">No |a_y| bin has enough samples in both runs.</p>'
    h = ltr_headline(bins)
    rows = []
    for b in h["bins"]:
        red = b["reduction_pct"]
        red_td = f'<td data-value="{e(repr(float(red)))}">{red:.1f}%</td>' if red is not None else "<td>-</td>"
        mark = in_headline(b)
        aux = "" if b["stable"] else ' class="aux"'
        rows.append(f'<tr{aux} data-stable="{str(b["stable"]).lower()}">'
                    f'<td class="k">{b["ay_lo"]:.2f} - {b["ay_hi"]:.2f}</td><td>{b["n_b"]}</td>{_num_td(b["ltr_b"])}'
                    f'<td>{b["n_a"]}</td>{_num_td(b["ltr_a"])}{red_td}<td class="k">{e(mark)}</td></tr>')
    best = h["best_bin"]
    where = (f" in the {best['ay_lo']:.2f} - {best['ay_hi']:.2f} m/s² bin" if best is not None
             else " (no bin is stable enough to make one)")
    return (_table(_BINS_HEAD, rows, "ltr-bins")
            + f'<p id="ltr-headline"><b>Max mean |LTR| reduction at matched |a_y| ({e(short_kind(cmp))}): '
              f'{_doc.fnum(h["best_pct"], 1)}%</b>{e(where)}.</p>'
            + f'<p class="note">{e(headline_note(h))} Bin width {_doc.fnum(cmp.get("ltr_bin_width"), 2)} m/s², '
              f'at least {cmp.get("ltr_bin_min_samples", "-")} samples per run for a bin to be listed.</p>')


def compare_report_html(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any] | None = None,
                        track: Any = None, replay3d: bool = True) -> str:
    """Candidate A (roll ON) against baseline B (roll OFF): the paper's results table
    (Metric | Roll OFF (B) | Roll ON (A) | Delta %), LTR at matched a_y, replays (2D, and 3D with
    both robots in one scene unless replay3d=False), figures, laps, metadata."""
    cmp = with_ltr_kinds(doc_a, doc_b, compare(doc_a, doc_b) if cmp is None else cmp)
    va = run_view(doc_a, "A", COLOR_A, track)
    vb = run_view(doc_b, "B", COLOR_B, track)
    head_b, head_a = side_head(cmp.get("b", {}), "B"), side_head(cmp.get("a", {}), "A")
    rows = []
    for key, lab, b, a, d in results_rows(cmp):
        rows.append(f'<tr data-key="{e(key)}"><td class="k">{e(lab)}</td>{_num_td(b)}{_num_td(a)}{_pct_td(d)}</tr>')
    ca, cb = cmp.get("a", {}).get("completed_laps"), cmp.get("b", {}).get("completed_laps")
    rows.append(f'<tr class="aux" data-key="completed_laps"><td class="k">Completed laps</td><td>{cell_text(cb)}</td>'
                f'<td>{cell_text(ca)}</td><td></td></tr>')
    results = _table(("Metric", head_b, head_a, "Delta %"), rows, "results")

    bins = cmp.get("ltr_bins") or []
    bins_html = _bins_html(cmp, bins)

    ma, mb = _doc.meta(doc_a), _doc.meta(doc_b)
    pa_, pb_ = meta_pairs(doc_a), meta_pairs(doc_b)
    meta_rows = [f'<tr><td class="k">{e(k)}</td><td class="k">{e(cell_text(vb_))}</td><td class="k">{e(cell_text(va_))}</td></tr>'
                 for (k, va_), (_, vb_) in zip(pa_, pb_)]
    psa, psb = dict(_doc.param_summary(ma)), dict(_doc.param_summary(mb))
    prm_rows = [f'<tr><td class="k">{e(k)}</td><td class="k">{e(cell_text(psb.get(k)))}</td><td class="k">{e(cell_text(psa.get(k)))}</td></tr>'
                for k in dict.fromkeys(list(psb) + list(psa))]
    fa, fb = _doc.flatten(ma.get("params") or {}), _doc.flatten(mb.get("params") or {})
    diff = [k for k in dict.fromkeys(list(fb) + list(fa)) if fa.get(k) != fb.get(k)]
    diff_html = (_table(("Parameter", "B", "A"), [
        f'<tr><td class="k">{e(k)}</td><td class="k">{e(cell_text(fb.get(k)))}</td><td class="k">{e(cell_text(fa.get(k)))}</td></tr>'
        for k in diff], "params-diff", 3) if diff else '<p class="note">The two runs used identical parameters.</p>')

    body = (
        f'<section id="summary"><h2>Results: baseline vs. active roll control</h2>{results}'
        f'<p class="note">B: {e(cmp.get("b", {}).get("label", "B"))}; A: {e(cmp.get("a", {}).get("label", "A"))}. '
        f'Recomputed from each run\'s samples over its completed laps; Delta % = 100 (A - B) / B.</p>'
        f'<h3>Mean |LTR| at matched |a_y| ({e(short_kind(cmp))})</h3>{bins_html}'
        f'<h3>LTR by kind</h3>{_kinds_html(cmp)}</section>'
        + _replay_section([va, vb]) + _replay3d_section([va, vb], replay3d) + _figures([va, vb], bins)
        + f'<section id="laps"><h2>Laps</h2><h3>B: {e(vb.label)}</h3>{_lap_table(doc_b, "laps-b", vb.lap.lap)}'
        + f'<h3>A: {e(va.label)}</h3>{_lap_table(doc_a, "laps-a", va.lap.lap)}</section>'
        + f'<section id="events"><h2>Events</h2><h3>B</h3>{_events(doc_b, "events-b")}'
        + f'<h3>A</h3>{_events(doc_a, "events-a")}</section>'
        + '<section id="meta"><h2>Runs</h2>' + _table(("Field", "B", "A"), meta_rows, "meta-table", 3)
        + "<h2>Parameters</h2>" + _table(("Parameter", "B", "A"), prm_rows, "params-table", 3)
        + "<h3>Parameters that differ</h3>" + diff_html
        + "<h3>B</h3>" + _params_details(mb) + "<h3>A</h3>" + _params_details(ma) + "</section>"
    )
    subtitle = f"A: {va.label} vs. B: {vb.label} · {ma.get('track') or mb.get('track') or ''}"
    versions = sorted({str(ma.get("code_version", "unknown")), str(mb.get("code_version", "unknown"))})
    return _page("rollrace comparison: roll ON vs. roll OFF", subtitle, body,
                 f"rollrace report · code version {', '.join(versions)}")
