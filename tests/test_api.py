"""The server over HTTP, as a client uses it: tracks, raceline jobs, runs, live telemetry, reports."""

import csv
import io
import json
import math
import time

import httpx
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.process import free_port, kill, start_server
from server.settings import Settings

TOKEN = "test-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SQUARE = {"name": "square", "width_m": 1.2, "segments": [[2.0, 0.0], [math.pi / 2 * 1.5, 1.5]] * 4}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    db = tmp_path_factory.mktemp("db") / "api.db"
    settings = Settings(database_url=f"sqlite:///{db}", operator_token=TOKEN, max_concurrent_runs=2,
                        data_dir=str(db.parent))
    with TestClient(create_app(settings)) as c:
        yield c


def _wait(client, path, done, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        body = client.get(path).json()
        if done(body):
            return body
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting on {path}: {body}")


@pytest.fixture(scope="module")
def two_runs(client):
    """A new track and its raceline through the job API; 2-lap roll ON and OFF runs on it."""
    r = client.post("/api/tracks", json=dict(SQUARE, segments=[[2.0, 0.0], [math.pi / 2 * 1.2, 1.2]] * 4))
    assert r.status_code == 201, r.text
    tid = r.json()["id"]
    r = client.post(f"/api/tracks/{tid}/raceline")
    assert r.status_code == 202
    job = _wait(client, f"/api/jobs/{r.json()['job_id']}", lambda j: j["status"] in ("done", "failed"))
    assert job["status"] == "done" and job["progress"] == 1.0, job
    # The runs go round the L-track, whose corners give matched |a_y| bins for compare.
    tid = next(t["id"] for t in client.get("/api/tracks").json() if "L-track" in t["name"])
    runs = {}
    for roll in (True, False):
        r = client.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": roll, "laps": 2}, headers=AUTH)
        assert r.status_code == 202, r.text
        runs[roll] = r.json()["id"]
    return tid, runs


def test_health_reports_the_database(client):
    body = client.get("/api/health").json()
    assert body["status"] == "ok" and body["db"]["dialect"] == "sqlite"


def test_the_l_track_is_loaded_on_first_run(client):
    names = [t["name"] for t in client.get("/api/tracks").json()]
    assert any("L-track" in n for n in names)


def test_track_crud(client):
    r = client.post("/api/tracks", json=dict(SQUARE, name="crud"))
    tid = r.json()["id"]
    assert client.get(f"/api/tracks/{tid}").json()["name"] == "crud"
    r = client.put(f"/api/tracks/{tid}", json=dict(SQUARE, name="crud2", width_m=1.0))
    assert r.status_code == 200 and r.json()["data"]["width_m"] == 1.0
    assert client.get(f"/api/tracks/{tid}/raceline").status_code == 404
    assert client.delete(f"/api/tracks/{tid}").status_code == 204
    assert client.get(f"/api/tracks/{tid}").status_code == 404


def test_raceline_of_the_new_track(client, two_runs):
    tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "square")
    rl = client.get(f"/api/tracks/{tid}/raceline").json()
    assert rl["lap_time_s"] > 0 and len(rl["s"]) == len(rl["v"]) == len(rl["x"]) > 50
    assert max(rl["v"]) <= 3.0 + 1e-3


def test_runs_follow_live_then_laps_samples_and_filters(client, two_runs):
    tid, runs = two_runs
    with client.websocket_connect(f"/api/live/{runs[True]}") as ws:
        kinds, samples = [], 0
        while True:
            msg = ws.receive_json()
            kinds.append(msg["type"])
            samples += msg["type"] == "sample"
            if msg["type"] == "final":
                break
    assert msg["status"] == "completed"
    # samples arrived live (unless the run finished before we connected, then only the final)
    run = _wait(client, f"/api/runs/{runs[False]}", lambda r: r["status"] in ("completed", "failed", "aborted"))
    assert run["status"] == "completed"
    for rid in runs.values():
        laps = client.get(f"/api/runs/{rid}/laps").json()
        assert [lp["lap"] for lp in laps] == [1, 2]
        s = client.get(f"/api/runs/{rid}/samples").json()
        assert len(s["t"]) == len(s["ltr"]) > 200
        lap1 = client.get(f"/api/runs/{rid}/samples?lap=1").json()
        assert set(lap1["lap"]) == {1}
        assert lap1["t"][-1] - lap1["t"][0] == pytest.approx(laps[0]["time_s"], abs=0.05)
    on = client.get(f"/api/runs?track_id={tid}&roll=true").json()
    assert [r["id"] for r in on] == [runs[True]]
    assert all(r["status"] == "completed" for r in client.get("/api/runs?status=completed").json())


def test_compare_and_every_report_format(client, two_runs):
    _, runs = two_runs
    a, b = runs[True], runs[False]
    _wait(client, f"/api/runs/{b}", lambda r: r["status"] == "completed")
    cmp = client.get(f"/api/compare?a={a}&b={b}").json()
    m = cmp["metrics"]["mean_lap_time_s"]
    assert m["delta_pct"] == pytest.approx(100 * (m["a"] - m["b"]) / m["b"])
    assert cmp["ltr_reduction_max_pct"] > 30
    n_samples = len(client.get(f"/api/runs/{a}/samples").json()["t"])

    r = client.get(f"/api/runs/{a}/report.csv")
    rows = list(csv.reader(io.StringIO(r.text)))
    assert r.status_code == 200 and len(rows) == n_samples + 1 and "ltr" in rows[0]
    import pyarrow.parquet as pq
    table = pq.read_table(io.BytesIO(client.get(f"/api/runs/{a}/report.parquet").content))
    assert table.num_rows == n_samples
    from pypdf import PdfReader
    for path in (f"/api/runs/{a}/report.pdf", f"/api/compare/report.pdf?a={a}&b={b}"):
        r = client.get(path)
        assert r.headers["content-type"] == "application/pdf"
        text = "".join(p.extract_text() for p in PdfReader(io.BytesIO(r.content)).pages)
        assert "Mean lap time" in text
    html = client.get(f"/api/compare/report.html?a={a}&b={b}").text
    assert "Mean lap time" in html and "<table" in html and "https://" not in html
    assert f"{m['a']:.2f}" in html and f"{m['b']:.2f}" in html
    assert "<svg" in client.get(f"/api/runs/{a}/report.html").text
    rrd = client.get(f"/api/runs/{a}/report.rrd")
    assert rrd.status_code == 200 and len(rrd.content) > 1000
    assert client.get(f"/api/runs/{a}/report.docx").status_code == 404


@pytest.mark.parametrize("method, path, kwargs, status, needle", [
    ("post", "/api/tracks", {"content": b'{"name": "x", "width_m": 1.1,', "headers": {"content-type": "application/json"}}, 422, ""),
    ("post", "/api/tracks", {"json": {"name": "x", "width_m": "wide", "segments": [[1, 0]]}}, 422, "width_m"),
    ("post", "/api/tracks", {"json": {"name": "x", "width_m": 1.1, "segments": [[2.0, 0.0]]}}, 422, "not closed"),
    ("post", "/api/tracks", {"content": b'{"name": "x", "width_m": NaN, "points": [[0,0],[1,0],[1,1],[0,1]]}',
                             "headers": {"content-type": "application/json"}}, 422, "width"),
    ("post", "/api/tracks", {"json": {"width_m": 1.1, "segments": [[1, 0]]}}, 422, "name"),
    ("post", "/api/runs", {"json": {"track_id": 1, "plant": "tank", "roll": True, "laps": 1}, "headers": AUTH}, 422, "tank"),
    ("post", "/api/runs", {"json": {"track_id": 99999, "plant": "bicycle", "laps": 1}, "headers": AUTH}, 404, "99999"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": "many"}, "headers": AUTH}, 422, "laps"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1}}, 401, "token"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1}, "headers": {"Authorization": "Bearer wrong"}}, 401, "token"),
    ("post", "/api/estop", {}, 401, "token"),
    ("post", "/api/runs/1/stop", {"headers": {"Authorization": "Basic abc"}}, 401, "token"),
    ("get", "/api/runs/99999", {}, 404, "99999"),
    ("get", "/api/runs/abc", {}, 422, "run_id"),
    ("get", "/api/tracks/99999/raceline", {}, 404, "99999"),
    ("get", "/api/jobs/nope", {}, 404, "nope"),
    ("get", "/api/compare?a=99998&b=99999", {}, 404, "not found"),
    ("get", "/api/runs?status=flying", {}, 422, "status"),
])
def test_bad_input_gets_a_clear_4xx(client, method, path, kwargs, status, needle):
    r = getattr(client, method)(path, **kwargs)
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and needle in detail
    assert len(r.content) < 2000


def test_huge_track_bodies_are_refused_not_crashed(client):
    pts = [[math.cos(2 * math.pi * k / 10**6) * 50, math.sin(2 * math.pi * k / 10**6) * 50] for k in range(10**6)]
    r = client.post("/api/tracks", content=json.dumps({"name": "huge", "width_m": 1.1, "points": pts}),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and "MB" in r.json()["detail"]
    pts = pts[:: 10**6 // 200_000]
    r = client.post("/api/tracks", json={"name": "big", "width_m": 1.1, "points": pts})
    assert r.status_code == 422 and "points" in r.json()["detail"]


def test_stop_and_estop(client, two_runs):
    tid, _ = two_runs
    rid = client.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH).json()["id"]
    _wait(client, f"/api/runs/{rid}", lambda r: r["status"] == "running")
    t0 = time.monotonic()
    assert client.post(f"/api/runs/{rid}/stop", headers=AUTH).json()["status"] == "stopped"
    assert time.monotonic() - t0 < 1.0
    ids = [client.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH).json()["id"]
           for _ in range(3)]  # two run, the third waits (max_concurrent_runs = 2)
    assert client.get(f"/api/runs/{ids[2]}").json()["status"] == "queued"
    stopped = client.post("/api/estop", headers=AUTH).json()["stopped"]
    assert set(ids) <= set(stopped)
    for rid in ids:
        assert client.get(f"/api/runs/{rid}").json()["status"] == "stopped"


def test_sigkill_during_a_run_keeps_its_completed_laps(tmp_path):
    db, port = tmp_path / "kill.db", free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(f"sqlite:///{db}", port, TOKEN)
    try:
        tid = httpx.get(f"{base}/api/tracks").json()[0]["id"]
        rid = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 100}, headers=AUTH, timeout=30).json()["id"]
        t0 = time.monotonic()
        while len(httpx.get(f"{base}/api/runs/{rid}/laps").json()) < 2:
            assert time.monotonic() - t0 < 120, "no laps committed"
            time.sleep(0.05)
        kill(proc)
        proc = start_server(f"sqlite:///{db}", port, TOKEN)
        run = httpx.get(f"{base}/api/runs/{rid}").json()
        assert run["status"] == "aborted"
        laps = httpx.get(f"{base}/api/runs/{rid}/laps").json()
        assert len(laps) >= 2 and [lp["lap"] for lp in laps] == list(range(1, len(laps) + 1))
        samples = httpx.get(f"{base}/api/runs/{rid}/samples?lap=1").json()
        assert samples["t"] and set(samples["lap"]) == {1}
    finally:
        kill(proc)
