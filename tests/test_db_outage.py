"""The database goes away mid-run and comes back: a real PostgreSQL server, stopped and started.

PostgreSQL: ROLLRACE_TEST_POSTGRES_URL, else postgresql+psycopg://postgres@127.0.0.1:5432/test
(skipped when it does not answer, or when pg_ctlcluster is not there). The server is always
started again in the teardown, and `pg_isready` must say so.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from machine_locks import stopping_postgresql
from support import wait_until
from sqlalchemy import text
from sqlalchemy.engine import make_url

from controller.raceline.files import raceline_to_dict
from server.db.engine import make_engine
from server.errors import Unavailable
from server.settings import Settings

pytestmark = pytest.mark.realtime

PG_DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
TERMINAL = ("completed", "stopped", "aborted", "failed")


def pg_ready() -> bool:
    return subprocess.run(["pg_isready", "-h", "127.0.0.1", "-p", "5432"], capture_output=True).returncode == 0


def pg_ctl(action: str) -> None:
    version = sorted(os.listdir("/etc/postgresql"))[0]
    subprocess.run(["pg_ctlcluster", "--skip-systemctl-redirect", version, "main", action], check=True,
                   capture_output=True, timeout=120)


@pytest.fixture
def pg_url():
    """A fresh schema on the test server; PostgreSQL is always running again afterwards. Nobody
    else uses the server meanwhile (tests/machine_locks.py: the suite runs in several processes)."""
    with stopping_postgresql():
        yield from _pg_url()


def _pg_url():
    base = os.environ.get("ROLLRACE_TEST_POSTGRES_URL") or PG_DEFAULT_URL
    if shutil.which("pg_ctlcluster") is None or not os.path.isdir("/etc/postgresql"):
        pytest.skip("no pg_ctlcluster: cannot stop and start PostgreSQL here")
    if not pg_ready():
        pytest.skip("PostgreSQL is not running at 127.0.0.1:5432")
    schema = f"rr_outage_{uuid.uuid4().hex[:12]}"
    admin = make_engine(base, connect_timeout_s=2)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
    finally:
        if not pg_ready():
            pg_ctl("start")
        wait_until(pg_ready, 60, "PostgreSQL to accept connections again", 0.2)
        assert pg_ready()
        admin.dispose()
        for _ in range(30):  # the restarted server may need a moment
            try:
                with make_engine(base, connect_timeout_s=2).begin() as conn:
                    conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
                break
            except Exception:  # noqa: BLE001
                time.sleep(0.5)


@pytest.fixture
def pg_store(pg_url, l_raceline):
    from server.db.store import Store

    store = Store(pg_url)
    track = store.create_track("L-track", TRACK)["id"]
    store.save_raceline(track, raceline_to_dict(l_raceline), l_raceline.lap_time_s)
    yield store, track
    store.close()


def test_postgresql_stopped_and_started_mid_run(pg_store, tmp_path):
    from server.services import RunManager

    store, track = pg_store
    m = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path)))
    try:
        a = m.start(track, "bicycle", True, 2, realtime=True)["id"]  # ~16 s on the wall clock
        b = m.start(track, "bicycle", False, 1)["id"]  # queued behind it
        wait_until(lambda: m.status(a).get("live", {}).get("phase") == "driving", 60, "the first run driving")
        threads = m.threads()
        health_seen = []
        pg_ctl("stop")
        try:
            assert not pg_ready()
            wait_until(lambda: m.health()["status"] == "degraded", 10, "health to say degraded")
            h = m.health()
            health_seen.append(h)
            assert "database" in h["reason"] and not h["db"]["ok"]
            with pytest.raises(Unavailable):  # no new run is accepted while nothing can record it
                m.start(track, "bicycle", True, 1)
            time.sleep(8.0)  # the first lap (~8 s) completes during the outage: it waits in the writer
            assert all(t.is_alive() for t in threads)
            assert b in m.active_ids() and a in m.active_ids()
            health_seen.append(m.health())
        finally:
            pg_ctl("start")
        wait_until(pg_ready, 60, "PostgreSQL back", 0.2)
        got_a = m.wait(a, 90)
        assert got_a["status"] == "completed", got_a["error"]
        assert [lp["lap"] for lp in store.get_laps(a)] == [1, 2]
        assert len(store.get_samples(a, lap=1, columns=["t"])["t"]) > 300
        got_b = m.wait(b, 90)  # the queued run starts once the database is back
        assert got_b["status"] == "completed", got_b["error"]
        assert all(t.is_alive() for t in threads), [t.name for t in threads if not t.is_alive()]
        assert all(x["status"] == "degraded" for x in health_seen)
        wait_until(lambda: m.health()["status"] == "ok", 10, "health to say ok again")
    finally:
        m.shutdown()


def test_two_managers_on_one_postgresql_do_not_abort_each_others_live_runs(pg_store, pg_url, tmp_path):
    from server.db.store import Store
    from server.services import RunManager

    store, track = pg_store
    m1 = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path), heartbeat_s=0.2))
    try:
        live = m1.start(track, "bicycle", True, 5, realtime=True)["id"]
        wait_until(lambda: store.get_run(live)["status"] == "running", 60, "the run to start")
        time.sleep(2.0)
        other = Store(pg_url)
        try:
            m2 = RunManager(other, Settings(max_concurrent_runs=1, data_dir=str(tmp_path), heartbeat_timeout_s=1.5))
            try:
                assert m2.aborted_stale == 0
                assert store.get_run(live)["status"] == "running"
            finally:
                m2.shutdown()
        finally:
            other.close()
    finally:
        m1.shutdown()
    assert store.get_run(live)["status"] == "stopped"


def test_heavy_reads_are_answered_503_at_the_gate_while_postgresql_is_away(pg_url, tmp_path):
    """With PostgreSQL stopped, a report or a comparison is refused before routing (503, Retry-After,
    the reason), not sent to a worker to fail there; once it is back they are served again."""
    from fastapi.testclient import TestClient

    from server.app import create_api

    url = pg_url.render_as_string(hide_password=False)
    token = "outage-token"
    with TestClient(create_api(Settings(database_url=url, operator_token=token, data_dir=str(tmp_path)))) as c:
        tid = next(t["id"] for t in c.get("/api/tracks").json() if t["name"] == "L-track")
        r = c.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "laps": 1},
                   headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 202, r.text
        rid = r.json()["id"]
        wait_until(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "completed", 180, "the run")
        assert c.get(f"/api/runs/{rid}/report.html").status_code == 200
        pg_ctl("stop")
        try:
            wait_until(lambda: c.get("/api/health").json()["status"] == "degraded", 10, "health to say degraded")
            for path in (f"/api/runs/{rid}/report.pdf", f"/api/runs/{rid}/delivery",
                         f"/api/compare?a={rid}&b={rid}"):
                got = c.get(path)
                assert got.status_code == 503, (path, got.status_code, got.text[:200])
                assert got.headers.get("Retry-After") and "database is unavailable" in got.json()["detail"], path
        finally:
            pg_ctl("start")
        wait_until(pg_ready, 60, "PostgreSQL back", 0.2)
        wait_until(lambda: c.get("/api/health").json()["status"] == "ok", 30, "health to say ok again")
        assert c.get(f"/api/runs/{rid}/report.pdf").status_code == 200
