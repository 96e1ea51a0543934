"""server.services.heavy: reports, comparisons and deliveries in worker processes, with
admission (429 and Retry-After when full), terminated with the server."""

from __future__ import annotations

import asyncio
import os
import time

import pytest
from fastapi.testclient import TestClient
from support import finished_runs

from server.api.heavy_gate import REFUSAL_HOLD_S
from server.app import create_api
from server.services import heavy
from server.errors import TooBusy
from server.services.heavy import HeavyWork
from server.settings import Settings

TOKEN = "heavy-token"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"


@pytest.mark.slow
def test_jobs_run_in_worker_processes_and_close_terminates_them(tmp_path):
    work = HeavyWork(f"sqlite:///{tmp_path / 'h.db'}", workers=2, queue=0)
    from server.db.store import Store

    Store(work.database_url).close()  # migrated: the workers open it without migrating
    try:
        pids = {asyncio.run(work.run(heavy.worker_pid)) for _ in range(6)}
        assert os.getpid() not in pids and 1 <= len(pids) <= 2
        assert all(_alive(p) for p in pids)
        assert all(os.getpriority(os.PRIO_PROCESS, p) == os.getpriority(os.PRIO_PROCESS, 0) + heavy.WORKER_NICE
                   for p in pids)  # below the server on the CPU
    finally:
        work.close()
    assert not any(_alive(p) for p in pids)  # terminated, whatever they were doing


def test_a_database_in_memory_is_served_on_a_thread_of_the_server():
    work = HeavyWork("sqlite://", workers=1)
    assert work.in_process and asyncio.run(work.run(heavy.worker_pid)) == os.getpid()
    work.close()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("heavy")
    s = Settings(database_url=f"sqlite:///{tmp / 'api.db'}", operator_token=TOKEN, data_dir=str(tmp),
                 heavy_workers=1, heavy_queue=1)
    with TestClient(create_api(s)) as c:
        yield c


@pytest.mark.slow
def test_a_full_pool_answers_429_with_retry_after_and_then_serves(client):
    runs = finished_runs(client, plants=("bicycle",), headers={"Authorization": f"Bearer {TOKEN}"})
    a, b = runs[("bicycle", True)], runs[("bicycle", False)]
    work = client.app.state.rollrace.heavy
    assert work.capacity == 2
    for _ in range(work.capacity):  # every place taken, as by two renders in progress
        assert work.admit()
    assert not work.admit() and work.full()
    with pytest.raises(TooBusy):  # what gets past the gate is refused by the pool itself
        asyncio.run(work.run(heavy.worker_pid))
    try:
        for url in (f"/api/runs/{a}/report.pdf", f"/api/compare?a={a}&b={b}", f"/api/compare/report.html?a={a}&b={b}",
                    f"/api/runs/{a}/delivery"):
            t0 = time.monotonic()
            r = client.get(url)
            held = time.monotonic() - t0
            assert r.status_code == 429 and r.headers["Retry-After"] == "2", (url, r.status_code)
            assert "try again" in r.json()["detail"]
            # held before it is sent (a lower bound, which no load can break): a client retrying
            # at once asks four times a second, not thousands
            assert held >= REFUSAL_HOLD_S, (url, held)
    finally:
        for _ in range(work.capacity):
            work.release()
    r = client.get(f"/api/runs/{a}/report.pdf")
    assert r.status_code == 200 and r.content[:4] == b"%PDF"
    assert "nothing_to_compare" in client.get(f"/api/compare?a={a}&b={b}").json()
    assert client.get("/api/runs/999999/report.csv").status_code == 404  # a worker's NotFound, as the route's
    assert work._pool is not None  # the work ran in the pool (the database is a file)
