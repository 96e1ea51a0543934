"""The live scene draws only while someone watches: telemetry with no browser connected is
taken in (counted, kept) but not rendered, and the first client gets the latest pose at once."""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path

import pytest
from support import wait_until

from server.db.store import Store
from server.services.reads import Reads
from server.services.run_manager import RunManager
from server.services.tracks import TrackService
from server.settings import Settings
from webui.scene import LiveScene

TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
FAKE_RUN = 10**6 + 7


def _sample(t, x):
    return {"t": t, "x": x, "y": 0.4, "psi": 0.3, "theta": 0.05, "v": 1.5, "a_y": 2.0, "ltr": 0.2,
            "theta_star": 0.06, "lean_target": 0.05, "solve_ms": 3.0}


def test_unwatched_telemetry_is_kept_but_not_drawn_until_a_client_connects(tmp_path):
    websockets = pytest.importorskip("websockets")
    store = Store(f"sqlite:///{tmp_path}/t.db")
    store.create_track("L-track", TRACK)
    manager = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path)))
    scene = LiveScene(Reads(store), TrackService(store), manager, None, Settings(operator_token=None),
                      operator_token="t", port=0, editor=False).start()
    stop = threading.Event()
    viewer = None
    try:
        for k in range(50):
            manager.live.publish(FAKE_RUN, {"type": "sample", "run_id": FAKE_RUN, "lap": 1, "sample": _sample(0.02 * k, 0.01 * k)})
        wait_until(lambda: scene.model.stats["samples"] >= 50, timeout=30.0, what="the samples taken in")
        renders = scene.stats["renders"]
        threading.Event().wait(0.5)  # 15 render periods at 30 Hz
        assert scene.stats["renders"] == renders, "drawn for nobody"
        trunk = scene.server.scene.get_handle_by_name(scene.robot.trunk_name)

        async def watch():
            import viser

            # A protocol-level viewer (Viser checks its version in the subprotocol), no browser.
            async with websockets.connect(f"ws://127.0.0.1:{scene.port}", max_size=None,
                                          subprotocols=[f"viser-v{viser.__version__}"]) as ws:
                # Viser counts a client once its first camera message arrives.
                import msgspec
                from viser._messages import ViewerCameraMessage

                camera = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 5.0), fov=1.0, near=0.01,
                                             far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                                             up_direction=(0.0, 0.0, 1.0))
                await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
                while not stop.is_set():
                    try:
                        await asyncio.wait_for(ws.recv(), 0.2)
                    except asyncio.TimeoutError:
                        pass
                    except websockets.ConnectionClosed:  # the scene stopped first
                        return

        viewer = threading.Thread(target=lambda: asyncio.run(watch()), daemon=True)
        viewer.start()
        wait_until(lambda: scene.server.get_clients(), timeout=30.0, what="the client registered")
        wait_until(lambda: abs(trunk.position[0] - 0.49) < 1e-6, timeout=30.0, what="the latest pose drawn")
        wait_until(lambda: scene.stats["renders"] > renders, timeout=30.0, what="the render counted")
    finally:
        stop.set()
        if viewer is not None:
            viewer.join(5.0)
        scene.stop()
        manager.shutdown()
        store.close()
