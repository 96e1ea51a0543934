"""An edit session's track, job and file actions: save (the operator token, then the track
service's gate and new-version rule, `server.services.tracks.TrackService`, as the API's; read
back before "saved"), the raceline job followed at POLL_S with the solver's stages and
IPOPT iterations on the progress bar, loading a stored track, JSON import and export.

`StoreActions` is a part of `webui.editor_session.EditSession` (its state: points, width_m,
name, track_id, panel, editor, the lock); it holds no state of its own.
"""

from __future__ import annotations

import json
import re
import threading
import time

from server.errors import InvalidInput
from server.services.racelines import stored_raceline_fits
from webui.track_design import EditorError, points_from_track_data

POLL_S = 0.02  # the raceline job's progress is read this often: IPOPT iterates every few ms


class StoreActions:
    def save(self, name: str | None = None, as_new: bool = False, token: str | None = None) -> dict:
        """Save the (valid) track: update the loaded one (a new version of it when it has
        runs: the returned row's id is then another), or create a new one. Needs the token."""
        self.editor.require_token(self._token(token), "not saved")
        tracks, reads = self.editor.tracks, self.editor.reads
        with self._lock:
            if not self.analysis.ok:
                raise EditorError(f"not saved: {self.analysis.message}")
            name = (name if name is not None else self.name).strip()
            if not name:
                raise EditorError("not saved: give the track a name")
            data = self.data()
            existing = tracks.find(self.track_id) if self.track_id is not None and not as_new else None
            try:  # the track service's gate and new-version rule, as for PUT /api/tracks
                if existing is not None:
                    kept = {k: v for k, v in existing["data"].items() if k == "description"}
                    row = tracks.update(self.track_id, name, {**kept, **data})
                else:
                    row = tracks.create(name, data)
            except InvalidInput as exc:
                raise EditorError(f"not saved: {exc}") from None
            stored = reads.get_track(row["id"])  # "saved" only once the store has it
            if stored is None or {k: stored["data"].get(k) for k in data} != data:
                raise EditorError(f"not saved: the store does not hold track #{row['id']} as sent")
            self.track_id, self.name, self._saved_data = row["id"], row["name"], data
            if self.panel is not None:
                self.panel.show_name(self.name)
                self.panel.show_saved(row)
        self.editor.saved(row)
        return row

    def _token(self, given: str | None) -> str | None:
        if given is not None or self.panel is None:
            return given
        return self.panel.token.value

    def compute_raceline(self, wait: bool = False, timeout: float = 120.0, token: str | None = None) -> str:
        """Queue the raceline of the saved track; a thread follows the job's progress and draws
        the result. wait: block until it is drawn (for scripts and tests). Needs the token."""
        jobs = self.editor.jobs
        if jobs is None:
            raise EditorError("no job manager: the raceline cannot be computed here")
        self.editor.require_token(self._token(token), "no raceline job")
        with self._lock:
            if not self.analysis.ok:
                raise EditorError(f"the track is not valid: {self.analysis.message}")
            if self.track_id is None or self.dirty:
                raise EditorError("save the track first")
            track_id, data = self.track_id, self.data()
            job_id = jobs.submit_raceline(track_id)
            self.job_id, self.job, self.progress_seen = job_id, jobs.get(job_id), []
            if self.panel is not None:
                self.panel.show_progress(0.0, True)
        t = threading.Thread(target=self._follow_job, args=(job_id, track_id, data), name="editor-raceline",
                             daemon=True)
        t.start()
        if wait:
            t.join(timeout)
        return job_id

    def _follow_job(self, job_id: str, track_id: int, data: dict) -> None:
        jobs, last = self.editor.jobs, None
        while True:
            job = jobs.get(job_id)
            with self._lock:
                self.job = job
                shown = (round(100.0 * float(job.get("progress") or 0.0), 1), job.get("message"))
                if shown != last:  # the solver's stage and IPOPT iteration, as the job reports them
                    last = shown
                    self.progress_seen.append(shown[0])
                    if self.panel is not None:
                        self.panel.show_progress(shown[0], True, f"{job['status']}: {job.get('message') or ''}")
            if job["status"] in ("done", "failed"):
                break
            time.sleep(POLL_S)
        with self._lock:
            if self.panel is not None:
                self.panel.show_progress(None, False)
            if job["status"] == "failed":
                if self.panel is not None:
                    self.panel.show_rl_message(f"raceline failed: {job.get('error')}", bold=True)
                return
            row = self.editor.reads.get_raceline(track_id)
            if row is None or self.track_id != track_id or self.data() != data:
                return  # the user moved on meanwhile
            if self.panel is not None:
                n = self._draw_raceline(row)
                res = job.get("result") or {}
                self.panel.show_rl_message(f"raceline: lap {res.get('lap_time_s', float('nan')):.3f} s, {n} points, "
                                         f"solved in {res.get('solve_time_s', float('nan')):.2f} s "
                                         f"({res.get('iterations', '?')} IPOPT iterations)")
                self.panel.show_progress(100.0, False)

    def load_track(self, track_id: int) -> str:
        reads = self.editor.reads
        row = reads.get_track(track_id)
        if row is None:
            raise EditorError(f"track {track_id} not found")
        msg = self._set_from_data(row["data"], row["name"])
        with self._lock:
            self.track_id = row["id"]
            self._saved_data = self.data() if "points" in row["data"] and "width_m" in row["data"] else None
            if self.panel is not None:
                self.panel.select_stored(row["id"])
                self.panel.show_analysis()
            rl = reads.get_raceline(track_id)
            if rl is not None and not stored_raceline_fits(row, rl):
                rl = None  # a stored raceline of other geometry is not drawn as this track's
                if self.panel is not None:
                    self.panel.show_rl_message("_the stored raceline does not fit this track: compute it again_",
                                               markdown=True)
            if rl is not None and self.panel is not None and not self.dirty:
                self._draw_raceline(rl)
                self.panel.show_rl_message("stored raceline")
        return msg

    def import_json(self, text: str, default_name: str | None = None) -> str:
        """Replace the edited track with a track JSON ({"name"?, "width_m", "points" | "segments"})."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EditorError(f"not JSON: {exc.msg} (line {exc.lineno})") from None
        if not isinstance(data, dict):
            raise EditorError("the track JSON must be an object")
        name = data.get("name") if isinstance(data.get("name"), str) else None
        if name is None and default_name:
            name = re.sub(r"\.json$", "", default_name)
        msg = self._set_from_data(data, name or "imported track")
        with self._lock:
            self.track_id, self._saved_data = None, None
            if self.panel is not None:
                self.panel.show_analysis()
        return msg + " (not saved yet)"

    def _set_from_data(self, data: dict, name: str) -> str:
        body = {k: v for k, v in data.items() if k != "name"}
        points, width, note = points_from_track_data(body, name)
        with self._lock:
            self.points, self.width_m, self.name, self.selected = points, width, name, None
            self._clear_raceline("_save the track, then compute its raceline_")
            if self.panel is not None:
                self.panel.show_name(name)
                self.panel.show_width(width)
            self._redraw(points_changed=True)
            self.frame_camera()
            a = self.analysis
        return f"'{name}': {len(points)} points" + (f", {note}" if note else "") + ("" if a.ok else f"; {a.message}")

    def export_json(self) -> str:
        return json.dumps({"name": self.name, **self.data()}, indent=2)
