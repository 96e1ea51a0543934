"""An MCAP recording of one run, for Foxglove (and Rerun, which opens MCAP too), written with the
foxglove-sdk's schemas (server.reports.foxglove_msgs has the topics and frames).

Per sample: `/tf` (foxglove.FrameTransforms: world -> heading -> base_link) and the plottable
scalars (`/vehicle`, `/ltr` both kinds, `/command`, `/mpc` solve time, `/wheel_loads` where the
plant measures them); once, at the first sample: `/scene/track` (edges, centre line, the raceline
by speed when known, the driven path by |LTR|) and `/scene/robot` (the body, in base_link); per
MPC plan, where the document carries them (`doc["plans"]`: [{"t", "x": [...], "y": [...]}], the
live stream's plan messages): `/mpc/horizon`; per timed lap, at its end: `/laps`. The run's meta
goes in an MCAP metadata record "rollrace.run".

Times: log time = meta.created_at in whole seconds (a stored run: when it was created; a run
file: when it was written; else the epoch) + t, in ns; every message lies within the samples'
time range, so the file's time range is the run's. The layout for
Foxglove's app is shipped beside this module (server/reports/foxglove_layout.json).
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import math
from typing import Any, Mapping

import numpy as np

from server.reports import _doc
from server.reports import foxglove_msgs as fx
from server.reports.colors import roll_color
from server.reports.ltr_kinds import ltr_columns

MCAP_MAGIC = b"\x89MCAP0\r\n"  # every MCAP file starts with these 8 bytes


def start_ns(doc: Mapping[str, Any]) -> int:
    """The run's t = 0 in ns since the epoch: meta.created_at (ISO text, naive as UTC), else 0."""
    value = _doc.meta(doc).get("created_at")
    t = None
    if isinstance(value, str) and value.strip():
        try:
            t = _dt.datetime.fromisoformat(value.strip().replace("Z", "+00:00"))
        except ValueError:
            t = None
    elif isinstance(value, _dt.datetime):
        t = value
    if t is None:
        return 0
    t = t.replace(tzinfo=_dt.timezone.utc) if t.tzinfo is None else t
    return int(round(t.timestamp())) * 1_000_000_000


def _raceline_xyv(raceline: Any) -> dict[str, np.ndarray] | None:
    """{"x", "y", "v"} of a raceline dict (controller.raceline.files) or Raceline object, else None."""
    if raceline is None:
        return None
    get = raceline.get if isinstance(raceline, Mapping) else lambda k: getattr(raceline, k, None)
    try:
        out = {k: np.asarray(get(k), dtype=float) for k in ("x", "y")}
        v = get("v")
        out["v"] = np.asarray(v, dtype=float) if v is not None else np.zeros(len(out["x"]))
    except (TypeError, ValueError):
        return None
    if any(a.ndim != 1 or len(a) != len(out["x"]) for a in out.values()) or len(out["x"]) < 2:
        return None
    return out


def _meta_strings(doc: Mapping[str, Any]) -> dict[str, str]:
    m = _doc.meta(doc)
    out = {"label": _doc.label(doc)}
    for k in ("run_id", "track", "plant", "roll", "roll_model", "seed", "clock", "status", "v_max",
              "code_version", "created_at"):
        if m.get(k) is not None:
            out[k] = str(m[k])
    s = doc.get("summary") or {}
    for k in ("mean_lap_time_s", "fastest_lap_s", "mean_abs_ltr", "peak_abs_ltr"):
        if isinstance(s.get(k), (int, float)):
            out[k] = repr(float(s[k]))
    if m.get("params") is not None:
        out["params"] = json.dumps(m["params"], sort_keys=True, default=str)
    return out


def run_recording_mcap(doc: Mapping[str, Any], track: Any = None, raceline: Any = None) -> bytes:
    """The run as MCAP bytes (see the module's text). track: a Track or track dict (default
    doc["track"]); raceline: a raceline dict or Raceline (default doc["raceline"])."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

    cols = _doc.samples(doc)
    t = cols["t"]
    n = len(t)
    if n == 0:
        raise _doc.ReportError("run document has no samples to record")
    m = _doc.meta(doc)
    h, w, _ = fx.vehicle_geometry(m)
    # Both LTRs per sample, vectorised (the live server derives them row by row with fx.derived).
    cols.update(ltr_columns(m, cols))

    base = start_ns(doc)
    ns = base + np.round(t * 1e9).astype(np.int64)
    t_first, t_last = int(ns[0]), int(ns[-1])
    clamp = lambda x: min(max(int(x), t_first), t_last)  # noqa: E731

    buf = io.BytesIO()
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(buf, context=ctx)
    try:
        tf = FrameTransformsChannel(fx.TF_TOPIC, context=ctx)
        track_ch = SceneUpdateChannel(fx.TRACK_TOPIC, context=ctx)
        robot_ch = SceneUpdateChannel(fx.ROBOT_TOPIC, context=ctx)
        topics = fx.scalar_topics(c for c in cols if np.isfinite(cols[c]).any())
        scalars = {topic: foxglove.Channel(topic, schema=fx.json_schema(topic), context=ctx) for topic in topics}

        trk = _doc.track_geometry(doc, track)
        rl = _raceline_xyv(raceline if raceline is not None else doc.get("raceline"))
        path = None
        if "x" in cols and "y" in cols:
            path = (cols["x"], cols["y"], np.abs(cols.get("ltr", np.zeros(n))))
        track_ch.log(fx.track_scene(t_first, trk, rl, path), log_time=t_first)
        robot_ch.log(fx.robot_scene(t_first, roll_color(m.get("roll")), h, w), log_time=t_first)

        zero = np.zeros(n)
        x, y = cols.get("x", zero), cols.get("y", zero)
        psi, theta = cols.get("psi", zero), cols.get("theta", zero)
        names = list(cols)
        for i in range(n):
            ti = int(ns[i])
            if math.isfinite(x[i]) and math.isfinite(y[i]):
                tf.log(fx.transforms(float(x[i]), float(y[i]), float(np.nan_to_num(psi[i])), float(theta[i]), ti),
                       log_time=ti)
            row = {c: float(cols[c][i]) for c in names}
            for topic, msg in fx.scalar_messages(row, topics).items():
                scalars[topic].log(msg, log_time=ti)

        plans = doc.get("plans") or []
        if plans:
            horizon = SceneUpdateChannel(fx.HORIZON_TOPIC, context=ctx)
            for p in plans:
                tp = clamp(base + round(float(p["t"]) * 1e9))
                horizon.log(fx.horizon_scene(tp, p.get("x") or [], p.get("y") or []), log_time=tp)
        laps = doc.get("laps") or []
        if laps:
            laps_ch = foxglove.Channel(fx.LAPS_TOPIC, schema=fx.LAP_SCHEMA, context=ctx)
            for row in laps:
                msg = {"lap": int(row["lap"]), "time_s": float(row["time_s"])}
                msg |= {k: float(row[k]) for k in ("t_start", "t_end") if isinstance(row.get(k), (int, float))}
                t_end = row.get("t_end", msg["time_s"] + float(row.get("t_start", 0.0)))
                laps_ch.log(msg, log_time=clamp(base + round(float(t_end) * 1e9)))
        writer.write_metadata("rollrace.run", _meta_strings(doc))
    finally:
        writer.close()
    return buf.getvalue()
