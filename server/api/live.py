"""Live telemetry over WebSocket: samples while the run is live, then its final status."""

from __future__ import annotations

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

router = APIRouter(tags=["live"])


@router.websocket("/api/live/{run_id}")
async def live(websocket: WebSocket, run_id: int) -> None:
    st = websocket.app.state.rollrace
    await websocket.accept()
    if st.store.get_run(run_id) is None:
        await websocket.send_json({"type": "error", "detail": f"run {run_id} not found"})
        await websocket.close(code=4404)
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
