"""GET /api/compare/laps and a study's Parquet file (GET /api/studies/{id}/results.parquet) run in
the heavy-work pool (server.services.heavy) as the reports do: in a worker process, refused
with 429 + Retry-After while every place is taken, and the same answer as the server's own
process or the study driver gives. On a real study (sequential executor) of two runs."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient
from support import wait_until

from rollrace.study_launcher import StudyLauncher
from server.app import create_api
from server.services import heavy
from server.settings import Settings

TOKEN = "heavy-routes-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SPEC = {"name": "heavy-routes", "track": "L-track", "plants": ["bicycle"], "roll": ["on", "off"], "laps": 1,
        "seeds": [0], "axes": {"mpc.bounds.v_max": [3.0]}}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("heavy-routes")
    s = Settings(database_url=f"sqlite:///{tmp / 'api.db'}", operator_token=TOKEN, data_dir=str(tmp / "data"),
                 heavy_workers=1, heavy_queue=1)
    launcher = StudyLauncher(s.database_url, s.data_dir, "sequential", in_process=True)
    with TestClient(create_api(s, study_launcher=launcher)) as c:
        yield c


@pytest.fixture(scope="module")
def study(client):
    r = client.post("/api/studies", json=SPEC, headers=AUTH)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]

    def over():
        st = client.get(f"/api/studies/{sid}?rows=false").json()
        return st["status"] != "running" and not st["driver"]["alive"]

    wait_until(over, timeout=300, what=f"study {sid} to finish", step=0.2)
    st = client.get(f"/api/studies/{sid}").json()
    assert st["status"] == "completed" and len(st["rows"]) == 2
    return st


def _fresh_pool(client):
    """The pool closed (its workers terminated): the next heavy request starts it again, so a
    pool that exists afterwards was started by that request."""
    work = client.app.state.rollrace.heavy
    work.close()
    assert work._pool is None
    return work


def test_the_lap_comparison_is_computed_in_a_worker(client, study):
    on, off = sorted(r["run_id"] for r in study["rows"])
    work = _fresh_pool(client)
    r = client.get("/api/compare/laps", params={"laps": f"{on}:1,{off}:1"})
    assert r.status_code == 200, r.text
    assert work._pool is not None and work.in_flight == 0
    d = r.json()
    assert [l["key"] for l in d["laps"]] == [f"{on}:1", f"{off}:1"]
    assert [(x["run_id"], x["completed_laps"]) for x in d["runs"]] == [(on, 1), (off, 1)]
    # What the worker answered is what this process computes from the same database.
    here = heavy.laps_comparison(client.app.state.store, [on, off], [(on, 1), (off, 1)], None, "v",
                                 "abs(ltr)", 3, 500, 30)
    assert d == json.loads(json.dumps(here))
    r = client.get("/api/compare/laps", params={"laps": f"{on}:1,999999:1"})
    assert r.status_code == 404 and r.json()["detail"] == "run 999999 not found"  # the worker's, as before
    r = client.get("/api/compare/laps", params={"laps": f"{on}:1", "ref": f"{off}:1"})
    assert r.status_code == 422 and r.json()["detail"] == f"reference {off}:1 is not one of the picked laps"


def test_the_study_parquet_is_the_drivers_file_built_in_a_worker(client, study):
    sid = study["id"]
    work = _fresh_pool(client)
    r = client.get(f"/api/studies/{sid}/results.parquet")
    assert r.status_code == 200 and r.content[:4] == b"PAR1"
    assert work._pool is not None and work.in_flight == 0
    path = Path(study["driver"]["summary"]["parquet"])  # what the study's driver wrote at its end
    assert r.headers["content-disposition"] == f'attachment; filename="{path.name}"'
    got, written = pq.read_table(io.BytesIO(r.content)), pq.read_table(path)
    assert got.equals(written, check_metadata=True)
    assert sorted(got.column("run_id").to_pylist()) == sorted(row["run_id"] for row in study["rows"])
    assert got.column("mpc.bounds.v_max").to_pylist() == [3.0, 3.0]
    assert json.loads(got.schema.metadata[b"rollrace.study"]) == {"id": sid, "name": SPEC["name"]}
    r = client.get("/api/studies/999999/results.parquet")
    assert r.status_code == 404 and r.json()["detail"] == "no study 999999"


def test_both_answer_429_with_retry_after_while_the_pool_is_full(client, study):
    on, off = sorted(r["run_id"] for r in study["rows"])
    cached = {"runs": f"{on},{off}"}
    assert client.get("/api/compare/laps", params=cached).status_code == 200
    work = client.app.state.rollrace.heavy
    for _ in range(work.capacity):  # every place taken, as by renders in progress
        assert work.admit()
    try:
        for url, params in (("/api/compare/laps", {"runs": f"{on},{off}", "channel": "deg(theta)"}),
                            (f"/api/studies/{study['id']}/results.parquet", None)):
            r = client.get(url, params=params)
            assert r.status_code == 429 and r.headers["Retry-After"] == "2", (url, r.status_code)
            assert "try again" in r.json()["detail"]
        # A lap comparison the read cache holds needs no worker: it is answered from memory.
        assert client.get("/api/compare/laps", params=cached).status_code == 200
    finally:
        for _ in range(work.capacity):
            work.release()
    assert client.get("/api/compare/laps", params={"runs": f"{on},{off}", "channel": "deg(theta)"}).status_code == 200
    assert client.get(f"/api/studies/{study['id']}/results.parquet").status_code == 200
