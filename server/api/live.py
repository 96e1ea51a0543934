"""Live telemetry over WebSocket: samples while the run is live, then its final status.
(OpenAPI has no WebSocket routes: tests/test_openapi.py holds this to be the only route outside
/openapi.json, and tests/test_api.py reads its messages.)

Only the process that drives a run has its telemetry. A socket for a run that is queued or
running in another process (the CLI, another server on the same database) gets one error
message saying so, and is closed at once (code 4409): it would otherwise wait forever for
messages that never come here, and hold up this server's shutdown.
"""

from __future__ import annotations

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.services.run_manager import TERMINAL_STATUSES

router = APIRouter(tags=["live"])


@router.websocket("/api/live/{run_id}")
async def live(websocket: WebSocket, run_id: int) -> None:
    st = websocket.app.state.rollrace
    await websocket.accept()
    run = st.runs.find(run_id) if 0 < run_id < 2**31 else None
    if run is None:
        await websocket.send_json({"type": "error", "detail": f"run {run_id} not found"})
        await websocket.close(code=4404)
        return
    def elsewhere() -> bool:  # live in another process (ours ended here: its final is remembered)
        return (run_id not in st.manager.active_ids() and run["status"] not in TERMINAL_STATUSES
                and st.manager.live.final_of(run_id) is None)

    if elsewhere():
        run = st.runs.find(run_id) or run  # read again: a run of ours may have ended just now
    if elsewhere():
        await websocket.send_json({
            "type": "error", "live": False, "run_id": run_id, "status": run["status"], "owner": run.get("owner"),
            "detail": f"run {run_id} is {run['status']} in another process ({run.get('owner') or 'unknown'}): "
                      "its live telemetry is not on this server",
        })
        await websocket.close(code=4409)
        return
    sub = st.manager.subscribe(run_id)
    try:
        async for msg in sub:
            await websocket.send_json(msg)
            if msg.get("type") == "final":
                break
        await websocket.close()
    except WebSocketDisconnect:
        pass
    finally:
        sub.close()
