"""Track editor (Viser): control points on the ground plane, live validity, save, raceline.

`TrackEditor(reads, tracks, jobs, settings, host="127.0.0.1", port=...)` owns its own
`viser.ViserServer` (its scene is the editor's, not the live view's). The ground grid is
shared; everything else is per browser: each Viser client gets an
`webui.editor_session.EditSession` (its unsaved points, name, width, selection, raceline
job) drawn in its own scene with its own panel (`webui.editor_panel`), so two people
editing at once do not see each other's unsaved points. `sessions` maps client ids to them.

In the browser: click on the ground to add a control point (into the nearest segment of
the closed loop, or at the end in "append" mode), drag a point to move it (snapped to
z = 0), shift+click a point to delete it, or select it and press "Delete selected point".
The track is the periodic spline of `controller.track.track_from_points`; after every change
it is checked with `validate_track` (the server's own check) and the problem spots drawn
red. Save writes it through `tracks` (`server.services.tracks.TrackService`: new, or the loaded
track updated; a track that has runs is not changed: its edit is saved as a new version, the
service's rule, as over the API); the editor reads through `reads`
(`server.services.reads.Reads`) and holds no Store. "Compute raceline" (only
for the track as saved) runs `jobs.submit_raceline` with a progress bar that follows the
solver's stages and IPOPT iterations, and draws the result colored by speed.

Saving and computing a raceline are writes, so they need the operator token, as over the API
(`operator_token`, the server's), typed into the panel's masked "Operator token" field and
checked as it is typed; without a token on the server they are disabled.
"""

from __future__ import annotations

import logging
import threading

from controller.params import VehicleParams
from webui.editor_session import EditorError, EditSession
from server.reports.lighting import light_scene
from server.services.operator_token import token_matches
from server.services.reads import Reads
from server.services.tracks import TrackService
from server.settings import Settings
from webui.secret_field import token_source

log = logging.getLogger("rollrace.webui")

__all__ = ["EditorError", "EditSession", "TrackEditor"]


class TrackEditor:
    def __init__(self, reads: Reads, tracks: TrackService, jobs=None, settings: Settings | None = None, *,
                 host: str = "127.0.0.1",
                 port: int | None = None, on_saved=None, operator_token: str | None = None):
        settings = settings if settings is not None else Settings.defaults()
        self.reads, self.tracks, self.jobs, self.settings = reads, tracks, jobs, settings
        self.operator_token = operator_token if operator_token is not None else settings.operator_token
        self.token_source = token_source(settings)
        self.host = host
        self.requested_port = int(port if port is not None else settings.viser_port + 1)
        self.on_saved = on_saved
        # the width the live check uses: the save gate's (the track service's), so the two agree
        width = tracks.robot_width_m
        self.robot_width_m = float(width if width is not None else VehicleParams().robot_width_m)
        self.server = None
        self.port: int | None = None
        self._lock = threading.Lock()
        self.sessions: dict[int, EditSession] = {}

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "TrackEditor":
        import viser

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="rollrace track editor",
                                        verbose=False)
        self.port = self.server.get_port()
        scene = self.server.scene
        scene.set_up_direction("+z")
        light_scene(scene)  # no environment map: the canvas shows at once (server.reports.lighting)
        scene.add_grid("/ground", width=30.0, height=30.0, plane="xy", cell_size=0.5, section_size=1.0,
                       cell_color=(210, 210, 215), section_color=(160, 160, 175), position=(0.0, 0.0, -0.002))
        scene.add_frame("/origin", axes_length=0.4, axes_radius=0.01)
        self.server.initial_camera.position = (0.0, -9.0, 11.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.gui.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        return self

    def stop(self) -> None:
        for s in list(self.sessions.values()):
            s.close()
        if self.server is not None:
            self.server.stop()

    def _connect(self, client) -> None:
        session = EditSession(self, client)
        with self._lock:
            self.sessions[client.client_id] = session

        # async: awaited in arrival order on viser's loop, which only queues them (see EditSession)
        @client.scene.on_click()
        async def _(event) -> None:
            session.enqueue("click", event)

        @client.scene.on_click(modifier="shift")
        async def _(event) -> None:
            session.enqueue("delete", event)

    def _disconnect(self, client) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    def session(self, client_id: int) -> EditSession:
        return self.sessions[client_id]

    # --- what the sessions share --------------------------------------------------------------

    def check_token(self, given: str | None) -> bool:
        return token_matches(given, token=self.operator_token)

    def require_token(self, given: str | None, what: str) -> None:
        if not self.operator_token:
            raise EditorError(f"{what}: this server has no operator token, so writes are disabled")
        if not given:
            raise EditorError(f"{what}: type the operator token under Save (it is {self.token_source})")
        if not self.check_token(given):
            raise EditorError(f"{what}: the operator token is wrong (it is {self.token_source})")

    def saved(self, row: dict) -> None:
        """A session saved a track: every browser's stored-tracks list learns it."""
        for s in list(self.sessions.values()):
            if s.panel is not None:
                try:
                    s.panel.refresh_stored()
                except Exception:  # noqa: BLE001 - a browser that just left
                    log.debug("stored-tracks refresh failed", exc_info=True)
        if self.on_saved is not None:
            try:
                self.on_saved(row)
            except Exception:  # noqa: BLE001
                log.exception("on_saved callback failed")
