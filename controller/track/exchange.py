"""A track's import and export as text, for the track designer: TUMFTM CSV in (as a
control-point track), our JSON in, and our JSON or TUMFTM CSV out of either kind of track; and
the outline the designer draws. Pure functions: text in, descriptions out, and back.

TUMFTM's race-track database (github.com/TUMFTM/racetrack-database) has one row per centre-line
point: `# x_m,y_m,w_tr_right_m,w_tr_left_m`. The designer edits one width per track, so an
imported file's width is the mean of w_tr_right_m + w_tr_left_m over its rows, and the note
returned with it says so (and how far the rows were from it). Our JSON keeps per-point widths;
`rollrace` commands that load a .csv file keep them too (controller.track.files).
"""

from __future__ import annotations

import io
import json
import math
import re

import numpy as np

from controller.track.files import CSV_HEADER, TrackError, check_track_dict, parse_track_csv
from controller.track.geometry import Track, track_from_dict

CSV_EXPORT_SPACING_M = 0.25  # a segments track is sampled this far apart along its centre line
OUTLINE_MAX_POINTS = 1500  # what a page draws of a centre line or a boundary
_ASYMMETRIC_M = 0.01  # rows whose two sides differ by more are not centred on their line
_JSON_ORDER = ("name", "description", "width_m", "segments", "points", "w_left_m", "w_right_m")


def import_csv(text: str, where: str = "CSV") -> tuple[dict, str]:
    """(control-point track description, a note for the user) of TUMFTM CSV text."""
    raw = parse_track_csv(text, where)
    points = raw["points"]
    total = np.asarray(raw["w_left_m"]) + np.asarray(raw["w_right_m"])
    skew = np.abs(np.asarray(raw["w_left_m"]) - np.asarray(raw["w_right_m"]))
    # A closed line is often written with its first point repeated; the designer shows each once.
    if len(points) > 1 and np.allclose(points[0], points[-1], rtol=0, atol=1e-9):
        points, total, skew = points[:-1], total[:-1], skew[:-1]
    if not (total.size and np.all(total > 0)):
        raise TrackError(f"{where}: the widths (w_tr_right_m + w_tr_left_m) must be positive on every row")
    width = round(float(total.mean()), 4)
    note = (f"{len(points)} centre-line points; width {width:.3f} m, the mean of w_tr_right_m + w_tr_left_m "
            f"over the rows (they ranged {total.min():.3f} to {total.max():.3f} m): the designer edits one width")
    if float(skew.max()) > _ASYMMETRIC_M:
        note += "; the rows' unequal sides are now centred on the line"
    return {"points": points, "width_m": width}, note


def import_json(text: str, where: str = "JSON") -> tuple[str | None, dict]:
    """(name or None, description) of a track file in our JSON (segments or points), checked."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TrackError(f"{where} is not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    data = check_track_dict(obj)
    return data.pop("name", None), data


def export_json(name: str, data: dict) -> str:
    """Our track JSON (as tracks/*.json): the keys in a fixed order, one pair to a line."""
    d = check_track_dict({**data, "name": name})
    lines = []
    for key in (k for k in _JSON_ORDER if k in d):
        value = d[key]
        if key in ("segments", "points"):
            pairs = ",\n".join(f"    [{json.dumps(a)}, {json.dumps(b)}]" for a, b in value)
            lines.append(f'  "{key}": [\n{pairs}\n  ]')
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def export_csv(data: dict, spacing_m: float = CSV_EXPORT_SPACING_M) -> str:
    """TUMFTM CSV of a track: a control-point track's own points and widths; a segments track's
    centre line sampled every `spacing_m` (its arcs are not a CSV's to keep)."""
    d = check_track_dict(data)
    if "points" in d:
        p = np.asarray(d["points"], dtype=float)
        if "w_left_m" in d:
            wl, wr = np.asarray(d["w_left_m"]), np.asarray(d["w_right_m"])
        else:
            wl = wr = np.full(len(p), d["width_m"] / 2)
        x, y = p[:, 0], p[:, 1]
    else:
        track = track_from_dict(d)
        n = max(8, int(math.ceil(track.length_m / spacing_m)))
        x, y, _, _ = track.interp(np.arange(n) * (track.length_m / n))
        wl = wr = np.full(n, d["width_m"] / 2)
    out = io.StringIO()
    np.savetxt(out, np.column_stack([x, y, wr, wl]), fmt="%.6f", delimiter=",", header=CSV_HEADER[2:],
               comments="# ")
    return out.getvalue()


def outline(track: Track, max_points: int = OUTLINE_MAX_POINTS) -> dict:
    """The centre line and both boundaries, at most `max_points` each, in mm: what a page draws."""
    step = max(1, int(math.ceil(len(track.s) / max_points)))
    left, right = track.boundaries()

    def pairs(a: np.ndarray) -> list[list[float]]:
        return np.round(a[::step], 4).tolist()

    return {"center": pairs(np.column_stack([track.x, track.y])), "left": pairs(left), "right": pairs(right)}


def problem_spots(track: Track, message: str) -> list[list[float]]:
    """Where on the track a validity message's `s = ... m` places are, as [x, y] pairs."""
    spots = []
    for text in re.findall(r"s = (-?[0-9.]+) m", message):
        x, y, _, _ = track.interp(float(text))
        spots.append([round(float(x), 4), round(float(y), 4)])
    return spots
