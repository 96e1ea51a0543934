"""One run's telemetry as Foxglove messages (foxglove-sdk 0.30 schemas): the topics, and pure
builders from samples to messages, shared by the MCAP report (server.reports.mcap) and the live
WebSocket server (server.services.foxglove_live), so a recording and a live run read the same.

Frames: `world` (the track's x, y; z up), `heading` (the robot's position and yaw psi on the
ground) and `base_link` (heading rolled by theta about the robot's x axis, origin on the ground):
the robot's body is drawn in base_link, so the 3D view shows it lean. Scalars are JSON messages
with a JSON schema per topic (Foxglove's Plot panel plots any numeric field: `/ltr.formula`);
angles in degrees, as people read them everywhere else in rollrace.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

TF_TOPIC = "/tf"
TRACK_TOPIC = "/scene/track"
ROBOT_TOPIC = "/scene/robot"
HORIZON_TOPIC = "/mpc/horizon"
LAPS_TOPIC = "/laps"
RUN_TOPIC = "/run"  # live only: which run the stream follows, and its status
FRAMES = ("world", "heading", "base_link")

DEG = 180.0 / math.pi
# Plottable scalars: topic -> (schema title, ((field, sample column, scale, description), ...)).
# ltr_formula / ltr_contact are derived (controller.ltr_kinds): both LTRs, by name.
SCALARS: dict[str, tuple[str, tuple[tuple[str, str, float, str], ...]]] = {
    "/vehicle": ("rollrace.Vehicle", (
        ("v", "v", 1.0, "speed [m/s]"),
        ("a_y", "a_y", 1.0, "lateral acceleration [m/s^2]"),
        ("roll_deg", "theta", DEG, "roll theta [deg]"),
        ("roll_rate_deg_s", "theta_dot", DEG, "roll rate [deg/s]"),
        ("theta_star_deg", "theta_star", DEG, "zero-LTR roll theta* [deg]"),
        ("yaw_rate_deg_s", "psi_dot", DEG, "yaw rate [deg/s]"),
        ("beta_deg", "beta", DEG, "side slip beta [deg]"),
        ("cte_m", "cte", 1.0, "cross-track error [m]"),
        ("progress_m", "progress_m", 1.0, "distance along the track [m]"),
    )),
    "/ltr": ("rollrace.LTR", (
        ("telemetry", "ltr", 1.0, "the telemetry's LTR (contact where wheel loads exist, else formula)"),
        ("formula", "ltr_formula", 1.0, "eq. ltr from measured a_y and roll, the run's h and w"),
        ("contact", "ltr_contact", 1.0, "(left - right) / total of the measured wheel loads"),
    )),
    "/command": ("rollrace.Command", (
        ("a_x", "a_x_cmd", 1.0, "commanded longitudinal acceleration [m/s^2]"),
        ("m_psi", "m_psi_cmd", 1.0, "commanded yaw moment [N m]"),
        ("m_theta", "m_theta_cmd", 1.0, "commanded roll moment [N m]"),
        ("lean_target_deg", "lean_target", DEG, "low level's lean target [deg]"),
    )),
    "/mpc": ("rollrace.MPC", (
        ("solve_ms", "solve_ms", 1.0, "MPC solve time of the plan driving [ms]"),
    )),
    "/wheel_loads": ("rollrace.WheelLoads", (
        ("fr", "load_fr", 1.0, "front right [N]"), ("fl", "load_fl", 1.0, "front left [N]"),
        ("rr", "load_rr", 1.0, "rear right [N]"), ("rl", "load_rl", 1.0, "rear left [N]"),
    )),
}
LAP_SCHEMA = {"type": "object", "title": "rollrace.Lap", "properties": {
    "lap": {"type": "integer"}, "time_s": {"type": "number", "description": "lap time [s]"},
    "t_start": {"type": "number"}, "t_end": {"type": "number"}}}
RUN_SCHEMA = {"type": "object", "title": "rollrace.Run", "properties": {
    "run_id": {"type": "integer"}, "label": {"type": "string"}, "status": {"type": "string"}}}


def json_schema(topic: str) -> dict[str, Any]:
    title, fields = SCALARS[topic]
    return {"type": "object", "title": title,
            "properties": {f: {"type": "number", "description": d} for f, _, _, d in fields}}


def scalar_topics(columns: Iterable[str]) -> list[str]:
    """The scalar topics that have at least one of their columns among `columns`."""
    have = set(columns)
    return [topic for topic, (_, fields) in SCALARS.items() if any(c in have for _, c, _, _ in fields)]


def scalar_messages(values: Mapping[str, float], topics: Sequence[str]) -> dict[str, dict[str, float]]:
    """topic -> JSON message of one sample; a missing or non-finite value is left out (JSON has no NaN)."""
    out = {}
    for topic in topics:
        msg = {}
        for field, col, scale, _ in SCALARS[topic][1]:
            v = values.get(col)
            if v is not None and math.isfinite(v):
                msg[field] = float(v) * scale
        out[topic] = msg
    return out


def derived(values: Mapping[str, Any], h: float, w: float, g: float) -> dict[str, float]:
    """The two LTRs of one sample (controller.ltr_kinds' definitions; contact only with all four loads)."""
    from controller.model import ltr_hw

    out = {}
    a_y, theta = values.get("a_y"), values.get("theta")
    if a_y is not None and theta is not None:
        out["ltr_formula"] = float(ltr_hw(float(a_y), float(theta), h, w, g))
    loads = [values.get(c) for c in ("load_fr", "load_fl", "load_rr", "load_rl")]
    if all(isinstance(x, (int, float)) and math.isfinite(x) for x in loads):
        fr, fl, rr, rl = loads
        total = fr + fl + rr + rl
        out["ltr_contact"] = ((fr + rr) - (fl + rl)) / total if total > 0 else 0.0
    return out


# --------------------------------------------------------------------------- geometry messages

def _fm():
    import foxglove.messages as fm

    return fm


def timestamp(ns: int):
    return _fm().Timestamp(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)


def transforms(x: float, y: float, psi: float, theta: float, ns: int):
    """world -> heading (position, yaw) and heading -> base_link (roll), at time ns."""
    fm = _fm()
    ts = timestamp(ns)
    theta = theta if math.isfinite(theta) else 0.0
    return fm.FrameTransforms(transforms=[
        fm.FrameTransform(timestamp=ts, parent_frame_id="world", child_frame_id="heading",
                          translation=fm.Vector3(x=x, y=y, z=0.0),
                          rotation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(psi / 2), w=math.cos(psi / 2))),
        fm.FrameTransform(timestamp=ts, parent_frame_id="heading", child_frame_id="base_link",
                          translation=fm.Vector3(x=0.0, y=0.0, z=0.0),
                          rotation=fm.Quaternion(x=math.sin(theta / 2), y=0.0, z=0.0, w=math.cos(theta / 2))),
    ])


def _rgb(hex_color: str, a: float = 1.0):
    return _fm().Color(r=int(hex_color[1:3], 16) / 255, g=int(hex_color[3:5], 16) / 255,
                       b=int(hex_color[5:7], 16) / 255, a=a)


def _viridis(u: np.ndarray):
    from matplotlib import colormaps

    fm = _fm()
    rgba = colormaps["viridis"](np.clip(np.nan_to_num(u), 0.0, 1.0))
    return [fm.Color(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=1.0) for c in rgba]


def _line(xs, ys, z: float, loop: bool, thickness: float, color=None, colors=None):
    fm = _fm()
    points = [fm.Point3(x=float(a), y=float(b), z=z) for a, b in zip(xs, ys)]
    kind = fm.LinePrimitiveLineType.LineLoop if loop else fm.LinePrimitiveLineType.LineStrip
    return fm.LinePrimitive(type=kind, points=points, thickness=thickness, scale_invariant=False,
                            color=color, colors=colors or None)


def track_scene(ns: int, track=None, raceline: Mapping[str, Any] | None = None,
                path: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
    """The static scene in `world`: the track's edges and centre line (a controller.track Track), the
    raceline coloured by speed ({"x", "y", "v"}), the driven path coloured by |LTR| ((x, y, |LTR|))."""
    fm = _fm()
    ts = timestamp(ns)
    entities = []
    if track is not None:
        left, right = track.boundaries()
        edge = _rgb("#5a5a5a")
        entities.append(fm.SceneEntity(timestamp=ts, frame_id="world", id="track", lines=[
            _line(left[:, 0], left[:, 1], 0.0, True, 0.03, edge),
            _line(right[:, 0], right[:, 1], 0.0, True, 0.03, edge),
            _line(track.x, track.y, 0.0, True, 0.01, _rgb("#aaaaaa")),
        ]))
    if raceline is not None and len(raceline["x"]) >= 2:
        x, y = np.asarray(raceline["x"], dtype=float), np.asarray(raceline["y"], dtype=float)
        v = np.asarray(raceline["v"], dtype=float) if raceline.get("v") is not None else np.zeros(len(x))
        span = float(v.max() - v.min())
        colors = _viridis((v - v.min()) / span if span > 0 else np.zeros(len(v)))
        entities.append(fm.SceneEntity(timestamp=ts, frame_id="world", id="raceline", lines=[
            _line(x, y, 0.005, True, 0.025, colors=colors)]))
    if path is not None and len(path[0]) >= 2:
        x, y, a = path
        ok = np.isfinite(x) & np.isfinite(y)
        top = float(np.nanmax(a[ok])) if ok.any() and np.nanmax(a[ok]) > 0 else 1.0
        entities.append(fm.SceneEntity(timestamp=ts, frame_id="world", id="driven path", lines=[
            _line(x[ok], y[ok], 0.01, False, 0.02, colors=_viridis(a[ok] / top))]))
    return fm.SceneUpdate(entities=entities)


def robot_scene(ns: int, color: str, h: float, w: float):
    """The robot in base_link (it follows the transforms): a body of the run's colour at its CG
    height h over a wheel track w, a dark nose at the front."""
    fm = _fm()
    body = fm.CubePrimitive(pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=h),
                                         orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                            size=fm.Vector3(x=0.70, y=w, z=0.16), color=_rgb(color, 0.9))
    nose = fm.CubePrimitive(pose=fm.Pose(position=fm.Vector3(x=0.36, y=0.0, z=h),
                                         orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                            size=fm.Vector3(x=0.06, y=w * 0.5, z=0.10), color=_rgb("#222222"))
    return fm.SceneUpdate(entities=[fm.SceneEntity(timestamp=timestamp(ns), frame_id="base_link", id="robot",
                                                   frame_locked=True, cubes=[body, nose])])


def horizon_scene(ns: int, xs: Sequence[float], ys: Sequence[float]):
    """The MPC's predicted path of one plan, in `world` (replaces the previous plan's)."""
    fm = _fm()
    ok = [(a, b) for a, b in zip(xs, ys) if a is not None and b is not None and math.isfinite(a) and math.isfinite(b)]
    lines = [_line([p[0] for p in ok], [p[1] for p in ok], 0.03, False, 0.03, _rgb("#d62a9e"))] if len(ok) >= 2 else []
    return fm.SceneUpdate(entities=[fm.SceneEntity(timestamp=timestamp(ns), frame_id="world", id="horizon",
                                                   lines=lines)])


def vehicle_geometry(meta: Mapping[str, Any]) -> tuple[float, float, float]:
    """(h, w, g) of the run's parameters (the paper's table where the run does not say)."""
    from controller.params.paper import VehicleParams

    d = VehicleParams()
    raw = ((meta.get("params") or {}).get("vehicle") or {}) if isinstance(meta.get("params"), Mapping) else {}
    pick = lambda k, dv: float(raw[k]) if isinstance(raw.get(k), (int, float)) and not isinstance(raw.get(k), bool) else dv  # noqa: E731
    return pick("h", d.h), pick("w", d.w), pick("g", d.g)
