"""Run documents (the shape controller.runfile writes) rebuilt from the database."""

from __future__ import annotations

from functools import lru_cache
import json

from controller.track.geometry import track_from_dict


@lru_cache(maxsize=64)
def _track_length(data_json: str) -> float:
    return track_from_dict(json.loads(data_json)).length_m


def track_length(track: dict) -> float:
    return _track_length(json.dumps(track["data"], sort_keys=True))


def run_document(store, run: dict) -> dict:
    """meta/laps/summary/samples of a stored run, for compare() and the report builders."""
    track = store.get_track(run["track_id"])
    if track is None:
        raise LookupError(f"track {run['track_id']} of run {run['id']} not found")
    # Columns a plant does not have (wheel loads of the bicycle) come back as all-null.
    samples = {k: v for k, v in store.get_samples(run["id"]).items() if any(x is not None for x in v)}
    laps = [dict(lp) for lp in store.get_laps(run["id"])]
    # Lap boundaries as run files carry them: from each lap's own samples.
    t, lap_col = samples.get("t", []), samples.get("lap", [])
    for lp in laps:
        ts = [ti for ti, li in zip(t, lap_col) if li == lp["lap"]]
        if ts:
            lp.setdefault("t_start", ts[0])
            lp.setdefault("t_end", ts[0] + lp["time_s"])
    meta = {
        "run_id": run["id"],
        "label": f"run {run['id']}: roll {'ON' if run['roll'] else 'OFF'} ({run['plant']})",
        "track": track["name"],
        "track_length_m": track_length(track),
        "plant": run["plant"],
        "roll": run["roll"],
        "seed": run["seed"],
        "v_max": run.get("v_max"),
        # compare() re-segments the samples: the untimed laps at the start are not laps
        "out_laps": int((run.get("summary") or {}).get("out_laps")
                        or bool(((run.get("params") or {}).get("laps") or {}).get("out_lap"))),
        "params": run.get("params"),
        "code_version": run.get("code_version"),
        "status": run["status"],
        "created_at": run.get("created_at"),
        "raceline_lap_time_s": (run.get("summary") or {}).get("raceline_lap_time_s"),
    }
    return {"meta": meta, "laps": laps, "summary": run.get("summary") or {}, "samples": samples,
            "events": (run.get("summary") or {}).get("events", []),
            "track": dict(track["data"], name=track["name"])}  # report maps draw the track
