"""Reading a run document ({"meta", "laps", "summary", "samples", "events"}) for the report builders.

Pure helpers, no I/O. A run document is what `controller.runfile.run_document` writes and what
the server builds from its database; nulls in `samples` (NaN on the way to JSON) become NaN here.
"""

from __future__ import annotations

import math
import re
import uuid
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from controller.laps import Lap


class ReportError(ValueError):
    """A run document that a report cannot be built from."""


def meta(doc: Mapping[str, Any]) -> dict[str, Any]:
    m = doc.get("meta") if isinstance(doc, Mapping) else None
    return dict(m) if isinstance(m, Mapping) else {}


def samples(doc: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The telemetry columns as float64 arrays (None -> NaN), all of one length."""
    if not isinstance(doc, Mapping):
        raise ReportError(f"a run document must be a mapping, got {type(doc).__name__}")
    raw = doc.get("samples")
    if not isinstance(raw, Mapping) or not raw:
        raise ReportError("run document has no 'samples' columns")
    out: dict[str, np.ndarray] = {}
    n = None
    for name, values in raw.items():
        x = np.array([np.nan if v is None else v for v in values], dtype=float) if isinstance(values, list) \
            else np.asarray(values, dtype=float)
        if x.ndim != 1:
            raise ReportError(f"samples column '{name}' must be 1-D")
        if n is not None and len(x) != n:
            raise ReportError(f"samples column '{name}' has {len(x)} values, expected {n}")
        n = len(x)
        out[str(name)] = x
    if "t" not in out:
        raise ReportError("run document samples have no 't' column")
    return out


def laps(doc: Mapping[str, Any], t: np.ndarray) -> list[Lap]:
    """The document's laps as controller.laps.Lap, sample ranges [i_start, i_end) from t."""
    out = []
    for row in doc.get("laps") or []:
        t0, t1 = float(row["t_start"]), float(row["t_end"])
        out.append(Lap(lap=int(row["lap"]), t_start=t0, t_end=t1, time_s=float(row.get("time_s", t1 - t0)),
                       i_start=int(np.searchsorted(t, t0, side="left")),
                       i_end=int(np.searchsorted(t, t1, side="left"))))
    return out


def lap_column(doc: Mapping[str, Any], cols: Mapping[str, np.ndarray]) -> np.ndarray:
    """Lap number of each sample: 'lap' from samples if given, else from [t_start, t_end); 0 outside laps."""
    if "lap" in cols:
        lap = cols["lap"]
        return np.where(np.isfinite(lap), lap, 0).astype(np.int64)
    t = cols["t"]
    out = np.zeros(len(t), dtype=np.int64)
    for lp in laps(doc, t):
        out[(t >= lp.t_start) & (t < lp.t_end)] = lp.lap
    return out


@dataclass(frozen=True)
class LapView:
    """The samples of one lap (the fastest, or the whole run when no lap was completed)."""

    lap: int | None  # None: no completed lap, the whole run
    time_s: float | None
    index: slice
    s: np.ndarray  # distance from the lap's start line [m]


def fastest_lap(doc: Mapping[str, Any], cols: Mapping[str, np.ndarray]) -> LapView:
    t = cols["t"]
    lps = [lp for lp in laps(doc, t) if lp.i_end > lp.i_start]
    progress = cols.get("progress_m")
    if not lps:
        idx = slice(0, len(t))
        s = progress - progress[0] if progress is not None and len(t) else np.zeros(len(t))
        return LapView(None, None, idx, s)
    best = min(lps, key=lambda lp: lp.time_s)
    idx = slice(best.i_start, best.i_end)
    if progress is not None:
        s = progress[idx] - float(np.interp(best.t_start, t, progress))
    else:  # no progress column: distance along the driven path
        x, y = cols["x"][idx], cols["y"][idx]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return LapView(best.lap, best.time_s, idx, s)


def run_id(doc: Mapping[str, Any]) -> str | None:
    m = meta(doc)
    for v in (doc.get("id"), doc.get("run_id"), m.get("run_id"), m.get("id")):
        if v is not None and str(v):
            return str(v)
    return None


def recording_id(doc: Mapping[str, Any]) -> str:
    """The run id if there is one, else a UUID derived from label, creation time and seed (stable)."""
    rid = run_id(doc)
    if rid:
        return f"run-{rid}"
    m = meta(doc)
    key = f"{m.get('label')}|{m.get('created_at')}|{m.get('seed')}|{m.get('plant')}|{m.get('roll')}"
    return str(uuid.uuid5(uuid.NAMESPACE_OID, "rollrace:" + key))


def label(doc: Mapping[str, Any]) -> str:
    m = meta(doc)
    if isinstance(m.get("label"), str) and m["label"]:
        return m["label"]
    roll = m.get("roll")
    parts = [("roll ON" if roll else "roll OFF") if isinstance(roll, bool) else "", str(m.get("plant") or "")]
    return ", ".join(p for p in parts if p) or "run"


def slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()
    return s or "run"


def _label_without_id(doc: Mapping[str, Any]) -> str:
    """The label's slug less a leading "run <id>" (the server's labels start with it)."""
    rid, text = run_id(doc), slug(label(doc))
    if rid:
        head = slug(f"run {rid}")
        if text == head:
            return ""
        text = text.removeprefix(head + "-")
    return text


def filename_stem(doc: Mapping[str, Any]) -> str:
    """run-1-roll-on-bicycle: the run id once, then what the run is (a run file: the label alone)."""
    rid, rest = run_id(doc), _label_without_id(doc)
    if not rid:
        return rest or "run"
    return slug(f"run-{rid}-{rest}") if rest else slug(f"run-{rid}")


def compare_stem(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any]) -> str:
    """compare-3-vs-4-roll-on-vs-roll-off-bicycle: ids once each, a tail both runs share once."""
    ia, ib = run_id(doc_a), run_id(doc_b)
    ta, tb = _label_without_id(doc_a).split("-"), _label_without_id(doc_b).split("-")
    common = 0  # the shared tail (the plant, usually) is written once, at the end
    while common < min(len(ta), len(tb)) - 1 and ta[-1 - common] == tb[-1 - common]:
        common += 1
    tail = ta[len(ta) - common:]
    ta, tb = ta[:len(ta) - common], tb[:len(tb) - common]
    ids = [f"{ia}-vs-{ib}"] if ia and ib else []
    parts = ["compare", *ids, *ta, "vs", *tb, *tail] if ta != tb else ["compare", *ids, *ta, *tail]
    return slug("-".join(p for p in parts if p))


def human_time(value: Any) -> str | None:
    """A timestamp as people read it: '2026-12-22 05:31 UTC' (ISO strings, datetimes, epoch
    seconds; naive ones are taken as UTC). Anything else comes back as its text; None stays None."""
    import datetime as _dt

    if value is None or value == "":
        return None
    t = None
    if isinstance(value, _dt.datetime):
        t = value
    elif isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        t = _dt.datetime.fromtimestamp(float(value), _dt.timezone.utc)
    elif isinstance(value, str):
        try:
            t = _dt.datetime.fromisoformat(value.strip().replace("Z", "+00:00"))
        except ValueError:
            return value
    if t is None:
        return str(value)
    t = t.replace(tzinfo=_dt.timezone.utc) if t.tzinfo is None else t.astimezone(_dt.timezone.utc)
    return t.strftime("%Y-%m-%d %H:%M UTC")


def fnum(x: Any, digits: int = 3) -> str:
    """A number as the reports print it: fixed decimals, '-' for missing or non-finite."""
    if x is None or isinstance(x, bool):
        return "-"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:.{digits}f}" if math.isfinite(v) else "-"


def fpct(x: Any) -> str:
    if x is None:
        return "-"
    v = float(x)
    return f"{v:+.1f}%" if math.isfinite(v) else "-"


def roll_name(roll: Any) -> str:
    if isinstance(roll, bool):
        return "ON" if roll else "OFF"
    return "-" if roll is None else str(roll)


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """{'mpc': {'n': 35}} -> {'mpc.n': 35}."""
    if not isinstance(d, Mapping):
        return {prefix: d} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


# The parameters a reader wants first (dotted paths into meta.params).
PARAM_SUMMARY: tuple[tuple[str, str], ...] = (
    ("mpc.bounds.v_max", "v_max [m/s]"),
    ("mpc.n", "MPC horizon N"),
    ("mpc.dt", "MPC dt [s]"),
    ("mpc.bounds.m_theta_max", "M_theta max [N m]"),
    ("mpc.soft.theta_max", "theta max [deg]"),
    ("rates.mpc_hz", "MPC rate [Hz]"),
    ("rates.policy_hz", "low level rate [Hz]"),
    ("plant.dt", "plant dt [s]"),
    ("plant.latency_s", "latency [s]"),
    ("plant.noise_std", "plant noise std"),
    ("plant.mocap_noise_std", "mocap noise std"),
    ("delivery.a_x", "delivery a_x"),
    ("delivery.m_psi", "delivery M_psi"),
    ("delivery.m_theta", "delivery M_theta"),
    ("vehicle.m", "mass [kg]"),
    ("vehicle.h", "CoM height [m]"),
    ("vehicle.w", "track width [m]"),
)


def param_summary(m: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """(name, value) of PARAM_SUMMARY found in meta.params; angles labelled [deg] converted from
    the recorded radians (people read degrees; the data keeps radians)."""
    flat = flatten(m.get("params") or {})
    out = []
    for key, name in PARAM_SUMMARY:
        if key in flat:
            v = flat[key]
            if name.endswith("[deg]") and isinstance(v, (int, float)) and not isinstance(v, bool):
                v = round(math.degrees(v), 3)
            out.append((name, v))
    return out


def track_geometry(doc: Mapping[str, Any], track: Any = None):
    """A controller.track.Track for the map: the `track` argument (Track or track dict), else
    doc['track'] (a track dict as Track.to_dict() writes), else None (the map shows the path only)."""
    from controller.track.geometry import Track, track_from_dict

    src = track if track is not None else doc.get("track")
    if src is None:
        return None
    if isinstance(src, Track):
        return src
    if isinstance(src, Mapping):
        try:
            return track_from_dict(dict(src))
        except ValueError:
            return None
    return None
