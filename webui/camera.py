"""The live view's camera modes, per browser: follow the robot, the track from above, or free.

The robot is about 0.5 m long on tracks of 10-20 m, so the whole-track view showed it tiny and
never followed it (issue 23). `follow_view` (behind the robot along its heading and above it,
where its roll shows) and `top_down_view` (the whole track from overhead) are pure functions
of the pose or the track; `CameraMode` is one browser's dropdown (in the shared "Track and
run" box, as a client element) and writes that browser's camera: the live robot's pose at the
render rate (webui.scene.LiveScene.render), or the replayed one's (webui.replay). "free"
leaves the camera to the mouse; a newly shown track is still framed once.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

MODES = ("follow", "top-down", "free")
DEFAULT_MODE = "follow"
FOLLOW_BACK_M = 1.8  # behind the robot along its heading
FOLLOW_UP_M = 1.1  # above the ground
FOLLOW_AHEAD_M = 0.6  # the camera looks at a point this far ahead of the robot ...
LOOK_Z_M = 0.25  # ... at about the trunk's height


def follow_view(x: float, y: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at) behind and above a robot at (x, y) heading psi [rad]."""
    h = np.array([math.cos(psi), math.sin(psi), 0.0])
    base = np.array([float(x), float(y), 0.0])
    return base - FOLLOW_BACK_M * h + np.array([0.0, 0.0, FOLLOW_UP_M]), base + FOLLOW_AHEAD_M * h + [0.0, 0.0, LOOK_Z_M]


def top_down_view(track, fov_rad: float = 1.0, aspect: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at) over the track's middle, high enough for its whole extent to fit
    a vertical field of view fov_rad at width/height `aspect`, with a margin. Tilted a few degrees
    off the vertical: looking straight down along the up axis leaves the camera's roll undefined."""
    left, right = track.boundaries()
    pts = np.vstack([left, right])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    half = max(0.5 * float(hi[1] - lo[1]), 0.5 * float(hi[0] - lo[0]) / max(aspect, 0.1), 0.5)
    height = 1.15 * half / math.tan(0.5 * fov_rad)
    look = np.array([c[0], c[1], 0.0])
    return look + np.array([0.0, -0.05 * height, height]), look


class CameraMode:
    """One browser's camera mode (a dropdown in `folder`) and the writes to its camera."""

    def __init__(self, client, folder, track: Callable[[], object | None], order: float | None = None):
        self.client = client
        self.track = track  # the shown track (for top-down), read when needed
        with folder:
            self.dropdown = client.gui.add_dropdown("Camera", MODES, initial_value=DEFAULT_MODE, order=order,
                                                    hint="follow: behind the robot · top-down: the whole track"
                                                         " · free: the mouse moves it")
        self.pose: tuple[float, float, float] | None = None  # the robot last followed

        @self.dropdown.on_update
        def _(_event) -> None:
            if self.mode == "top-down":
                self.frame_track()
            elif self.mode == "follow" and self.pose is not None:
                self.robot_at(*self.pose, force=True)

    @property
    def mode(self) -> str:
        return str(self.dropdown.value)

    def robot_at(self, x: float, y: float, psi: float, force: bool = False) -> bool:
        """The robot is at (x, y, psi): the camera follows it in follow mode (True: it moved)."""
        moved = self.pose != (x, y, psi)
        self.pose = (float(x), float(y), float(psi))
        if self.mode != "follow" or not (moved or force):
            return False
        self._set(*follow_view(x, y, psi))
        return True

    def frame_track(self) -> None:
        """A newly shown track (or top-down picked): top-down frames it from above, free from the
        usual angle; follow keeps to the robot once it has one."""
        trk = self.track()
        if trk is None or (self.mode == "follow" and self.pose is not None):
            return
        if self.mode == "top-down":
            try:
                cam = self.client.camera
                fov, aspect = float(cam.fov), float(cam.image_width) / max(float(cam.image_height), 1.0)
            except Exception:  # noqa: BLE001 - a client that has not reported its camera yet
                fov, aspect = 1.0, 1.6
            self._set(*top_down_view(trk, fov, aspect))
        else:
            from server.reports.draw import track_view

            self._set(*track_view(trk))

    def _set(self, position, look_at) -> None:
        try:
            with self.client.atomic():
                self.client.camera.position = tuple(float(v) for v in position)
                self.client.camera.look_at = tuple(float(v) for v in look_at)
        except Exception:  # noqa: BLE001 - a client that has not reported its camera yet, or has gone
            pass
