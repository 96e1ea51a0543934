"""Track files: the JSON schema (segments or points), TUMFTM CSV, and the error they share.

Everything here reads or writes plain dicts and arrays; building the `Track` geometry is
`controller.track`'s job, so this module never imports it (one direction, no cycle).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

MAX_INPUT_POINTS = 100_000  # segments or control points; beyond this a file is a mistake
# Every length in a track (coordinates, segment lengths and radii, widths) is within +-1000 km:
# beyond it a value is a mistake, and near the float limit (1e307) the geometry overflows.
MAX_ABS_M = 1e6
CSV_HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m"
_CSV_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
_KEYS = ("name", "description", "width_m", "segments", "points", "w_left_m", "w_right_m")


class TrackError(ValueError):
    """A track that cannot be built or is not raceable; the message is one human sentence."""


def _is_number(v: Any) -> bool:
    # bool is an int in Python, but `true` as a width is a typo, not a number.
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _pairs(value: Any, key: str, what: str) -> list[list[float]]:
    if not isinstance(value, list):
        raise TrackError(f"track: '{key}' must be a list of [{what}] pairs")
    if len(value) > MAX_INPUT_POINTS:
        raise TrackError(f"track: '{key}' has {len(value)} entries, more than the {MAX_INPUT_POINTS} allowed")
    for i, p in enumerate(value):
        if not (isinstance(p, list) and len(p) == 2 and all(_is_number(v) for v in p)):
            raise TrackError(f"track: '{key}' entry {i} must be a pair of numbers [{what}], got {p!r}")
        if not all(math.isfinite(v) for v in p):
            raise TrackError(f"track: '{key}' entry {i} is not finite: {p!r}")
        if not all(abs(v) <= MAX_ABS_M for v in p):
            raise TrackError(f"track: '{key}' entry {i} is out of range: {p!r} (at most {MAX_ABS_M:g} m)")
    return [[float(a), float(b)] for a, b in value]


def _widths(value: Any, key: str, n: int) -> list[float]:
    if not (isinstance(value, list) and all(_is_number(v) for v in value)):
        raise TrackError(f"track: '{key}' must be a list of numbers (one per point)")
    if len(value) != n:
        raise TrackError(f"track: '{key}' has {len(value)} entries but there are {n} points")
    for i, v in enumerate(value):
        if not (math.isfinite(v) and v > 0):
            raise TrackError(f"track: '{key}' entry {i} must be a positive number, got {v!r}")
        if v > MAX_ABS_M:
            raise TrackError(f"track: '{key}' entry {i} is out of range: {v!r} (at most {MAX_ABS_M:g} m)")
    return [float(v) for v in value]


def check_track_dict(data: Any) -> dict:
    """Type-check a track description; return it normalized (floats, known keys only)."""
    if not isinstance(data, dict):
        raise TrackError("track: the description must be a JSON object")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise TrackError(f"track: unknown key '{unknown[0]}' (allowed: {', '.join(_KEYS)})")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise TrackError(f"track: '{key}' must be a string")
    has_seg, has_pts = "segments" in data, "points" in data
    if has_seg == has_pts:
        raise TrackError("track: give exactly one of 'segments' or 'points'")
    out: dict = {k: data[k] for k in ("name", "description") if k in data}
    per_point = [k for k in ("w_left_m", "w_right_m") if k in data]
    if has_seg and per_point:
        raise TrackError(f"track: '{per_point[0]}' is only allowed with 'points'")
    if len(per_point) == 1:
        raise TrackError("track: 'w_left_m' and 'w_right_m' must be given together")
    if per_point and "width_m" in data:
        raise TrackError("track: give either 'width_m' or 'w_left_m'/'w_right_m', not both")
    if not per_point:
        w = data.get("width_m")
        if not (_is_number(w) and math.isfinite(w) and w > 0):
            raise TrackError("track: 'width_m' must be a positive number")
        if w > MAX_ABS_M:
            raise TrackError(f"track: 'width_m' is out of range: {w!r} (at most {MAX_ABS_M:g} m)")
        out["width_m"] = float(w)
    if has_seg:
        out["segments"] = _pairs(data["segments"], "segments", "length_m, radius_m")
    else:
        out["points"] = _pairs(data["points"], "points", "x_m, y_m")
        for key in per_point:
            out[key] = _widths(data[key], key, len(out["points"]))
    return out


def read_track_json(path: str | Path) -> dict:
    """The raw JSON object of a track file (not yet checked)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise TrackError(f"track file not found: {path}") from None
    except IsADirectoryError:
        raise TrackError(f"track path is a directory: {path}") from None
    except json.JSONDecodeError as exc:
        raise TrackError(
            f"track file {path} is not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"cannot read track file {path}: {exc}") from None


def read_track_csv(path: str | Path) -> dict:
    """A TUMFTM centerline CSV as a points description with per-point widths."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrackError(f"track file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"cannot read track file {path}: {exc}") from None
    return parse_track_csv(text, str(path))


def parse_track_csv(content: str, where: str = "CSV") -> dict:
    """TUMFTM centerline CSV `content` as a points description with per-point widths; `where` names
    the source in the messages (a path, or an uploaded file's name)."""
    order = list(range(4))
    rows: list[list[float]] = []
    for lineno, line in enumerate(content.splitlines(), 1):
        text = line.strip()
        if not text:
            continue
        cells = [c.strip() for c in text.lstrip("#").split(",")]
        if not rows and (text.startswith("#") or any(c[:1].isalpha() for c in cells)):
            # Header: accept the columns in any order, as long as all four are named.
            if sorted(cells) != sorted(_CSV_COLUMNS):
                raise TrackError(f"{where}: header must name the columns {', '.join(_CSV_COLUMNS)}, got {text!r}")
            order = [cells.index(c) for c in _CSV_COLUMNS]
            continue
        if text.startswith("#"):
            continue
        if len(cells) != 4:
            raise TrackError(f"{where} line {lineno}: expected 4 comma-separated numbers, got {len(cells)}")
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise TrackError(f"{where} line {lineno}: not a number in {text!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise TrackError(f"{where} line {lineno}: value is not finite in {text!r}")
        if not all(abs(v) <= MAX_ABS_M for v in values):
            raise TrackError(f"{where} line {lineno}: value out of range (at most {MAX_ABS_M:g} m) in {text!r}")
        rows.append([values[i] for i in order])
        if len(rows) > MAX_INPUT_POINTS:
            raise TrackError(f"{where}: more than the {MAX_INPUT_POINTS} points allowed")
    if not rows:
        raise TrackError(f"{where}: no centerline points")
    a = np.asarray(rows)
    return {
        "points": a[:, :2].tolist(),
        "w_left_m": a[:, 3].tolist(),
        "w_right_m": a[:, 2].tolist(),
    }


def write_track_csv(path: str | Path, x, y, w_right, w_left) -> None:
    """Write a centerline in the TUMFTM column order (right width before left)."""
    a = np.column_stack([x, y, w_right, w_left])
    np.savetxt(path, a, fmt="%.6f", delimiter=",", header=CSV_HEADER[2:], comments="# ")
