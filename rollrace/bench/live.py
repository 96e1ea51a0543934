"""`bench_live(seconds=10)`: how fast the live view updates in real browsers during a run.

The whole app (`rollrace.app.create_app`, temporary SQLite database) runs on uvicorn in this
process; a real-time (wall clock) bicycle run on the L-track drives the live view, and
Debian's Chromium (Playwright) opens `/viser/` in one, then two browser contexts at once.
For each browser the WebSocket frames it receives from the relay are counted
(`page.on("websocket")` -> `ws.on("framereceived")`) and decoded (Viser's wire format:
zstd-compressed msgpack), so both the frame rate and the robot-pose update rate (frames
that move the robot's root frame) are measured. The baseline, over the same window, is the
server's own pose publish rate (`LiveScene.robot.updates`, what Viser is asked to send)
and its telemetry rate. Goal: every browser above 20 pose updates per second.

    rollrace bench live [--seconds 10] [--json]
"""

from __future__ import annotations

import contextlib
import os
import secrets
import sys
import tempfile
import time

from rollrace.bench.process import serve_in_thread

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
GOAL_UPDATES_PER_S = 20.0
POSE_MESSAGES = ("SetPositionMessage", "SetOrientationMessage")


def decode_frame(payload: bytes) -> list[dict]:
    """The messages of one Viser WebSocket frame: [8 bytes msgpack size][8 bytes compressed
    size][zstd(msgpack)][padding][raw binary buffers] (viser.infra._infra)."""
    import msgspec
    import zstandard

    size = int.from_bytes(payload[0:8], "little")
    n = int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(bytes(payload[16:16 + n]), max_output_size=size)
    return list(msgspec.msgpack.decode(inner).get("messages", ()))


class FrameCounter:
    """Frames one page receives on a Viser WebSocket, and those that carry a pose of `node`.

    Attach before `page.goto`. `path`: the WebSocket URL's path ("/viser" for the live view).
    Playwright delivers the events while the sync API waits (e.g. `page.wait_for_timeout`)."""

    def __init__(self, page, node: str, path: str = "/viser"):
        self.node, self.path = node, path.rstrip("/")
        self.frames = self.pose_frames = self.bytes = self.decode_errors = 0
        self.messages: dict[str, int] = {}
        page.on("websocket", self._on_websocket)

    def _on_websocket(self, ws) -> None:
        from urllib.parse import urlsplit

        if urlsplit(ws.url).path.rstrip("/") == self.path:
            ws.on("framereceived", self._on_frame)

    def _on_frame(self, payload) -> None:
        self.frames += 1
        if isinstance(payload, str):
            return
        self.bytes += len(payload)
        try:
            msgs = decode_frame(payload)
        except Exception:  # noqa: BLE001 - counted, not fatal: the frame still arrived
            self.decode_errors += 1
            return
        pose = False
        for m in msgs:
            kind = m.get("type", "?")
            self.messages[kind] = self.messages.get(kind, 0) + 1
            pose = pose or (kind in POSE_MESSAGES and m.get("name") == self.node)
        self.pose_frames += pose

    def snapshot(self) -> tuple[int, int, int]:
        return self.frames, self.pose_frames, self.bytes


@contextlib.contextmanager
def _serve(app):
    with serve_in_thread(app, "bench-live-server") as host:
        yield f"http://{host}"


def _wait(predicate, page, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
        page.wait_for_timeout(50)  # lets Playwright deliver the frame events meanwhile


def _measure(pages, counters, scene, seconds: float) -> dict:
    """Rates over one window of `seconds`, every browser and the server in the same window."""
    pages[0].wait_for_timeout(200)
    c0 = [c.snapshot() for c in counters]
    u0, s0, t0 = scene.robot.updates, scene.stats["samples"], time.perf_counter()
    pages[0].wait_for_timeout(seconds * 1000)
    c1 = [c.snapshot() for c in counters]
    u1, s1, t1 = scene.robot.updates, scene.stats["samples"], time.perf_counter()
    dt = t1 - t0
    server_rate = (u1 - u0) / dt
    browsers = []
    for a, b in zip(c0, c1):
        pose = (b[1] - a[1]) / dt
        browsers.append({"frames_per_s": round((b[0] - a[0]) / dt, 2), "pose_updates_per_s": round(pose, 2),
                         "kb_per_s": round((b[2] - a[2]) / dt / 1024, 1),
                         "vs_server": round(pose / server_rate, 3) if server_rate > 0 else None})
    rates = [b["pose_updates_per_s"] for b in browsers]
    return {"window_s": round(dt, 2), "server_pose_per_s": round(server_rate, 2),
            "server_samples_per_s": round((s1 - s0) / dt, 2), "browsers": browsers,
            "min_pose_updates_per_s": min(rates), "goal_met": min(rates) >= GOAL_UPDATES_PER_S}


def bench_live(seconds: float = 10.0, plant: str = "bicycle") -> dict:
    """Pose updates per second each browser receives on the live view during a real-time run,
    with 1 and with 2 browsers open, against the server's pose publish rate in the same window."""
    if not os.path.exists(CHROMIUM):
        raise RuntimeError(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    # Viser prints its banner on stdout: keep stdout for the result (--json).
    with contextlib.redirect_stdout(sys.stderr), tempfile.TemporaryDirectory(prefix="rollrace-bench-live-") as tmp:
        import httpx

        from rollrace.app import create_app
        from server.settings import Settings

        token = secrets.token_urlsafe(12)
        settings = Settings(database_url=f"sqlite:///{tmp}/bench.db", operator_token=token, data_dir=f"{tmp}/data")
        app = create_app(settings)
        with _serve(app) as base, sync_playwright() as pw:
            api = httpx.Client(base_url=base, timeout=60, headers={"Authorization": f"Bearer {token}"})
            scene = app.state.viser
            track_id = api.get("/api/tracks").json()[0]["id"]
            # Enough laps to outlast both windows; stopped at the end.
            r = api.post("/api/runs", json={"track_id": track_id, "plant": plant, "roll": True, "laps": 50,
                                            "realtime": True})
            r.raise_for_status()
            run_id = r.json()["id"]
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                t_wait = time.monotonic()
                while not (scene.run_id == run_id and scene.stats["samples"] > 50):
                    if time.monotonic() - t_wait > 120:
                        raise RuntimeError(f"run {run_id} sent no telemetry: {api.get(f'/api/runs/{run_id}').json()}")
                    time.sleep(0.1)
                pages, counters, result = [], [], {"plant": plant, "run_id": run_id, "seconds": seconds,
                                                   "goal_updates_per_s": GOAL_UPDATES_PER_S}
                for n in (1, 2):
                    context = browser.new_context(viewport={"width": 1280, "height": 800})
                    page = context.new_page()
                    counters.append(FrameCounter(page, scene.robot.trunk_name))
                    pages.append(page)
                    page.goto(f"{base}/viser/", wait_until="load", timeout=60_000)
                    _wait(lambda c=counters[-1]: c.pose_frames > 30, page, 60, "pose updates in the browser")
                    page.wait_for_timeout(1000)  # past the initial scene and the first renders
                    status = api.get(f"/api/runs/{run_id}").json()["status"]
                    if status != "running":
                        raise RuntimeError(f"run {run_id} is {status} before the measurement")
                    result[f"browsers_{n}"] = _measure(pages, counters, scene, seconds)
                result["decode_errors"] = sum(c.decode_errors for c in counters)
                if api.get(f"/api/runs/{run_id}").json()["status"] != "running":
                    raise RuntimeError(f"run {run_id} ended during the measurement")
            finally:
                browser.close()
                api.post(f"/api/runs/{run_id}/stop")
        rates = [result[k]["min_pose_updates_per_s"] for k in ("browsers_1", "browsers_2")]
        result["goal_met"] = min(rates) >= GOAL_UPDATES_PER_S
        return result


def format_live(r: dict) -> str:
    lines = []
    for n in (1, 2):
        m = r[f"browsers_{n}"]
        per = ", ".join(f"{b['pose_updates_per_s']:.1f}/s ({b['frames_per_s']:.1f} frames/s, x{b['vs_server']:.2f})"
                        for b in m["browsers"])
        lines.append(f"live view, {n} browser{'s' if n > 1 else ''}: pose updates per browser {per}; server publishes "
                     f"{m['server_pose_per_s']:.1f} poses/s ({m['server_samples_per_s']:.0f} samples/s) in the same "
                     f"{m['window_s']:.1f} s")
    lines.append(f"goal: every browser >= {r['goal_updates_per_s']:.0f} updates/s: "
                 f"{'met' if r['goal_met'] else 'NOT met'}")
    return "\n".join(lines)
