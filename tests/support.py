"""Small helpers the tests share (imported as `support`; pytest puts tests/ on the path)."""

from __future__ import annotations

import time


def wait_until(predicate, timeout: float = 30.0, what: str = "condition", step: float = 0.005) -> float:
    """Poll `predicate` until true; the seconds it took (AssertionError after `timeout`). The
    time-outs only bound a hang: speeds are measured by `rollrace bench`, never here."""
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)
    return time.perf_counter() - t0


def api_client(tmp_path_factory, token: str, max_concurrent_runs: int):
    """A TestClient of the API on its own SQLite file (a generator: `yield from` it in a fixture)."""
    from fastapi.testclient import TestClient

    from server.app import create_api
    from server.settings import Settings

    db = tmp_path_factory.mktemp("db") / "api.db"
    settings = Settings(database_url=f"sqlite:///{db}", operator_token=token, max_concurrent_runs=max_concurrent_runs,
                        data_dir=str(db.parent))
    with TestClient(create_api(settings)) as c:
        yield c


def finished_runs(client, plants=("fourwheel", "bicycle"), laps: int = 1, headers=None) -> dict:
    """{(plant, roll): run id} of completed runs on the L-track, roll ON and OFF per plant, started
    through the API of `client` (an httpx or TestClient) and waited for."""
    tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")
    out = {}
    for plant in plants:
        for roll in (True, False):
            r = client.post("/api/runs", json={"track_id": tid, "plant": plant, "roll": roll, "laps": laps},
                            headers=headers)
            assert r.status_code == 202, r.text
            out[(plant, roll)] = r.json()["id"]
    for rid in out.values():
        wait_until(lambda: client.get(f"/api/runs/{rid}").json()["status"] not in ("queued", "running"),
                   timeout=300, what=f"run {rid} to end", step=0.1)
        assert client.get(f"/api/runs/{rid}").json()["status"] == "completed"
    return out
