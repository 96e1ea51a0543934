"""The live run on Foxglove's WebSocket protocol (foxglove-sdk's server): `rollrace serve --foxglove`.

Subscribes to every run's live messages (the run manager's LiveHub) on a thread of its own and
logs them with the MCAP report's topics and frames (server.reports.foxglove_msgs), so the shipped
Foxglove layout shows a live run as it shows a recording. The topics are fixed, so the stream
follows one run at a time: the first that sends samples, until its final; then the next. `/run`
says which run it follows and how that run ended. The static scenes (track, raceline, robot) are
sent again every STATIC_EVERY_S, so a Foxglove app that connects mid-run draws them too.

Like the Viser view, the server has no authentication of its own: it binds where the HTTP server
binds (127.0.0.1 by default) and only publishes; it accepts nothing from clients.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any, Callable

from server.reports import foxglove_msgs as fx
from server.reports.colors import roll_color

log = logging.getLogger(__name__)

STATIC_EVERY_S = 2.0


class FoxglovePortError(RuntimeError):
    """The Foxglove WebSocket server could not listen where it was asked to."""


class FoxgloveLive:
    """`subscribe()`: a live Subscription of every run (RunManager.subscribe with no run id);
    `reads`: server.services.reads.Reads (the followed run, its track and raceline)."""

    def __init__(self, subscribe: Callable[[], Any], reads, host: str = "127.0.0.1", port: int = 8765) -> None:
        self._subscribe, self.reads, self.host, self.want_port = subscribe, reads, host, port
        self.server = None
        self._sub = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.run_id: int | None = None  # the run followed
        self._static: list[tuple[Any, Any]] = []  # (channel, message) sent again for late clients
        self._geom = (0.4, 0.55, 9.81)  # h, w, g of the followed run (set by _follow)
        self._label = ""

    @property
    def port(self) -> int:
        return self.server.port if self.server is not None else self.want_port

    def start(self) -> "FoxgloveLive":
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        self.ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="rollrace", host=self.host, port=self.want_port, context=self.ctx)
        except Exception as exc:  # the SDK raises a plain RuntimeError for a port in use
            raise FoxglovePortError(f"cannot serve Foxglove's WebSocket on {self.host}:{self.want_port} "
                                    f"({exc}); is the port taken? pick another with --foxglove-port") from None
        self.tf = FrameTransformsChannel(fx.TF_TOPIC, context=self.ctx)
        self.track_ch = SceneUpdateChannel(fx.TRACK_TOPIC, context=self.ctx)
        self.robot_ch = SceneUpdateChannel(fx.ROBOT_TOPIC, context=self.ctx)
        self.horizon_ch = SceneUpdateChannel(fx.HORIZON_TOPIC, context=self.ctx)
        self.scalars = {t: foxglove.Channel(t, schema=fx.json_schema(t), context=self.ctx) for t in fx.SCALARS}
        self.laps_ch = foxglove.Channel(fx.LAPS_TOPIC, schema=fx.LAP_SCHEMA, context=self.ctx)
        self.run_ch = foxglove.Channel(fx.RUN_TOPIC, schema=fx.RUN_SCHEMA, context=self.ctx)
        self._sub = self._subscribe()
        self._thread = threading.Thread(target=self._loop, name="foxglove-live", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._sub is not None:
            self._sub.close()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.server is not None:
            self.server.stop()

    # --- the relay (its own thread) ---------------------------------------------------------

    def _loop(self) -> None:
        last_static = 0.0
        while not self._stop.is_set():
            msg = self._sub.get_sync(timeout=0.5)
            try:
                if msg is not None:
                    self._on_message(msg)
                now = time.monotonic()
                if self._static and now - last_static >= STATIC_EVERY_S:
                    last_static = now
                    for ch, m in self._static:
                        ch.log(m)
            except Exception:  # one bad message must not end the stream
                log.exception("foxglove live: message %s not relayed", (msg or {}).get("type"))
            if msg is None and self._sub.ended:
                return

    def _on_message(self, msg: dict) -> None:
        kind, run_id = msg.get("type"), msg.get("run_id")
        if kind == "sample" and self.run_id is None:
            self._follow(run_id)
        if run_id != self.run_id:
            return
        now = time.time_ns()
        if kind == "sample":
            row = msg.get("sample") or {}
            vals = {k: v for k, v in row.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
            vals.update(fx.derived(vals, *self._geom))
            if "x" in vals and "y" in vals:
                self.tf.log(fx.transforms(vals["x"], vals["y"], vals.get("psi", 0.0), vals.get("theta", 0.0), now),
                            log_time=now)
            for topic, m in fx.scalar_messages(vals, list(fx.SCALARS)).items():
                if m:  # a plant without wheel loads sends none
                    self.scalars[topic].log(m, log_time=now)
        elif kind == "plan":
            self.horizon_ch.log(fx.horizon_scene(now, msg.get("x") or [], msg.get("y") or []), log_time=now)
        elif kind == "lap":
            row = msg.get("lap") or {}
            self.laps_ch.log({"lap": int(row.get("lap", 0)), "time_s": float(row.get("time_s", 0.0))}, log_time=now)
        elif kind == "final":
            self.run_ch.log({"run_id": int(run_id), "label": self._label, "status": str(msg.get("status"))},
                            log_time=now)
            self.run_id, self._static = None, []

    def _follow(self, run_id: int) -> None:
        """Start following a run: its geometry, and the static scenes of its track."""
        from controller.track.geometry import track_from_dict

        run = self.reads.get_run(run_id) or {}
        self.run_id = run_id
        self._label = f"run {run_id}: roll {'ON' if run.get('roll') else 'OFF'} ({run.get('plant', '?')})"
        self._geom = fx.vehicle_geometry({"params": run.get("params")})
        now = time.time_ns()
        trk, rl = None, None
        track_row = self.reads.get_track(run["track_id"]) if "track_id" in run else None
        if track_row is not None:
            try:
                trk = track_from_dict(dict(track_row["data"]))
            except ValueError:
                trk = None
            rl_row = self.reads.get_raceline(run["track_id"])
            data = (rl_row or {}).get("data") or {}
            if isinstance(data.get("x"), list) and isinstance(data.get("y"), list) and len(data["x"]) == len(data["y"]):
                rl = {"x": data["x"], "y": data["y"], "v": data.get("v") if len(data.get("v") or []) == len(data["x"])
                      else None}
        h, w, _ = self._geom
        self._static = [(self.track_ch, fx.track_scene(now, trk, rl)),
                        (self.robot_ch, fx.robot_scene(now, roll_color(run.get("roll")), h, w))]
        for ch, m in self._static:
            ch.log(m, log_time=now)
        self.run_ch.log({"run_id": int(run_id), "label": self._label, "status": "running"}, log_time=now)
        log.info("foxglove live: following %s", json.dumps(self._label))


def layout_json() -> bytes:
    """The shipped Foxglove layout (server/reports/foxglove_layout.json), for GET /api/foxglove/layout.json:
    it arranges the live stream and the .mcap recordings alike."""
    from server.reports.foxglove_layout import shipped_layout

    return shipped_layout()
