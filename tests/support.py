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


# A real-time test judges its controller only where the simulated robot kept at least this share of
# the wall clock; below it the machine is too slow for real time, which is not a controller fault.
KEPT_UP_MIN = 0.6


def kept_up_or_skip(kept: float | None, what: str = "the simulated robot", minimum: float = KEPT_UP_MIN) -> float:
    """The share of the wall clock `what` kept (capped at 1), to scale what the test expects of
    the controller; skips the test, saying so, where it kept less than `minimum`."""
    import pytest

    if kept is None:
        raise AssertionError(f"{what} never reported its clock")
    if kept < minimum:
        pytest.skip(f"this machine is too slow for real time: {what} kept {kept:.0%} of the wall clock "
                    f"(at least {minimum:.0%} needed to judge the controller)")
    return min(1.0, kept)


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


def loopback_namespace_missing() -> str | None:
    """Why a test cannot run Ray in a loopback-only network namespace here (None: it can). Ray
    listens on the machine's interface address, so its tests run inside `unshare -n`."""
    import os
    import shutil

    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs root, unshare and ip for a loopback-only network namespace"
    try:
        import ray  # noqa: F401
    except ImportError:
        return "ray is not installed"
    return None


def run_in_loopback_namespace(script: str, work, timeout_s: float = 400) -> dict:
    """Run tests/<script> WORK REPORT inside `unshare -n` (loopback up, nothing else) in a session
    of its own, killed whole afterwards (whatever Ray left: its workers have process groups of
    their own, but stay in the session), and return the JSON report it wrote; a failed assertion
    shows the script's output when it wrote none or reported an error."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from study_cluster import kill_node

    root = Path(__file__).resolve().parents[1]
    report = Path(work) / "report.json"
    cmd = f"ip link set lo up; exec {sys.executable} {root / 'tests' / script} {work} {report}"
    p = subprocess.Popen(["unshare", "-n", "bash", "-c", cmd], cwd=root, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        output, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        output = "(timed out)"
    finally:
        kill_node(p.pid)  # every process of the script's session
        p.wait()
    assert report.exists(), f"{script} wrote no report:\n{output[-3000:]}"
    data = json.loads(report.read_text())
    assert "error" not in data, f"{data['error']}\n{data.get('traceback', '')}\n{output[-2000:]}"
    return data
