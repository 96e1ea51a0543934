"""POST/GET /api/studies against a real SQLite database, with studies that really run.

The launcher is rollrace's own (`rollrace.study_launcher`) with the "sequential" executor: the
study's real code (prepare, run_study, every point driven and stored) without Ray. In-process
(a thread) for most tests; one test starts the driver process as `rollrace serve` does.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from support import wait_until

from rollrace.study_launcher import StudyLauncher
from server.app import create_api
from server.settings import Settings

TOKEN = "study-api-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SPEC = {"name": "api-small", "track": "L-track", "plants": ["bicycle"], "roll": ["on", "off"], "laps": 1,
        "seeds": [0]}
TOML = 'name = "api-small"\ntrack = "L-track"\nplants = ["bicycle"]\nroll = ["on", "off"]\nlaps = 1\nseeds = [0]\n'


def _client(tmp, launcher_of=None):
    settings = Settings(database_url=f"sqlite:///{tmp / 'api.db'}", operator_token=TOKEN, data_dir=str(tmp / "data"))
    launcher = launcher_of(settings) if launcher_of else None
    return TestClient(create_api(settings, study_launcher=launcher))


def _sequential(in_process):
    return lambda s: StudyLauncher(s.database_url, s.data_dir, "sequential", in_process=in_process)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with _client(tmp_path_factory.mktemp("studies"), _sequential(True)) as c:
        yield c


def _finished(client, sid):
    def over():  # the study marked, and its driver gone (it marks the study before it exits)
        st = client.get(f"/api/studies/{sid}?rows=false").json()
        return st["status"] != "running" and not st["driver"]["alive"]

    wait_until(over, timeout=300, what=f"study {sid} to finish", step=0.2)
    return client.get(f"/api/studies/{sid}").json()


@pytest.fixture(scope="module")
def small_study(client):
    r = client.post("/api/studies", json=SPEC, headers=AUTH)
    assert r.status_code == 202, r.text
    return _finished(client, r.json()["id"])


def test_starting_a_study_needs_the_operator_token(client):
    for headers in ({}, {"Authorization": "Bearer wrong"}):
        r = client.post("/api/studies", json=SPEC, headers=headers)
        assert r.status_code == 401 and "operator token" in r.json()["detail"]
    assert client.get("/api/studies").status_code == 200  # reads need none


def test_a_small_study_runs_every_point_and_reads_back(client, small_study):
    st = small_study
    assert st["status"] == "completed" and st["n_points"] == 2
    assert st["progress"] == {"total": 2, "done": 2, "failed": 0, "remaining": 0, "by_status": {"completed": 2}}
    assert st["spec"]["track"]["name"] == "L-track" and st["axes"] == []
    assert st["driver"]["alive"] is False and st["driver"]["exit_code"] == 0
    rows = st["rows"]
    assert sorted(r["roll"] for r in rows) == [False, True]
    assert all(r["plant"] == "bicycle" and r["status"] == "completed" and r["mean_lap_time_s"] > 0 for r in rows)
    assert set(st["metrics"]) <= set(rows[0])
    for r in rows:  # each row is a stored run of the lap database, linked to its study
        run = client.get(f"/api/runs/{r['run_id']}").json()
        assert run["roll"] == r["roll"] and len(client.get(f"/api/runs/{r['run_id']}/laps").json()) == 1
    light = client.get(f"/api/studies/{st['id']}?rows=false").json()
    assert "rows" not in light and light["progress"] == st["progress"]
    listed = client.get("/api/studies").json()
    assert any(s["id"] == st["id"] and s["progress"]["done"] == 2 for s in listed["items"])


def test_the_same_spec_as_toml_resumes_and_redoes_nothing(client, small_study):
    r = client.post("/api/studies", content=TOML, headers={**AUTH, "Content-Type": "application/toml"})
    assert r.status_code == 202, r.text
    assert r.json()["id"] == small_study["id"]
    again = _finished(client, small_study["id"])
    assert again["status"] == "completed" and again["driver"]["summary"]["ran"] == 0
    assert [r["run_id"] for r in again["rows"]] == [r["run_id"] for r in small_study["rows"]]
    # The same name with another spec is another study: refused, not merged.
    r = client.post("/api/studies", json={**SPEC, "seeds": [1]}, headers=AUTH)
    assert r.status_code == 409 and "another spec" in r.json()["detail"]


@pytest.mark.parametrize("body, ctype, needle", [
    ({**SPEC, "axes": {"mpc.bounds.nope": [1.0]}}, "json", "unknown parameter 'mpc.bounds.nope'"),
    ({**SPEC, "axes": {"mpc.bounds.v_max": [3.0, 9.0]}}, "json", "at most"),
    ({**SPEC, "plants": ["tricycle"]}, "json", "unknown plant"),
    ({**SPEC, "vmax": 3.0}, "json", "unknown key(s) vmax"),
    ({**SPEC, "track": 999}, "json", "no such stored track"),
    ({**SPEC, "track": "../server/app.py"}, "json", "neither a stored track"),
    ({**SPEC, "track": "/etc/hostname"}, "json", "neither a stored track"),
    ({k: v for k, v in SPEC.items() if k != "track"}, "json", "'track'"),
    ({**SPEC, "description": None}, "json", "TOML cannot hold"),
    ([1, 2], "json", "must be a JSON object"),
    ("{not json", "json", "not valid JSON"),
    ('name = "x"\ntrack = ', "toml", "not valid TOML"),
    # each was a 500 (MemoryError listing 10**18 seeds; RecursionError in the parsers)
    ({**SPEC, "seeds": {"count": 10**18}}, "json", "seeds.count 1000000000000000000 makes more than"),
    ('{"a":' * 100_000 + "1" + "}" * 100_000, "json", "nested too deep"),
    ("a = " + "[" * 10_000 + "]" * 10_000, "toml", "nested too deep"),
])
def test_bad_specs_are_a_422_with_one_line(client, body, ctype, needle):
    import json

    text = body if isinstance(body, str) else json.dumps(body)
    kind = "application/json" if ctype == "json" else "application/toml"
    r = client.post("/api/studies", content=text, headers={**AUTH, "Content-Type": kind})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert needle in detail and "\n" not in detail, detail


def test_a_refused_spec_writes_no_file(client):
    specs = client.app.state.rollrace.studies.dir / "specs"
    before = set(specs.glob("*")) if specs.exists() else set()
    r = client.post("/api/studies", json={**SPEC, "name": "a\x00b"}, headers=AUTH)  # refused by the launch
    assert r.status_code == 422 and "NUL" in r.json()["detail"], r.text
    assert (set(specs.glob("*")) if specs.exists() else set()) == before


def test_names_with_one_slug_get_a_parquet_file_each(client):
    paths = {}
    for name in ("..", "\u00e9\u540d\u524d"):  # both slug to "study": they shared study.parquet
        r = client.post("/api/studies", json={**SPEC, "name": name, "roll": ["on"]}, headers=AUTH)
        assert r.status_code == 202, r.text
        done = _finished(client, r.json()["id"])
        assert done["status"] == "completed", done
        paths[done["id"]] = Path(done["driver"]["summary"]["parquet"])
    assert [p.name for p in paths.values()] == [f"study-{sid}-study.parquet" for sid in paths]
    assert all(p.is_file() for p in paths.values())


def test_the_readme_spec_with_its_relative_track_path_is_accepted_as_a_file_under_tracks(client):
    # studies/example.toml's track ("../tracks/l_track.json") resolves under tracks/; a bad
    # axis still refuses it, so nothing runs here.
    r = client.post("/api/studies", json={**SPEC, "name": "readme", "track": "../tracks/l_track.json",
                                          "axes": {"mpc.bounds.v_max": [9.0]}}, headers=AUTH)
    assert r.status_code == 422 and "v_max" in r.json()["detail"], r.text


def test_unknown_studies_are_404_and_bad_ids_422(client):
    r = client.get("/api/studies/987654")
    assert r.status_code == 404 and r.json()["detail"] == "no study 987654"
    assert client.get(f"/api/studies/{2**64}").status_code == 422
    assert client.get("/api/studies?limit=0").status_code == 422
    assert client.get("/api/studies?offset=-1").status_code == 422


def test_the_list_is_paginated_newest_first(client, small_study):
    from server.db.studies import StudyStore

    store = client.app.state.store
    for i in range(3):
        StudyStore(store).open_study(f"page-{i}", {"name": f"page-{i}", "axes": {}}, 4)
    everything = client.get("/api/studies?limit=500").json()
    ids = [s["id"] for s in everything["items"]]
    assert everything["total"] == len(ids) >= 4 and ids == sorted(ids, reverse=True)
    first = client.get("/api/studies?limit=2").json()
    second = client.get("/api/studies?limit=2&offset=2").json()
    assert (first["limit"], first["offset"], second["offset"]) == (2, 0, 2)
    assert [s["id"] for s in first["items"] + second["items"]] == ids[:4]
    empty = next(s for s in everything["items"] if s["name"] == "page-0")
    assert empty["progress"] == {"total": 4, "done": 0, "failed": 0, "remaining": 4, "by_status": {}}
    assert client.get("/api/studies").json()["limit"] == 50  # the default page


def test_without_a_launcher_or_without_ray_starting_a_study_is_a_503(tmp_path, monkeypatch):
    with _client(tmp_path / "none") as c:
        r = c.post("/api/studies", json=SPEC, headers=AUTH)
        assert r.status_code == 503 and "cannot start studies" in r.json()["detail"]
        assert c.get("/api/studies").json()["total"] == 0  # reads work without one
    monkeypatch.setitem(sys.modules, "ray", None)  # what an environment without Ray looks like to find_spec
    ray_launcher = lambda s: StudyLauncher(s.database_url, s.data_dir, "ray")  # noqa: E731
    with _client(tmp_path / "noray", ray_launcher) as c:
        r = c.post("/api/studies", json=SPEC, headers=AUTH)
        assert r.status_code == 503 and "Ray is not installed" in r.json()["detail"]
        assert c.get("/api/studies").json()["total"] == 0  # refused before the study was opened


def test_the_servers_launcher_runs_the_study_in_a_driver_process(tmp_path):
    with _client(tmp_path, _sequential(False)) as c:
        r = c.post("/api/studies", json={**SPEC, "name": "in-a-process", "roll": ["on"],
                                          "axes": {"mpc.bounds.v_max": [2.5, 3.0]}}, headers=AUTH)
        assert r.status_code == 202, r.text
        st = _finished(c, r.json()["id"])
        assert st["status"] == "completed" and st["progress"]["done"] == 2, st["driver"]
        assert st["driver"]["mode"] == "process" and st["driver"]["exit_code"] == 0
        assert sorted(row["mpc.bounds.v_max"] for row in st["rows"]) == [2.5, 3.0]
        assert st["driver"]["summary"]["parquet_rows"] == 2


@pytest.mark.slow
def test_stopping_the_server_interrupts_its_driver_and_the_same_spec_resumes(tmp_path):
    spec = {**SPEC, "name": "interrupted", "roll": ["on"], "seeds": [0, 1, 2],
            "axes": {"mpc.bounds.v_max": [2.5, 3.0]}, "params": {"plant": {"mocap_noise_std": 0.001}}}
    with _client(tmp_path, _sequential(False)) as c:
        r = c.post("/api/studies", json=spec, headers=AUTH)
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        wait_until(lambda: c.get(f"/api/studies/{sid}?rows=false").json()["progress"]["done"] >= 1, timeout=300,
                   what="the first run", step=0.05)
    # The server stopped: its driver got SIGINT, the study is marked and keeps what it stored.
    with _client(tmp_path, _sequential(False)) as c:
        st = c.get(f"/api/studies/{sid}").json()
        assert st["status"] == "incomplete" and 1 <= st["progress"]["done"] < 6, st["progress"]
        assert st["driver"] is None  # this server did not start it
        kept = {r["run_id"] for r in st["rows"]}
        assert c.post("/api/studies", json=spec, headers=AUTH).json()["id"] == sid
        done = _finished(c, sid)
        assert done["status"] == "completed" and done["progress"]["done"] == 6
        assert done["driver"]["summary"]["skipped"] == len(kept)  # nothing run twice
        assert kept <= {r["run_id"] for r in done["rows"]} and len({r["point"] for r in done["rows"]}) == 6


def test_the_app_builds_without_importing_ray(tmp_path):
    import subprocess

    code = ("import sys; from fastapi.testclient import TestClient; from rollrace.app import create_app; "
            "from server.settings import Settings; "
            f"app = create_app(Settings(database_url='sqlite:///{tmp_path / 'x.db'}', data_dir='{tmp_path}', "
            "operator_token='t'), live_view=False)\n"
            "with TestClient(app) as c: assert c.get('/api/studies').status_code == 200\n"
            "assert 'ray' not in sys.modules, 'ray was imported'")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


@pytest.mark.ray
def test_the_default_launcher_runs_a_posted_study_on_ray_in_a_loopback_namespace(tmp_path):
    """The server's default (ROLLRACE_STUDY_EXECUTOR=ray): the driver process starts a local
    Ray, which listens on every interface, so only inside a namespace that has loopback alone."""
    from support import loopback_namespace_missing, run_in_loopback_namespace

    why = loopback_namespace_missing()
    if why:
        pytest.skip(why)
    data = run_in_loopback_namespace("study_api_ray.py", tmp_path)
    assert data["post"][0] == 202, data["post"]
    st = data["study"]
    assert st["status"] == "completed" and st["progress"]["done"] == 2, (st["progress"], st["driver"], data["log"])
    assert st["driver"]["executor"] == "ray" and st["driver"]["exit_code"] == 0
    assert sorted(r["mpc.bounds.v_max"] for r in st["rows"]) == [2.5, 3.0]
