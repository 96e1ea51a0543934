"""POST /api/estop, the stop path nothing else shares (docs/safety.md), through the real app:
no token by default (ROLLRACE_ESTOP_REQUIRES_TOKEN=1 restores it), an answer with the server's
thread pool exhausted, the live final from memory while another process holds the database's
write lock, and studies (in a thread and in a driver process) stopped with the reason."""

from __future__ import annotations

import threading

import anyio
import pytest
from fastapi.testclient import TestClient
from support import wait_until
from test_run_manager import hold_sqlite_write_lock

from rollrace.study_launcher import StudyLauncher
from server.app import create_api
from server.settings import Settings

TOKEN = "estop-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
STUDY = {"name": "estopped", "track": "L-track", "plants": ["bicycle"], "roll": ["on"], "laps": 1, "seeds": [0, 1, 2],
         "axes": {"mpc.bounds.v_max": [2.5, 3.0]}, "params": {"plant": {"mocap_noise_std": 0.001}}}  # seeds that differ


def _client(tmp, launcher=None, **settings) -> TestClient:
    s = Settings(database_url=f"sqlite:///{tmp / 'api.db'}", operator_token=TOKEN, data_dir=str(tmp / "data"),
                 max_concurrent_runs=2, **settings)
    return TestClient(create_api(s, study_launcher=launcher(s) if launcher else None))


def _live_run(c: TestClient) -> int:
    tid = c.get("/api/tracks").json()[0]["id"]  # the seeded L-track
    rid = c.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH).json()["id"]
    wait_until(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "running", 60, f"run {rid} running", step=0.05)
    return rid


def _status(c: TestClient, rid: int) -> str:
    return c.get(f"/api/runs/{rid}").json()["status"]


def test_the_estop_needs_no_token_unless_the_server_asks_for_one(tmp_path):
    with _client(tmp_path / "open") as c:
        r = c.post("/api/estop")
        assert r.status_code == 200 and r.json() == {"stopped": [], "studies": []}
        assert c.post("/api/runs", json={"track_id": 1, "laps": 1}).status_code == 401  # other writes keep it
    with _client(tmp_path / "closed", estop_requires_token=True) as c:
        r = c.post("/api/estop")
        assert r.status_code == 401 and "operator token" in r.json()["detail"]
        assert c.post("/api/estop", headers=AUTH).status_code == 200


@pytest.mark.realtime
def test_the_estop_answers_with_the_servers_thread_pool_exhausted(tmp_path):
    """Every worker thread of the pool taken (as 40 report renders take them): a sync route
    would wait for one; the e-stop does not use the pool."""
    with _client(tmp_path) as c:
        rid = _live_run(c)
        limiter = c.portal.call(anyio.to_thread.current_default_thread_limiter)
        borrowers = [object() for _ in range(int(limiter.total_tokens))]
        for b in borrowers:
            c.portal.call(limiter.acquire_on_behalf_of, b)
        answer = {}
        try:
            assert limiter.available_tokens == 0
            t = threading.Thread(target=lambda: answer.update(r=c.post("/api/estop")), daemon=True)
            t.start()
            t.join(60)  # bounds a hang: the old sync route waited here for a free thread
            assert "r" in answer, "the e-stop waited for the thread pool"
        finally:
            for b in borrowers:
                limiter.release_on_behalf_of(b)
        assert answer["r"].status_code == 200 and rid in answer["r"].json()["stopped"]
        wait_until(lambda: _status(c, rid) == "stopped", 30, "the stopped run's record")


@pytest.mark.realtime
def test_the_live_final_comes_from_memory_while_the_database_is_locked(tmp_path):
    with _client(tmp_path) as c:
        rid = _live_run(c)
        got: list[dict] = []
        with c.websocket_connect(f"/api/live/{rid}") as ws:
            def read():
                while True:
                    msg = ws.receive_json()
                    if msg["type"] == "final":
                        got.append(msg)
                        return

            reader = threading.Thread(target=read, daemon=True)
            reader.start()
            locker = hold_sqlite_write_lock(str(tmp_path / "api.db"), 15.0)
            try:
                r = c.post("/api/estop")
                assert r.status_code == 200 and r.json()["stopped"] == [rid]
                reader.join(10)
                assert got and got[0]["status"] == "stopped" and "e-stop" in got[0]["error"], got
                assert locker.poll() is None, "the lock was gone before the final came"
                assert _status(c, rid) == "running"  # the record waits for the lock; the final did not
            finally:
                locker.wait(30)
        wait_until(lambda: _status(c, rid) == "stopped", 30, "the record once the lock is gone")


@pytest.mark.parametrize("in_process", [True, False], ids=["thread", "driver-process"])
@pytest.mark.slow
def test_the_estop_stops_a_running_study_and_marks_it_stopped(tmp_path, in_process):
    launcher = lambda s: StudyLauncher(s.database_url, s.data_dir, "sequential", in_process=in_process)  # noqa: E731
    with _client(tmp_path, launcher) as c:
        sid = c.post("/api/studies", json=STUDY, headers=AUTH).json()["id"]
        wait_until(lambda: c.get(f"/api/studies/{sid}?rows=false").json()["progress"]["done"] >= 1, 300,
                   "the study's first run", step=0.05)
        r = c.post("/api/estop")
        assert r.status_code == 200 and r.json()["studies"] == [sid]

        def ended():
            st = c.get(f"/api/studies/{sid}?rows=false").json()
            return st["status"] != "running" and not st["driver"]["alive"]

        wait_until(ended, 60, "the study driver to stop", step=0.05)
        st = c.get(f"/api/studies/{sid}?rows=false").json()
        assert (st["status"], st["reason"]) == ("stopped", "e-stop"), st
        assert 1 <= st["progress"]["done"] < 6 and st["progress"]["failed"] == 0, st["progress"]
        # Posting the spec again resumes it: running again, the reason cleared.
        again = c.post("/api/studies", json=STUDY, headers=AUTH).json()
        assert again["id"] == sid and again["status"] == "running" and again["reason"] is None
        c.post("/api/estop")


def test_the_live_views_estop_stops_studies_too(tmp_path):
    from webui.run_control import RunControl

    launcher = lambda s: StudyLauncher(s.database_url, s.data_dir, "sequential", in_process=True)  # noqa: E731
    with _client(tmp_path, launcher) as c:
        st = c.app.state.rollrace
        control = RunControl(st.manager, TOKEN, 3.0, shown_track=lambda: None, followed_run=lambda: None,
                             on_started=lambda run: None, studies=st.studies)
        sid = c.post("/api/studies", json={**STUDY, "name": "live-view-estop"}, headers=AUTH).json()["id"]
        wait_until(lambda: c.get(f"/api/studies/{sid}?rows=false").json()["progress"]["done"] >= 1, 300,
                   "the study's first run", step=0.05)
        assert control.estop(None) == [] and control.stopped_studies == [sid]  # no token, no live run
        wait_until(lambda: c.get(f"/api/studies/{sid}?rows=false").json()["status"] == "stopped", 60,
                   "the study stopped by the live view's e-stop", step=0.05)
