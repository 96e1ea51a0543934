"""A self-contained 2D replay of the fastest lap: inline SVG plus a few lines of plain JavaScript
(no libraries, nothing fetched), for reports that must open from disk.

The 3D replay (server.reports.replay3d) sits beside it where viser is installed. Each run is a robot marker (outline in
the run's color, fill colored by |LTR|) moving along its fastest lap; two runs race side by side.
"""

from __future__ import annotations

import html
import json
from typing import Sequence

import numpy as np

from server.reports import _doc
from server.reports.figures import RunView

# viridis at 0, .25, .5, .75, 1 (the track map's |LTR| colormap)
_VIRIDIS = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]]


def _robot_size(r: RunView) -> tuple[float, float]:
    veh = (_doc.meta(r.doc).get("params") or {}).get("vehicle") or {}
    try:
        length = float(veh.get("l_f", 0.2)) + float(veh.get("l_r", 0.3))
        width = float(veh.get("robot_width_m", 0.45))
    except (TypeError, ValueError):
        length, width = 0.5, 0.45
    return length, width


def _poly(x: np.ndarray, y: np.ndarray, close: bool = False) -> str:
    pts = " ".join(f"{a:.3f},{-b:.3f}" for a, b in zip(x, y))
    return pts + (f" {x[0]:.3f},{-y[0]:.3f}" if close and len(x) else "")


def replay_html(runs: Sequence[RunView], dom_id: str = "replay") -> str:
    """An HTML fragment (div with an inline SVG, controls and an inline script)."""
    track = next((r.track for r in runs if r.track is not None), None)
    xs, ys = [], []
    layers = []
    if track is not None:
        left, right = track.boundaries()
        for b in (left, right):
            xs.append(b[:, 0]), ys.append(b[:, 1])
            layers.append(f'<polyline class="bound" points="{_poly(b[:, 0], b[:, 1], True)}"/>')
        layers.append(f'<polyline class="center" points="{_poly(track.x, track.y, True)}"/>')
    data_runs = []
    vmax = 0.0
    for k, r in enumerate(runs):
        x, y = r.lap_col("x"), r.lap_col("y")
        t = r.lap_col("t")
        if x is None or len(x) == 0:
            continue
        xs.append(x), ys.append(y)
        if track is None:
            layers.append(f'<polyline class="ghost" points="{_poly(r.cols["x"], r.cols["y"])}"/>')
        layers.append(f'<polyline class="trail" style="stroke:{_css_color(r.color)}" points="{_poly(x, y)}"/>')
        ltr = r.lap_col("ltr")
        vmax = max(vmax, float(np.nanmax(np.abs(ltr))))

        def col(name: str, digits: int = 4):
            c = r.lap_col(name)
            return None if c is None else [None if not np.isfinite(v) else round(float(v), digits) for v in c]

        data_runs.append({
            "name": r.name, "tag": r.tag or "run", "color": _css_color(r.color), "lap": r.lap_title,
            "t": [round(float(v), 4) for v in (t - t[0])], "x": col("x"), "y": col("y"), "psi": col("psi"),
            "v": col("v", 3), "ltr": col("ltr", 3), "theta": col("theta", 4), "s": [round(float(v), 3) for v in r.lap.s],
            "size": _robot_size(r),
        })
    if not data_runs:
        return '<p class="note">No samples to replay.</p>'
    allx, ally = np.concatenate(xs), np.concatenate(ys)
    pad = 0.5
    x0, x1 = float(np.nanmin(allx)) - pad, float(np.nanmax(allx)) + pad
    y0, y1 = float(np.nanmin(ally)) - pad, float(np.nanmax(ally)) + pad
    robots = []
    for k, d in enumerate(data_runs):
        length, width = d["size"]
        # body rectangle centred on the reference point, with a nose triangle pointing along +x (heading)
        robots.append(
            f'<g class="robot" data-k="{k}"><rect x="{-length / 2:.3f}" y="{-width / 2:.3f}" width="{length:.3f}" '
            f'height="{width:.3f}" rx="0.05" style="stroke:{d["color"]}"/>'
            f'<polygon points="{length / 2:.3f},0 {length / 2 - 0.15:.3f},{width / 4:.3f} {length / 2 - 0.15:.3f},{-width / 4:.3f}" '
            f'style="fill:{d["color"]}"/></g>'
        )
    payload = {"runs": data_runs, "ltr_max": vmax or 1.0, "viridis": _VIRIDIS}
    data_json = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    did = html.escape(dom_id)
    return f"""<div class="replay" id="{did}">
<svg class="replay-svg" viewBox="{x0:.3f} {-y1:.3f} {x1 - x0:.3f} {y1 - y0:.3f}" role="img" aria-label="lap replay">
{''.join(layers)}
{''.join(robots)}
</svg>
<div class="replay-controls"><button type="button" class="play">Pause</button>
<input type="range" class="scrub" min="0" max="1" step="0.01" value="0" aria-label="time">
<select class="rate" aria-label="playback rate"><option value="0.25">0.25x</option><option value="0.5">0.5x</option>
<option value="1" selected>1x</option><option value="2">2x</option></select></div>
<pre class="readout"></pre>
<script type="application/json" class="replay-data">{data_json}</script>
<script>{_JS.replace("__ID__", did)}</script>
</div>"""


def _css_color(c: str) -> str:
    from matplotlib.colors import to_hex

    return to_hex(c)


_JS = r"""
(function () {
  var root = document.getElementById("__ID__");
  var data = JSON.parse(root.querySelector(".replay-data").textContent);
  var robots = root.querySelectorAll(".robot");
  var btn = root.querySelector(".play"), scrub = root.querySelector(".scrub");
  var rate = root.querySelector(".rate"), readout = root.querySelector(".readout");
  var T = 0;
  data.runs.forEach(function (r) { T = Math.max(T, r.t[r.t.length - 1]); });
  scrub.max = T.toFixed(2);
  var t = 0, playing = true, last = null, HOLD = 1.0;
  function at(r, tq) {  // linear interpolation of run r at time tq (clamped to its lap)
    var a = r.t, n = a.length, lo = 0, hi = n - 1;
    if (tq <= a[0]) hi = 0; else if (tq >= a[n - 1]) lo = hi = n - 1;
    else { while (hi - lo > 1) { var m = (lo + hi) >> 1; if (a[m] <= tq) lo = m; else hi = m; } }
    var f = hi === lo ? 0 : (tq - a[lo]) / (a[hi] - a[lo]);
    function g(k) { var c = r[k]; if (!c) return null; var u = c[lo], w = c[hi];
      if (u === null || w === null) return u; return u + f * (w - u); }
    var p0 = r.psi[lo], p1 = r.psi[hi];  // unwrap heading across +-pi
    var dp = Math.atan2(Math.sin(p1 - p0), Math.cos(p1 - p0));
    return { x: g("x"), y: g("y"), psi: p0 + f * dp, v: g("v"), ltr: g("ltr"), theta: g("theta"), s: g("s"),
             done: tq >= a[n - 1] };
  }
  function color(u) {
    var c = data.viridis, k = Math.max(0, Math.min(1, u)) * (c.length - 1), i = Math.min(c.length - 2, Math.floor(k)), f = k - i;
    return "rgb(" + [0, 1, 2].map(function (j) { return Math.round(c[i][j] + f * (c[i + 1][j] - c[i][j])); }).join(",") + ")";
  }
  function fmt(x, d) { return x === null ? "-" : (x >= 0 ? " " : "") + x.toFixed(d); }
  function draw() {
    var lines = [];
    data.runs.forEach(function (r, k) {
      var q = at(r, t), g = robots[k];
      g.setAttribute("transform", "translate(" + q.x.toFixed(3) + "," + (-q.y).toFixed(3) + ") rotate(" +
        (-q.psi * 180 / Math.PI).toFixed(2) + ")");
      g.querySelector("rect").style.fill = color(Math.abs(q.ltr) / data.ltr_max);
      lines.push(r.tag + "  t " + Math.min(t, r.t[r.t.length - 1]).toFixed(2) + " s  s " + fmt(q.s, 2) + " m  v " +
        fmt(q.v, 2) + " m/s  LTR " + fmt(q.ltr, 3) + "  roll [deg] " + fmt(q.theta * 180 / Math.PI, 1) +
        (q.done ? "  (finished)" : "") + "   " + r.name + ", " + r.lap);
    });
    readout.textContent = lines.join("\n");
    scrub.value = Math.min(t, T).toFixed(2);
  }
  function frame(ts) {
    if (playing) {
      if (last !== null) { t += (ts - last) / 1000 * parseFloat(rate.value); if (t > T + HOLD) t = 0; }
      last = ts;
    } else last = null;
    draw();
    window.requestAnimationFrame(frame);
  }
  btn.addEventListener("click", function () { playing = !playing; btn.textContent = playing ? "Pause" : "Play"; });
  scrub.addEventListener("input", function () { t = parseFloat(scrub.value); draw(); });
  draw();
  window.requestAnimationFrame(frame);
})();
"""
