"""A rerun (.rrd) recording of one run, for viewing in the rerun viewer (0.41).

A viewing artifact only: lap data lives in the database and in Parquet, and nothing here reads
.rrd files back (the format is still evolving between rerun releases). Writing a recording with the SDK sends
nothing over the network and prints no analytics notice; only the `rerun` CLI/viewer does, on its
first start (`rerun analytics disable` turns it off).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from server.reports import _doc
from server.reports.colors import roll_color
from server.reports.ltr_kinds import ltr_columns

# Time series logged on the "time" timeline (seconds since the run started): (column, entity, scale, name).
# ltr_formula / ltr_contact are derived here (server.reports.foxglove_msgs' definitions): both LTRs, named.
DEG = 180.0 / np.pi
SERIES: tuple[tuple[str, str, float, str], ...] = (
    ("v", "series/speed/v", 1.0, "speed v [m/s]"),
    ("a_y", "series/a_y/a_y", 1.0, "lateral accel. a_y [m/s^2]"),
    ("ltr", "series/ltr/telemetry", 1.0, "LTR, telemetry [-]"),
    ("ltr_formula", "series/ltr/formula", 1.0, "LTR, formula [-]"),
    ("ltr_contact", "series/ltr/contact", 1.0, "LTR, contact [-]"),
    ("theta", "series/roll/theta", DEG, "roll theta [deg]"),
    ("theta_star", "series/roll/theta_star", DEG, "theta* [deg]"),
    ("cte", "series/cte/cte", 1.0, "CTE [m]"),
    ("a_x_cmd", "series/command/a_x", 1.0, "a_x cmd [m/s^2]"),
    ("m_psi_cmd", "series/command/m_psi", 1.0, "M_psi cmd [N m]"),
    ("m_theta_cmd", "series/command/m_theta", 1.0, "M_theta cmd [N m]"),
    ("solve_ms", "series/mpc/solve_ms", 1.0, "MPC solve [ms]"),
)
# The blueprint's plots, top to bottom: (entity origin, title); each shows the series under it.
PLOTS: tuple[tuple[str, str], ...] = (
    ("series/speed", "speed v [m/s]"), ("series/ltr", "LTR, both kinds [-]"), ("series/roll", "roll and theta* [deg]"),
    ("series/a_y", "a_y [m/s^2]"), ("series/command", "commands"), ("series/mpc", "MPC solve [ms]"),
)
RRD_MAGIC = b"RRF2"  # rerun 0.41's file header: every .rrd it writes starts with these bytes


def _viridis(u: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    return (colormaps["viridis"](np.clip(u, 0.0, 1.0))[:, :3] * 255).astype(np.uint8)


def _meta_markdown(doc: Mapping[str, Any]) -> str:
    m = _doc.meta(doc)
    s = doc.get("summary") or {}
    lines = [f"# {_doc.label(doc)}", ""]
    shown = {"roll": _doc.roll_name, "created_at": _doc.human_time}  # as the other reports print them
    for k in ("track", "plant", "roll", "roll_model", "seed", "clock", "status", "code_version", "created_at"):
        if k in m:
            lines.append(f"- **{k}**: {shown.get(k, lambda v: v)(m[k])}")
    laps = doc.get("laps") or []
    if laps:
        lines += ["", "| lap | time [s] |", "|---:|---:|"] + [f"| {r['lap']} | {_doc.fnum(r.get('time_s'))} |" for r in laps]
    for k in ("mean_lap_time_s", "fastest_lap_s", "mean_speed_mps", "mean_abs_ltr", "peak_abs_ltr"):
        if k in s:
            lines.append(f"- {k}: {_doc.fnum(s[k])}")
    return "\n".join(lines)


def _blueprint(rrb) -> Any:
    """The layout the recording opens in (its default blueprint): the 3D track with the robot and
    the run's notes on the left, the plots of PLOTS on the right; no views added automatically."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="track and robot"),
                         rrb.TextDocumentView(origin="meta", name="run"), row_shares=[3, 1]),
            rrb.Vertical(*[rrb.TimeSeriesView(origin=origin, name=name) for origin, name in PLOTS]),
            column_shares=[3, 2],
        ),
        auto_layout=False, auto_views=False, collapse_panels=True,
    )


def run_recording_rrd(doc: Mapping[str, Any], track: Any = None) -> bytes:
    """The run as a rerun recording: the track and driven path in 3D (static), the robot's position
    and, where the document carries its plans (doc["plans"]), the MPC's predicted path over time;
    the time series of SERIES on the 'time' timeline; the blueprint of _blueprint, so it opens laid out."""
    import rerun as rr
    import rerun.blueprint as rrb

    cols = _doc.samples(doc)
    cols.update(ltr_columns(_doc.meta(doc), cols))
    t = cols["t"]
    trk = _doc.track_geometry(doc, track)
    rec = rr.RecordingStream("rollrace", recording_id=_doc.recording_id(doc), send_properties=False)
    with tempfile.TemporaryDirectory(prefix="rollrace-rrd-") as tmp:
        path = Path(tmp) / "run.rrd"
        rec.save(path, default_blueprint=_blueprint(rrb))
        rec.send_recording_name(_doc.label(doc))
        rec.log("meta", rr.TextDocument(_meta_markdown(doc), media_type=rr.MediaType.MARKDOWN), static=True)

        if trk is not None:
            left, right = trk.boundaries()
            z = lambda p: np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])  # noqa: E731
            close = lambda p: np.vstack([p, p[:1]])  # noqa: E731
            rec.log("world/track/bounds", rr.LineStrips3D([z(close(left)), z(close(right))], colors=[[90, 90, 90]],
                                                          radii=0.01), static=True)
            center = np.column_stack([trk.x, trk.y])
            rec.log("world/track/center", rr.LineStrips3D([z(close(center))], colors=[[170, 170, 170]], radii=0.004),
                    static=True)
        if "x" in cols and "y" in cols:
            xyz = np.column_stack([cols["x"], cols["y"], np.zeros(len(t))])
            ok = np.all(np.isfinite(xyz), axis=1)
            ltr = np.abs(np.nan_to_num(cols.get("ltr", np.zeros(len(t)))))
            vmax = float(ltr.max()) if len(ltr) and ltr.max() > 0 else 1.0
            rec.log("world/path", rr.Points3D(xyz[ok], colors=_viridis(ltr[ok] / vmax), radii=0.015), static=True)
            if ok.any():
                rec.send_columns("world/robot", indexes=[rr.TimeColumn("time", duration=t[ok])],
                                 columns=rr.Points3D.columns(positions=xyz[ok] + [0.0, 0.0, 0.05]))
                rgb = [int(roll_color(_doc.meta(doc).get("roll"))[i:i + 2], 16) for i in (1, 3, 5)]  # the run's colour
                rec.log("world/robot", rr.Points3D.from_fields(radii=0.08, colors=[rgb]), static=True)
        for plan in doc.get("plans") or []:  # each plan's predicted path until the next one
            xy = np.array([[np.nan if a is None else a, np.nan if b is None else b]
                           for a, b in zip(plan.get("x") or [], plan.get("y") or [])], dtype=float).reshape(-1, 2)
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            if len(xy) >= 2:
                rec.set_time("time", duration=float(plan["t"]))
                rec.log("world/horizon", rr.LineStrips3D([np.column_stack([xy, np.full(len(xy), 0.03)])],
                                                         colors=[[214, 42, 158]], radii=0.012))
        for col, entity, scale, name in SERIES:
            if col not in cols:
                continue
            v = cols[col] * scale
            ok = np.isfinite(v)
            if not ok.any():
                continue
            rec.log(entity, rr.SeriesLines(names=name), static=True)
            rec.send_columns(entity, indexes=[rr.TimeColumn("time", duration=t[ok])],
                             columns=rr.Scalars.columns(scalars=v[ok]))
        rec.flush()
        rec.disconnect()
        data = path.read_bytes()
    return data
