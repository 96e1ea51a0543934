"""The server over HTTP, as a client uses it: tracks, raceline jobs, runs, live telemetry, reports."""

import csv
import io
import json
import math
import time

import httpx
import pytest
from support import api_client
from fastapi.testclient import TestClient

from server.app import create_api
from rollrace.bench.process import free_port, kill, start_server
from server.settings import Settings

TOKEN = "test-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SQUARE = {"name": "square", "width_m": 1.2, "segments": [[2.0, 0.0], [math.pi / 2 * 1.5, 1.5]] * 4}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=2)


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
    r = client.post("/api/tracks", json=dict(SQUARE, segments=[[2.0, 0.0], [math.pi / 2 * 1.2, 1.2]] * 4), headers=AUTH)
    assert r.status_code == 201, r.text
    tid = r.json()["id"]
    r = client.post(f"/api/tracks/{tid}/raceline", headers=AUTH)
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
    r = client.post("/api/tracks", json=dict(SQUARE, name="crud"), headers=AUTH)
    tid = r.json()["id"]
    assert client.get(f"/api/tracks/{tid}").json()["name"] == "crud"
    r = client.put(f"/api/tracks/{tid}", json=dict(SQUARE, name="crud2", width_m=1.0), headers=AUTH)
    assert r.status_code == 200 and r.json()["data"]["width_m"] == 1.0
    assert r.json()["id"] == tid and r.json()["new_version"] is False  # no runs: changed in place
    assert client.get(f"/api/tracks/{tid}/raceline").status_code == 404
    assert client.delete(f"/api/tracks/{tid}", headers=AUTH).status_code == 204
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


def test_a_runs_identified_delivery_next_to_the_papers(client, two_runs):
    """GET /api/runs/{id}/delivery: the bicycle plant (suspension roll) scales a_x and M_psi by
    the paper's 0.95 and 0.76, and the identification on the stored run gives them back."""
    _, runs = two_runs
    for rid in runs.values():
        _wait(client, f"/api/runs/{rid}", lambda r: r["status"] == "completed")
    on = client.get(f"/api/runs/{runs[True]}/delivery").json()
    assert on["paper"] == {"a_x": 0.95, "m_psi": 0.76, "m_theta": 1.05}
    for key in ("a_x", "m_psi"):
        x = on["inputs"][key]
        assert x["gain"] == pytest.approx(on["paper"][key], rel=0.05), (key, x)
        assert x["gain_ci"][0] <= x["gain"] <= x["gain_ci"][1]
        assert x["identifiable"] and x["why_not"] is None, (key, x)
    # the suspension-roll bicycle applies no M_theta: its fitted gain is said not to be identifiable, and why
    assert not on["inputs"]["m_theta"]["identifiable"] and "no roll joint" in on["inputs"]["m_theta"]["why_not"]
    off = client.get(f"/api/runs/{runs[False]}/delivery").json()
    assert off["inputs"]["m_theta"]["gain"] is None  # roll OFF commands no roll moment
    assert not off["inputs"]["m_theta"]["identifiable"]
    assert client.get("/api/runs/999999/delivery").status_code == 404


@pytest.mark.slow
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
    ("post", "/api/tracks", {"content": b'{"name": "x", "width_m": 1.1,', "headers": {"content-type": "application/json", **AUTH}}, 422, ""),
    ("post", "/api/tracks", {"json": {"name": "x", "width_m": "wide", "segments": [[1, 0]]}, "headers": AUTH}, 422, "width_m"),
    ("post", "/api/tracks", {"json": {"name": "x", "width_m": 1.1, "segments": [[2.0, 0.0]]}, "headers": AUTH}, 422, "not closed"),
    ("post", "/api/tracks", {"content": b'{"name": "x", "width_m": NaN, "points": [[0,0],[1,0],[1,1],[0,1]]}',
                             "headers": {"content-type": "application/json", **AUTH}}, 422, "width"),
    ("post", "/api/tracks", {"json": {"width_m": 1.1, "segments": [[1, 0]]}, "headers": AUTH}, 422, "name"),
    ("post", "/api/tracks", {"json": {"name": "nul\u0000", "width_m": 1.1, "segments": SQUARE["segments"]}, "headers": AUTH},
     422, "NUL"),
    ("post", "/api/tracks", {"json": {"name": "x", "description": "a\u0000b", "width_m": 1.1, "segments": SQUARE["segments"]},
                             "headers": AUTH}, 422, "NUL"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1, "notes": "a\u0000b"}, "headers": AUTH}, 422, "NUL"),
    ("post", "/api/runs", {"json": {"track_id": 1, "plant": "tank", "roll": True, "laps": 1}, "headers": AUTH}, 422, "tank"),
    ("post", "/api/runs", {"json": {"track_id": 99999, "plant": "bicycle", "laps": 1}, "headers": AUTH}, 404, "99999"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": "many"}, "headers": AUTH}, 422, "laps"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1}}, 401, "token"),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1}, "headers": {"Authorization": "Bearer wrong"}}, 401, "token"),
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
                    headers={"content-type": "application/json", **AUTH})
    assert r.status_code == 413 and "MB" in r.json()["detail"]
    pts = pts[:: 10**6 // 200_000]
    r = client.post("/api/tracks", json={"name": "big", "width_m": 1.1, "points": pts}, headers=AUTH)
    assert r.status_code == 422 and "points" in r.json()["detail"]


@pytest.mark.realtime
def test_stop_and_estop(client, two_runs):
    tid, _ = two_runs
    rid = client.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH).json()["id"]
    _wait(client, f"/api/runs/{rid}", lambda r: r["status"] == "running")
    t0 = time.monotonic()
    assert client.post(f"/api/runs/{rid}/stop", headers=AUTH).json()["status"] == "stopped"
    assert time.monotonic() - t0 < 30.0  # bounds a hang; the stop latency is `rollrace bench stop`
    ids = [client.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH).json()["id"]
           for _ in range(3)]  # two run, the third waits (max_concurrent_runs = 2)
    assert client.get(f"/api/runs/{ids[2]}").json()["status"] == "queued"
    stopped = client.post("/api/estop").json()["stopped"]  # no token: stopping is always allowed
    assert set(ids) <= set(stopped)
    for rid in ids:  # the answer waits for nothing: the records follow
        _wait(client, f"/api/runs/{rid}", lambda r: r["status"] == "stopped", timeout=30.0)


@pytest.mark.slow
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


# --- one rule per input: the run-input limits, served and applied -----------------------------

def test_limits_route_serves_the_table_the_uis_use(client):
    from controller.registry import lowlevel_choices
    from controller.run_inputs import limits
    from server.db.models import RUN_STATUSES
    from webui.run_control import LAPS_FIELD, V_MAX_FIELD

    body = client.get("/api/limits").json()
    assert body == json.loads(json.dumps({**limits(), **lowlevel_choices(), "run_statuses": list(RUN_STATUSES)}))
    assert body["laps"]["min"] == 1 and body["laps"]["max"] == 100
    assert body["v_max"]["min_exclusive"] == 0.3 and body["v_max"]["max"] == 6.0 and body["v_max"]["ui_min"] == 0.4
    # The Viser panel's fields are the same numbers (from Python, not from the route).
    assert (LAPS_FIELD["min"], LAPS_FIELD["max"]) == (body["laps"]["min"], body["laps"]["max"])
    assert (V_MAX_FIELD["min"], V_MAX_FIELD["max"], V_MAX_FIELD["step"]) == (
        body["v_max"]["ui_min"], body["v_max"]["max"], body["v_max"]["step"])
    assert body["run_statuses"] == ["queued", "running", "completed", "stopped", "aborted", "failed"]
    assert body["safety"]["dds.state_timeout_s"]["min"] == 0.05 and body["safety"]["dds.state_timeout_s"]["max"] == 1.0


@pytest.mark.parametrize("fields, message", [
    # The same words as `rollrace run --v-max 0.2` (test_cli.test_bad_input_is_one_line_and_exit_code_2).
    ({"v_max": 0.2}, "mpc.bounds.v_max (0.2) must exceed mpc.bounds.v_min (0.3)"),
    ({"v_max": 0.3}, "mpc.bounds.v_max (0.3) must exceed mpc.bounds.v_min (0.3)"),
    ({"vmax": 0.2}, "mpc.bounds.v_max (0.2) must exceed mpc.bounds.v_min (0.3)"),  # the deprecated spelling
    ({"v_max": 6.5}, "mpc.bounds.v_max (6.5) must be at most 6.0 m/s for a run"),
    ({"params": {"mpc": {"bounds": {"v_max": 9.0}}}}, "mpc.bounds.v_max (9.0) must be at most 6.0 m/s for a run"),
    ({"laps": 0}, "laps must be between 1 and 100, got 0"),
    ({"laps": 101}, "laps must be between 1 and 100, got 101"),
    ({"seed": -1}, "seed must be between 0 and 9223372036854775807, got -1"),
    ({"params": {"mpc": {"dt": 0}}}, "mpc.dt (0.0) must be positive"),
])
def test_run_inputs_are_refused_with_the_cli_words(client, fields, message):
    tid = next(t["id"] for t in client.get("/api/tracks").json() if "L-track" in t["name"])
    r = client.post("/api/runs", json={"track_id": tid, "laps": 1, **fields}, headers=AUTH)
    assert r.status_code == 422, r.text
    assert r.json()["detail"] == message


def test_runs_spell_the_speed_limit_v_max(client, two_runs):
    _, runs = two_runs
    run = client.get(f"/api/runs/{runs[True]}").json()
    assert run["v_max"] == 3.0 and "vmax" not in run
    listed = client.get("/api/runs").json()
    assert all("v_max" in r and "vmax" not in r for r in listed)


@pytest.mark.realtime
def test_a_run_cannot_override_link_safety_beyond_its_range(client):
    """controller.run_inputs.SAFETY_RANGES through the API: 422 naming the parameter and the range."""
    tid = next(t["id"] for t in client.get("/api/tracks").json() if "L-track" in t["name"])
    r = client.post("/api/runs", json={"track_id": tid, "plant": "go2w", "realtime": True, "laps": 1,
                                       "params": {"dds": {"state_timeout_s": 30}}}, headers=AUTH)
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith("dds.state_timeout_s (30.0) must be between 0.05 and 1.0 s for a run")


# ------------------------------------------------------------------ holes found by probing (issue 10)
def _l_track(client) -> int:
    return next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")


def test_a_chunked_body_over_the_limit_is_refused_and_nothing_stored(client):
    from server.app import MAX_BODY_BYTES

    head = b'{"name": "chunked", "width_m": 1.1, "segments": ' + json.dumps(SQUARE["segments"]).encode()
    sent = []

    def body():  # no Content-Length: Transfer-Encoding chunked
        yield head + b', "description": "'
        while sum(sent) < MAX_BODY_BYTES + 2 * 2**20:
            sent.append(2**20)
            yield b"x" * 2**20
        yield b'"}'

    r = client.post("/api/tracks", content=body(), headers={"content-type": "application/json", **AUTH})
    assert r.status_code == 413, r.text[:300]
    assert "MB" in r.json()["detail"]
    assert all(t["name"] != "chunked" for t in client.get("/api/tracks").json())
    # the same request, chunked but small, goes through
    r = client.post("/api/tracks", content=iter([head, b"}"]), headers={"content-type": "application/json", **AUTH})
    assert r.status_code == 201, r.text
    assert client.delete(f"/api/tracks/{r.json()['id']}", headers=AUTH).status_code == 204


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic abc"},
                                     {"Authorization": "Bearer t\u00f6ken".encode()},  # non-ASCII: 401, not 500
                                     {"Authorization": "Bearer \u20ac".encode()}])
def test_track_writes_need_the_operator_token(client, headers):
    tid = _l_track(client)
    before = client.get(f"/api/tracks/{tid}").json()
    attempts = [
        client.post("/api/tracks", json=dict(SQUARE, name="no-token"), headers=headers),
        client.put(f"/api/tracks/{tid}", json=dict(SQUARE, name="L-track"), headers=headers),
        client.delete(f"/api/tracks/{tid}", headers=headers),
        client.post(f"/api/tracks/{tid}/raceline", headers=headers),
    ]
    for r in attempts:
        assert r.status_code == 401, (r.request.method, r.request.url, r.text)
        assert "token" in r.json()["detail"]
    assert client.get(f"/api/tracks/{tid}").json() == before
    assert all(t["name"] != "no-token" for t in client.get("/api/tracks").json())
    assert client.get("/api/tracks").status_code == 200  # reads stay open


BIG = 2**63


@pytest.mark.parametrize("method, path, kwargs", [
    ("get", f"/api/tracks/{BIG}", {}),
    ("get", f"/api/tracks/{2**64 + 5}", {}),
    ("get", f"/api/tracks/{BIG}/raceline", {}),
    ("put", f"/api/tracks/{BIG}", {"json": dict(SQUARE, name="big-id"), "headers": AUTH}),
    ("delete", f"/api/tracks/{BIG}", {"headers": AUTH}),
    ("post", f"/api/tracks/{BIG}/raceline", {"headers": AUTH}),
    ("get", f"/api/runs/{BIG}", {}),
    ("get", f"/api/runs/{BIG}/laps", {}),
    ("get", f"/api/runs/{BIG}/samples", {}),
    ("get", f"/api/runs?track_id={BIG}", {}),
    ("get", f"/api/compare?a={BIG}&b=1", {}),
    ("get", f"/api/runs/{BIG}/report.csv", {}),
    ("post", f"/api/runs/{BIG}/stop", {"headers": AUTH}),
    ("post", "/api/runs", {"json": {"track_id": BIG, "laps": 1}, "headers": AUTH}),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1, "seed": BIG}, "headers": AUTH}),
    ("post", "/api/runs", {"json": {"track_id": 1, "laps": 1, "seed": 2**70}, "headers": AUTH}),
])
def test_ids_and_seeds_beyond_64_bits_are_a_4xx_not_500(client, method, path, kwargs):
    r = getattr(client, method)(path, **kwargs)
    assert r.status_code in (404, 422), (r.status_code, r.text)
    assert isinstance(r.json()["detail"], str)


def test_live_socket_for_a_run_beyond_64_bits_is_refused(client):
    with client.websocket_connect(f"/api/live/{BIG}") as ws:
        assert ws.receive_json()["type"] == "error"


def test_spline_points_near_the_float_limit_are_a_422(client):
    r = client.post("/api/tracks", json={"name": "far", "width_m": 1.0,
                                         "points": [[0, 0], [1e307, 0], [1e307, 1e307], [0, 1e307]]}, headers=AUTH)
    assert r.status_code == 422 and "out of range" in r.json()["detail"], r.text
    r = client.post("/api/tracks", json={"name": "far", "width_m": 1e307, "segments": SQUARE["segments"]}, headers=AUTH)
    assert r.status_code == 422 and "width_m" in r.json()["detail"], r.text


@pytest.mark.parametrize("params, name", [
    ({"plant": {"dt": 0}}, "plant.dt"),
    ({"plant": {"dt": -0.002}}, "plant.dt"),  # time running backwards
    ({"mpc": {"n": 0}}, "mpc.n"),
    ({"vehicle": {"g": 0}}, "vehicle.g"),
    ({"vehicle": {"m": 0}}, "vehicle.m"),
])
def test_physically_meaningless_run_parameters_are_a_422_naming_them(client, params, name):
    before = len(client.get("/api/runs").json())
    r = client.post("/api/runs", json={"track_id": _l_track(client), "laps": 1, "params": params}, headers=AUTH)
    assert r.status_code == 422, r.text
    assert name in r.json()["detail"]
    assert len(client.get("/api/runs").json()) == before  # refused before a run was created


def test_job_ids_do_not_restart_after_a_restart(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'jobs.db'}", operator_token=TOKEN,
                        data_dir=str(tmp_path))
    ids = []
    for _ in range(2):  # the same database, two server lifetimes
        with TestClient(create_api(settings)) as c:
            tid = c.get("/api/tracks").json()[0]["id"]
            r = c.post(f"/api/tracks/{tid}/raceline", headers=AUTH)
            assert r.status_code == 202, r.text
            ids.append(r.json()["job_id"])
            _wait(c, f"/api/jobs/{ids[-1]}", lambda j: j["status"] in ("done", "failed"))
    assert ids[0] != ids[1] and all(i.startswith("job-") for i in ids)
    with TestClient(create_api(settings)) as c:
        assert c.get(f"/api/jobs/{ids[0]}").status_code == 404  # another process's job is not this one's


def test_a_stored_raceline_of_another_track_is_neither_served_nor_used(client, two_runs):
    from controller.params import Params

    st = client.app.state.rollrace
    square = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "square")
    own = client.app.state.store.get_raceline(square)
    assert own is not None and "track_key" in own["data"]
    r = client.post("/api/tracks", json=dict(SQUARE, name="other square", width_m=1.0,
                                             segments=[[3.0, 0.0], [math.pi / 2 * 1.5, 1.5]] * 4), headers=AUTH)
    other = r.json()["id"]
    for data in (own["data"], {k: v for k, v in own["data"].items() if k != "track_key"}):  # keyed, and legacy
        client.app.state.store.save_raceline(other, data, own["lap_time_s"])
        r = client.get(f"/api/tracks/{other}/raceline")
        assert r.status_code == 409 and "does not fit" in r.json()["detail"], r.text
        assert st.jobs.racelines.stored(other, Params()) is None  # a run or job recomputes it
    legacy = {k: v for k, v in own["data"].items() if k != "track_key"}
    client.app.state.store.save_raceline(square, legacy, own["lap_time_s"])  # on its own track it fits (by geometry)
    assert client.get(f"/api/tracks/{square}/raceline").status_code == 200
    client.app.state.store.save_raceline(square, own["data"], own["lap_time_s"])
    assert client.delete(f"/api/tracks/{other}", headers=AUTH).status_code == 204


def test_a_live_socket_for_a_run_this_process_does_not_drive_closes_at_once(client):
    from starlette.websockets import WebSocketDisconnect

    st = client.app.state.rollrace
    run = client.app.state.store.create_run(_l_track(client), "bicycle", True, 1, None, 0, {}, "test")  # queued, no loop here
    try:
        assert run["id"] not in st.manager.active_ids()
        t0 = time.monotonic()
        with client.websocket_connect(f"/api/live/{run['id']}") as ws:
            msg = ws.receive_json()
            assert msg["type"] == "error" and msg["live"] is False and "another process" in msg["detail"]
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
        assert closed.value.code == 4409 and time.monotonic() - t0 < 5.0
    finally:
        client.app.state.store.set_run_status(run["id"], "aborted", error="test run, never driven")


def test_a_track_with_runs_is_immutable_an_edit_is_a_new_version(client, two_runs):
    """Last in this file: it adds 'L-track (v2)' (the others look the L-track up by name)."""
    from server.services.documents import run_document

    st = client.app.state.rollrace
    tid, runs = two_runs
    _wait(client, f"/api/runs/{runs[False]}", lambda r: r["status"] == "completed")
    old = client.get(f"/api/tracks/{tid}").json()
    docs = {rid: run_document(client.app.state.store, client.app.state.store.get_run(rid)) for rid in runs.values()}
    cmp = client.get(f"/api/compare?a={runs[True]}&b={runs[False]}").json()
    laps = {rid: client.get(f"/api/runs/{rid}/laps").json() for rid in runs.values()}

    edited = dict(old["data"], name=old["name"], width_m=old["data"]["width_m"] + 0.2)
    r = client.put(f"/api/tracks/{tid}", json=edited, headers=AUTH)
    assert r.status_code == 200, r.text
    new = r.json()
    assert new["new_version"] is True and new["id"] != tid and new["parent_id"] == tid
    assert new["version"] == old["version"] + 1 and new["name"] == "L-track (v2)"
    assert new["data"]["width_m"] == edited["width_m"]
    assert client.get(f"/api/tracks/{tid}").json() == old  # the run's track is untouched
    assert client.get(f"/api/tracks/{tid}/raceline").status_code == 200  # and keeps its raceline
    for rid in runs.values():
        run = client.get(f"/api/runs/{rid}").json()
        assert run["track_id"] == tid
        doc = run_document(client.app.state.store, client.app.state.store.get_run(rid))
        assert doc["meta"]["track_length_m"] == docs[rid]["meta"]["track_length_m"]
        assert doc["track"] == docs[rid]["track"]
        assert client.get(f"/api/runs/{rid}/laps").json() == laps[rid]
    assert client.get(f"/api/compare?a={runs[True]}&b={runs[False]}").json() == cmp
    # the new version has no runs: it changes in place; the old one still cannot be deleted
    r = client.put(f"/api/tracks/{new['id']}", json=dict(edited, name="L-track (v2)", width_m=1.0), headers=AUTH)
    assert r.status_code == 200 and r.json()["id"] == new["id"] and r.json()["new_version"] is False
    assert client.delete(f"/api/tracks/{tid}", headers=AUTH).status_code == 409
    assert client.delete(f"/api/tracks/{new['id']}", headers=AUTH).status_code == 204


@pytest.mark.realtime
def test_a_full_run_queue_answers_429(tmp_path):
    # One worker, at most one run waiting: the third request is refused, not queued forever.
    settings = Settings(database_url=f"sqlite:///{tmp_path}/q.db", operator_token=TOKEN, max_concurrent_runs=1,
                        max_queued_runs=1, data_dir=str(tmp_path))
    with TestClient(create_api(settings)) as c:
        tid = c.get("/api/tracks").json()[0]["id"]  # the seeded L-track
        body = {"track_id": tid, "laps": 50, "realtime": True}
        first = c.post("/api/runs", json=body, headers=AUTH).json()["id"]
        _wait(c, f"/api/runs/{first}", lambda r: r["status"] == "running")
        second = c.post("/api/runs", json=body, headers=AUTH)
        assert second.status_code == 202 and second.json()["status"] == "queued"
        third = c.post("/api/runs", json=body, headers=AUTH)
        assert third.status_code == 429, third.text
        assert "queue" in third.json()["detail"]
        assert len(c.get("/api/runs").json()) == 2  # the refused one was not recorded
        stopped = c.post("/api/estop", headers=AUTH).json()["stopped"]
        assert {first, second.json()["id"]} <= set(stopped)
