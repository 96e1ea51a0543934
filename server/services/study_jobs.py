"""Studies from the API: a posted spec checked and written where a study driver reads it, then
handed to the launcher the composition root injected; a study's progress and result rows.

The server knows no study driver (that is `rollrace.study`, above it): `rollrace.app` gives the
app a `StudyLauncher`, which opens the study and starts its driver in the background. Without
one, or when it cannot run (no Ray), starting a study is Unavailable (503); reads need none.

A posted spec is the TOML of `rollrace study` (or the same table as JSON) with one difference:
`track` names a stored track (its id or name) or a file under the repository's `tracks/`, since
a client's paths mean nothing here. The spec is written to `<data_dir>/studies/specs/` with the
track as an absolute path, so the driver reads exactly what was checked.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any, Protocol

import tomli_w

from controller.study import METRICS, StudyError, expand, parse_spec, result_rows
from server.db.store import Store
from server.db.studies import StudyStore
from server.db.study_reads import get_study_counts, page_studies
from server.errors import InvalidInput, NotFound, Unavailable

TRACKS_DIR = Path(__file__).resolve().parents[2] / "tracks"
NO_LAUNCHER = ("this server cannot start studies: it was built without a study launcher "
               "(ROLLRACE_STUDY_EXECUTOR=off?); run `rollrace study SPEC.toml` instead")


class StudyLauncher(Protocol):
    def unavailable(self) -> str | None:
        """Why no study can start now (e.g. Ray is not installed), or None."""

    def launch(self, spec_path: Path) -> dict[str, Any]:
        """Open the study of this spec file and start its driver in the background; the study
        (server.db.studies.study_dict). Raises ServiceError (InvalidInput, Conflict, Unavailable)."""

    def driver(self, study_id: int) -> dict[str, Any] | None:
        """What the launcher knows of the study's driver (alive, exit code, error), or None."""

    def estop(self, reason: str = "e-stop") -> list[int]:
        """Stop every study driving now, its study marked stopped with `reason`; signals only,
        returns at once with the ids of the studies signalled."""

    def close(self, timeout_s: float = 15.0) -> None:
        """Interrupt the drivers still running (their studies stay resumable); a driver still
        alive after `timeout_s` is killed."""


TOO_DEEP = "the study spec is nested too deep (a spec is a table of lists and tables a few levels deep)"


def spec_table(body: bytes, content_type: str) -> dict[str, Any]:
    """The posted spec as a table: a JSON object (application/json), else TOML text."""
    if "json" in content_type.lower():
        try:
            data = json.loads(body or b"null")
        except (ValueError, UnicodeDecodeError) as exc:
            raise InvalidInput(f"the study spec is not valid JSON: {exc}") from None
        except RecursionError:
            raise InvalidInput(TOO_DEEP) from None
        if not isinstance(data, dict):
            raise InvalidInput("the study spec must be a JSON object (the TOML spec's table)")
        return data
    try:
        return tomllib.loads(body.decode("utf-8"))
    except UnicodeDecodeError:
        raise InvalidInput("the study spec is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInput(f"the study spec is not valid TOML: {exc}") from None
    except RecursionError:
        raise InvalidInput(TOO_DEEP) from None


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower()[:60] or "study"


class StudyService:
    def __init__(self, store: Store, data_dir: str | Path, launcher: StudyLauncher | None = None):
        self.store = store
        self.dir = Path(data_dir) / "studies"
        self.launcher = launcher

    # --- start ------------------------------------------------------------------------------
    def _track_file(self, ref: Any) -> str:
        """The spec's `track` as a file path: a stored track (id or name) written out, or a
        file under tracks/ (nothing outside it: the spec comes from a client)."""
        row = None
        if isinstance(ref, int) and not isinstance(ref, bool):
            row = self.store.get_track(ref) if 0 < ref < 2**63 else None
            if row is None:
                raise InvalidInput(f"track {ref}: no such stored track (GET /api/tracks lists them)")
        elif isinstance(ref, str) and ref.strip():
            row = self.store.get_track_by_name(ref.strip())
        else:
            raise InvalidInput("'track' must be a stored track's id or name, or a file under tracks/")
        if row is not None:
            path = self.dir / "tracks" / f"track-{row['id']}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({"name": row["name"], **row["data"]}))
            return str(path.resolve())
        path = (TRACKS_DIR / ref.strip()).resolve()
        if not path.is_relative_to(TRACKS_DIR) or not path.is_file():
            raise InvalidInput(f"track '{ref}' is neither a stored track (GET /api/tracks) nor a file under tracks/")
        return str(path)

    def start(self, body: bytes, content_type: str) -> dict[str, Any]:
        """Check the spec in full, write it, launch it; the study with its progress."""
        if self.launcher is None:
            raise Unavailable(NO_LAUNCHER)
        reason = self.launcher.unavailable()
        if reason:
            raise Unavailable(reason)
        data = spec_table(body, content_type)
        if "track" not in data:
            raise InvalidInput("'track' must be a stored track's id or name, or a file under tracks/")
        data = {**data, "track": self._track_file(data["track"])}
        try:
            spec = parse_spec(data, TRACKS_DIR)
            n = len(expand(spec))
            text = tomli_w.dumps(data)
        except StudyError as exc:
            raise InvalidInput(str(exc)) from None
        except (TypeError, ValueError) as exc:  # a JSON null or a mixed-type array: not TOML
            raise InvalidInput(f"the study spec has a value TOML cannot hold: {exc}") from None
        except RecursionError:
            raise InvalidInput(TOO_DEEP) from None
        digest = hashlib.sha1(text.encode()).hexdigest()[:12]
        path = self.dir / "specs" / f"{slug(spec.name)}-{digest}.toml"
        path.parent.mkdir(parents=True, exist_ok=True)
        existed = path.exists()  # the same spec posted before: a resume, its file stays
        path.write_text(text)
        try:
            study = self.launcher.launch(path)
        except BaseException:  # refused (a NUL in the name, a name taken...): nothing left behind
            if not existed:
                path.unlink(missing_ok=True)
            raise
        out = self.detail(study["id"], rows=False)
        out["points"] = n
        return out

    # --- read -------------------------------------------------------------------------------
    @staticmethod
    def progress(n_points: int, by_status: dict[str, int]) -> dict[str, Any]:
        """Runs done (stored, not failed), failed, the total; a failed run is a stored run too."""
        failed = int(by_status.get("failed", 0))
        done = sum(by_status.values()) - failed
        return {"total": int(n_points), "done": done, "failed": failed,
                "remaining": max(0, int(n_points) - done - failed), "by_status": dict(by_status)}

    def _driver(self, study_id: int) -> dict[str, Any] | None:
        return None if self.launcher is None else self.launcher.driver(study_id)

    def _summary(self, st: dict[str, Any]) -> dict[str, Any]:
        counts = st.pop("by_status")
        return {**st, "axes": list((st.get("spec") or {}).get("axes") or {}),
                "progress": self.progress(st["n_points"], counts), "driver": self._driver(st["id"])}

    def list(self, limit: int, offset: int) -> dict[str, Any]:
        items, total = page_studies(self.store, limit, offset)
        return {"items": [self._summary(st) for st in items], "total": total, "limit": limit, "offset": offset}

    def detail(self, study_id: int, rows: bool = True) -> dict[str, Any]:
        """The study, its progress, and (rows) one result row per run, oldest run first."""
        st = get_study_counts(self.store, study_id) if 0 < study_id < 2**63 else None
        if st is None:
            raise NotFound(f"no study {study_id}")
        if rows:  # progress from the same read as the rows, so the two always agree
            runs = StudyStore(self.store).study_runs(study_id)
            st["by_status"] = dict(Counter(r["status"] for r in runs))
        out = self._summary(st)
        out["metrics"] = list(METRICS)
        if rows:
            out["rows"] = result_rows(runs, out["axes"])
        return out

    def estop(self, reason: str = "e-stop") -> list[int]:
        """The e-stop's part: every study driving now is stopped (see StudyLauncher.estop)."""
        return self.launcher.estop(reason) if self.launcher is not None else []

    def close(self, timeout_s: float = 15.0) -> None:
        if self.launcher is not None:
            self.launcher.close(timeout_s)
