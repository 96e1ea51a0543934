"""A self-contained 3D replay of the fastest lap: a viser scene recorded frame by frame with its
StateSerializer and written as one HTML document (viser's client bundle inline, the recording as
base64 in it), for reports that must open from disk.

`fastest_lap_replay_html(doc, track)` draws, on a throw-away `viser.ViserServer` bound to
127.0.0.1 on a free port (no browser connects; it is stopped before returning):
- the track: centerline, both boundaries, the start line, a ground grid;
- each run's fastest lap (the whole run when none completed) as line segments colored by |LTR|
  on the report's viridis scale (0 .. the largest |LTR| of the runs shown, like the track map);
- the Go2-W (server.reports.robot_view.RobotView: the MJCF's primitives, legs leaned by MuJoCo kinematics
  for the roll theta, wheels spun by v / r) per run, with a marker in the run's color on the trunk.
Then it records up to MAX_FRAMES poses at `fps` (fewer on long laps: the frame interval grows),
`insert_sleep(dt)` between frames, sending only poses (geometry goes once, in the first snapshot).
The result plays in viser's own player (timeline, play/pause) and needs no server.

`replay3d_html(runs)` does the same for report RunViews (the compare report passes two: both
robots race in one scene). Both return None when viser (or MuJoCo for the robot) is unavailable;
the reports then keep only the 2D replay.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import re
import threading
from typing import Any, Mapping, Sequence

import numpy as np

from server.reports.figures import RunView, roll_color, run_view
from server.reports.draw import CENTER_RGB, START_RGB, TRACK_RGB, dashed, polyline_segments
from server.reports.lighting import light_scene

log = logging.getLogger("rollrace.reports")

MAX_FRAMES = 400
# redirect_stdout swaps the process-wide sys.stdout: two report threads interleaving their
# enter/exit could leave it pointing at a buffer, so the swaps take turns.
_STDOUT_LOCK = threading.Lock()
# viridis at 0, .25, .5, .75, 1 (the track map's and the 2D replay's |LTR| colormap)
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)


def viser_available() -> bool:
    try:
        import viser  # noqa: F401
    except Exception:  # noqa: BLE001 - missing or broken install: no 3D replay
        return False
    return True


def fastest_lap_replay_html(doc: Mapping[str, Any], track: Any = None, fps: float = 20.0) -> str | None:
    """The 3D replay of one run's fastest lap as a complete HTML document, or None without viser.

    track: a controller.track.Track or track dict (default doc['track']); without one only the
    driven path is drawn."""
    from server.reports import _doc

    color = roll_color(_doc.meta(doc).get("roll"))
    return replay3d_html([run_view(doc, "", color, track)], fps=fps)


# ----------------------------------------------------------------------------- pure helpers


def viridis(u: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 viridis (5 stops, linear between) of u in [0, 1]."""
    u = np.clip(np.nan_to_num(np.asarray(u, float), nan=0.0), 0.0, 1.0)
    pos = np.linspace(0.0, 1.0, len(_VIRIDIS))
    return np.round(np.column_stack([np.interp(u, pos, _VIRIDIS[:, k]) for k in range(3)])).astype(np.uint8)


def _decimate(n: int, keep: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, keep)).round().astype(int)) if n else np.arange(0)


def _finite_interp(tq: np.ndarray, t: np.ndarray, v: np.ndarray | None, default: float = 0.0) -> np.ndarray:
    if v is None:
        return np.full(len(tq), default)
    ok = np.isfinite(t) & np.isfinite(v)
    if not np.any(ok):
        return np.full(len(tq), default)
    return np.interp(tq, t[ok], v[ok])


def frame_times(durations: Sequence[float], fps: float, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Frame times [s] from 0 to the longest duration: 1 / fps apart (and the end itself), or
    `max_frames` evenly spread when that would be more frames."""
    T = max([float(d) for d in durations if np.isfinite(d)] + [0.0])
    t = np.arange(math.floor(T * fps + 1e-9) + 1) / fps
    if T - t[-1] > 1e-9 or len(t) < 2:
        t = np.append(t, T if T > t[-1] else t[-1] + 1.0 / fps)
    return t if len(t) <= max_frames else np.linspace(0.0, T, max_frames)


def run_track(r: RunView) -> dict[str, np.ndarray | None]:
    """The columns of the run's fastest lap that the replay needs: t from 0, x, y, psi (unwrapped,
    NaN kept), theta, v, ltr (None where the plant does not report one)."""
    t = r.lap_col("t")
    psi = r.lap_col("psi")
    if psi is not None:
        psi = psi.copy()
        ok = np.isfinite(psi)
        psi[ok] = np.unwrap(psi[ok])
    return {"t": t - t[0], "x": r.lap_col("x"), "y": r.lap_col("y"), "psi": psi, "theta": r.lap_col("theta"),
            "v": r.lap_col("v"), "ltr": r.lap_col("ltr")}


# ----------------------------------------------------------------------------- the scene


def _camera(track, runs: Sequence[dict]) -> tuple[np.ndarray, np.ndarray, float]:
    """(position, look-at, extent) framing the whole track (or the paths) from the south, above."""
    if track is not None:
        left, right = track.boundaries()
        pts = np.vstack([left, right])
    else:
        pts = np.vstack([np.column_stack([d["x"], d["y"]]) for d in runs])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    ext = max(float(np.max(hi - lo)), 1.0)
    look = np.array([c[0], c[1] - 0.05 * ext, 0.0])
    return look + np.array([0.0, -0.55 * ext, 0.6 * ext]), look, ext


def _strip_favicon(page: str) -> str:
    """viser's page carries its logo as an inline SVG favicon (a data: URL naming the SVG
    namespace); an embedded frame never shows it, so it goes (the report stays free of URLs)."""
    return re.sub(r'<link\s+rel="icon"\s+href="data:[^"]*"\s*/?>', "", page, count=1)


def replay3d_html(runs: Sequence[RunView], fps: float = 20.0, max_frames: int = MAX_FRAMES,
                  dark_mode: bool = False) -> str | None:
    """The 3D replay of each run's fastest lap, racing in one scene, as a complete HTML document."""
    try:
        import viser

        from server.reports.robot_view import RobotView
    except Exception as exc:  # noqa: BLE001 - no viser / MuJoCo: the report keeps its 2D replay
        log.info("3D replay skipped: %s", exc)
        return None
    runs = [r for r in runs if r.lap_col("x") is not None and r.lap_col("y") is not None and len(r.lap_col("x")) > 1]
    if not runs:
        return None
    data = [run_track(r) for r in runs]
    track = next((r.track for r in runs if r.track is not None), None)
    quiet = io.StringIO()
    # viser prints a banner to stdout on start (verbose=False does not stop it); port 0: any free port
    with _STDOUT_LOCK, contextlib.redirect_stdout(quiet):
        server = viser.ViserServer(host="127.0.0.1", port=0, label="rollrace replay", verbose=False)
    try:
        return _record(server, RobotView, runs, data, track, fps, max_frames, dark_mode)
    finally:
        with _STDOUT_LOCK, contextlib.redirect_stdout(quiet):
            server.stop()


def _record(server, RobotView, runs: Sequence[RunView], data: list[dict], track, fps: float, max_frames: int,
            dark_mode: bool) -> str:
    from matplotlib.colors import to_rgb

    scene = server.scene
    scene.set_up_direction("+z")
    light_scene(scene)  # the player's canvas shows at once (server.reports.lighting)
    pos, look, ext = _camera(track, data)
    server.initial_camera.position = tuple(float(v) for v in pos)
    server.initial_camera.look_at = tuple(float(v) for v in look)
    server.initial_camera.far = float(max(100.0, 10 * ext))
    scene.add_grid("/ground", width=math.ceil(ext + 4), height=math.ceil(ext + 4), plane="xy", cell_size=0.5,
                   section_size=1.0, cell_color=(215, 215, 220), section_color=(175, 175, 185),
                   position=(float(look[0]), float(look[1]), -0.002))
    if track is not None:
        left, right = track.boundaries()
        idx = _decimate(len(track.x), 600)
        # the live view's track colors (server.reports.draw): solid dark edges, a dashed centre line
        scene.add_line_segments("/track/center", dashed(polyline_segments(track.x[idx], track.y[idx], 0.003, True)),
                                CENTER_RGB, thickness=0.02)
        for name, b in (("left", left), ("right", right)):
            scene.add_line_segments(f"/track/{name}", polyline_segments(b[idx, 0], b[idx, 1], 0.004, True), TRACK_RGB,
                                    thickness=0.04)
        start = np.array([[[left[0, 0], left[0, 1], 0.005], [right[0, 0], right[0, 1], 0.005]]], np.float32)
        scene.add_line_segments("/track/start", start, START_RGB, thickness=0.04)
    ltr_max = max(float(np.nanmax(np.abs(d["ltr"]))) if d["ltr"] is not None and np.any(np.isfinite(d["ltr"]))
                  else 0.0 for d in data) or 1.0
    robots = []
    for k, (r, d) in enumerate(zip(runs, data)):
        tag = (r.tag or "run").lower()
        ok = np.isfinite(d["x"]) & np.isfinite(d["y"])
        keep = np.flatnonzero(ok)[_decimate(int(ok.sum()), 1000)]  # <= 1000 segments per path
        x, y = d["x"][keep], d["y"][keep]
        ltr = np.abs(d["ltr"][keep]) if d["ltr"] is not None else np.zeros(len(keep))
        rgb = viridis(ltr / ltr_max)
        if len(keep) > 1:
            scene.add_line_segments(f"/path/{tag}", polyline_segments(x, y, 0.006 + 0.002 * k, False),
                                    np.stack([rgb[:-1], rgb[1:]], axis=1), thickness=0.06)
        robot = RobotView(scene, f"/robot_{tag}")
        c = tuple(int(round(255 * v)) for v in to_rgb(r.color))
        # the run's color on the trunk (a flat plate on its top), so two robots can be told apart
        scene.add_box(f"{robot.trunk_name}/tag", color=c, dimensions=(0.24, 0.08, 0.02), position=(0.0, 0.0, 0.066))
        robots.append(robot)

    tq = frame_times([float(d["t"][-1]) for d in data], fps, max_frames)
    poses = []
    for d, robot in zip(data, robots):
        t = d["t"]
        tc = np.minimum(tq, t[-1])  # a run that finished first waits at its finish line
        v = _finite_interp(tc, t, d["v"])
        wheel = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tc))]) / robot.geom.wheel_radius
        poses.append(np.column_stack([_finite_interp(tc, t, d["x"]), _finite_interp(tc, t, d["y"]),
                                      _finite_interp(tc, t, d["psi"]), _finite_interp(tc, t, d["theta"]), wheel]))
    for robot, p in zip(robots, poses):  # frame 0 goes into the snapshot
        robot.pose(*p[0])
    serializer = server.get_scene_serializer()
    for i in range(1, len(tq)):
        serializer.insert_sleep(float(tq[i] - tq[i - 1]))
        with server.atomic():
            for robot, p in zip(robots, poses):
                robot.pose(*p[i])
    serializer.insert_sleep(1.0)  # hold the finish for a second before the player loops
    return _strip_favicon(serializer.as_html(dark_mode=dark_mode))


__all__ = ["MAX_FRAMES", "fastest_lap_replay_html", "frame_times", "replay3d_html", "viser_available", "viridis"]
