"""The raceline cache: one optimized raceline per (track, raceline parameters, solver code)."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np

import controller.model
from controller.params import Params
from controller.raceline import solve, warm_start
from controller.raceline.files import FORMAT, VERSION, load_raceline_json, save_raceline_json
from controller.raceline.line import RacelineError


def _solver_code_hash() -> str:
    """Hash of the optimizer's, its initial guess's and the model's source: editing any invalidates
    the cache."""
    h = hashlib.sha256()
    for mod in (solve, warm_start, controller.model):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:16]


def cache_key(track, params: Params) -> str:
    """Hash of the track (name, source and sampled geometry) and the raceline's parameters."""
    h = hashlib.sha256()
    meta = {"format": FORMAT, "version": VERSION, "track": str(track.name), "source": track.source,
            "params": solve.relevant_params(params), "code": _solver_code_hash()}
    h.update(json.dumps(meta, sort_keys=True, default=str).encode())
    for name in ("s", "x", "y", "kappa", "w_left", "w_right"):
        h.update(np.round(np.asarray(getattr(track, name), dtype=float), 9).tobytes())
    return h.hexdigest()


def cache_path(track, params: Params, cache_dir: str | Path = "data/racelines") -> Path:
    slug = re.sub(r"[^A-Za-z0-9]+", "-", str(track.name)).strip("-").lower() or "track"
    return Path(cache_dir) / f"{slug[:40]}-{cache_key(track, params)[:16]}.json"


def cached_raceline(track, params: Params = Params(), cache_dir: str | Path = "data/racelines",
                    progress=None):
    """The cached raceline of (track, params) if there is one, else optimize and save it.

    A cache file that cannot be read back is recomputed and overwritten."""
    path = cache_path(track, params, cache_dir)
    if path.is_file():
        try:
            return load_raceline_json(path)
        except RacelineError:
            pass
    rl = solve.optimize_raceline(track, params, progress=progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_raceline_json(rl, path)
    return rl
