"""Runs as data an operator manages, through the real app (TestClient): notes and tags edited
after a run, a finished run deleted with its laps and samples (a live one refused), the runs
list in pages with tag filters, and the read cache never serving what was deleted. The API
cases run on SQLite and on PostgreSQL (skipped, saying why, when no server answers: see
test_store.py's pg_base_url)."""

from __future__ import annotations

import json

import pytest
from sqlalchemy import func, select

from support import wait_until
from test_store import make_run, pg_base_url, pg_schema, synthetic_lap  # noqa: F401 - pg_base_url is a fixture

TOKEN = "runs-manage-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _client(database_url: str, data_dir):
    from fastapi.testclient import TestClient

    from server.app import create_api
    from server.settings import Settings

    settings = Settings(database_url=database_url, operator_token=TOKEN, max_concurrent_runs=1, data_dir=str(data_dir))
    return TestClient(create_api(settings))


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def client(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs_manage")
    if request.param == "sqlite":
        with _client(f"sqlite:///{tmp / 'api.db'}", tmp) as c:
            yield c
        return
    with pg_schema(request.getfixturevalue("pg_base_url"), "rr_manage") as url, _client(url, tmp) as c:
        yield c


def _store(client):
    return client.app.state.store


def _finished(store, n: int = 1, **kw) -> list[int]:
    """n completed runs on the L-track, stored directly (nothing to simulate for a label)."""
    tid = store.get_track_by_name("L-track")["id"]
    ids = []
    for _ in range(n):
        rid = make_run(store, tid, **kw)["id"]
        store.set_run_status(rid, "completed")
        ids.append(rid)
    return ids


def _one_line(r) -> str:
    detail = r.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail and "Traceback" not in detail, detail
    return detail


# --------------------------------------------------------------------------- notes and tags
def test_notes_and_tags_are_edited_after_the_run(client):
    rid, other = _finished(_store(client), 2)
    url = f"/api/runs/{rid}"
    # Writes need the operator token, as the other writes do.
    assert client.patch(url, json={"notes": "x"}).status_code == 401
    assert client.patch(url, json={"notes": "x"}, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert client.patch("/api/runs/999999", json={"notes": "x"}, headers=AUTH).status_code == 404

    r = client.patch(url, json={"notes": "gusty, new tyres", "tags": ["tyres:new", "wind", "wind", "A-1.2_b"]},
                     headers=AUTH)
    assert r.status_code == 200, r.text
    assert r.json()["notes"] == "gusty, new tyres" and r.json()["tags"] == ["A-1.2_b", "tyres:new", "wind"]
    got = client.get(url).json()
    assert got["notes"] == "gusty, new tyres" and got["tags"] == ["A-1.2_b", "tyres:new", "wind"]
    listed = {x["id"]: x for x in client.get("/api/runs").json()}
    assert listed[rid]["tags"] == ["A-1.2_b", "tyres:new", "wind"] and listed[other]["tags"] == []

    # Only what is given changes: notes alone keep the tags, tags alone keep the notes.
    assert client.patch(url, json={"notes": "calm"}, headers=AUTH).json()["tags"] == ["A-1.2_b", "tyres:new", "wind"]
    r = client.patch(url, json={"tags": ["wind"]}, headers=AUTH).json()
    assert r["tags"] == ["wind"] and r["notes"] == "calm"
    assert client.patch(url, json={"tags": []}, headers=AUTH).json()["tags"] == []
    assert client.get(url).json()["tags"] == []


@pytest.mark.parametrize("body, fragment", [
    ({"tags": ["x" * 41]}, "longer than 40"),
    ({"tags": [f"t{i}" for i in range(21)]}, "at most 20 tags"),
    ({"tags": ["two words"]}, "letters, digits"),
    ({"tags": ["roll/on"]}, "letters, digits"),
    ({"tags": ["bäd"]}, "letters, digits"),
    ({"tags": [""]}, "empty"),
    ({"tags": "wind"}, "tags"),
    ({"tags": [3]}, "tags"),
    ({"notes": "a\u0000b"}, "NUL"),
    ({"notes": "n" * 2001}, "notes"),
    ({}, "nothing to change"),
    ({"title": "x"}, "title"),
])
def test_bad_edits_are_one_line_422s_and_change_nothing(client, body, fragment):
    rid = _finished(_store(client))[0]
    client.patch(f"/api/runs/{rid}", json={"notes": "kept", "tags": ["kept"]}, headers=AUTH)
    r = client.patch(f"/api/runs/{rid}", json=body, headers=AUTH)
    assert r.status_code == 422 and fragment in _one_line(r), r.text
    got = client.get(f"/api/runs/{rid}").json()
    assert got["notes"] == "kept" and got["tags"] == ["kept"]


# --------------------------------------------------------------------------- delete
def test_a_finished_run_is_deleted_with_its_laps_samples_and_tags(client):
    from server.db.models import Lap, RunTag, Sample

    store = _store(client)
    tid = store.get_track_by_name("L-track")["id"]
    rid = make_run(store, tid)["id"]
    store.set_run_status(rid, "running")
    for lap in (1, 2):
        store.add_lap(rid, *synthetic_lap(lap, wheel_loads=False))
    store.set_run_status(rid, "completed")
    keep = _finished(store)[0]
    client.patch(f"/api/runs/{rid}", json={"tags": ["doomed"]}, headers=AUTH)
    client.patch(f"/api/runs/{keep}", json={"tags": ["doomed"]}, headers=AUTH)

    def rows(model) -> int:
        with store.engine.connect() as conn:
            return conn.execute(select(func.count()).select_from(model).where(model.run_id == rid)).scalar_one()

    assert rows(Lap) == 2 and rows(Sample) > 0 and rows(RunTag) == 1
    assert client.delete(f"/api/runs/{rid}").status_code == 401
    assert client.delete(f"/api/runs/{rid}", headers={"Authorization": "Bearer nope"}).status_code == 401
    total = int(client.get("/api/runs").headers["X-Total-Count"])
    r = client.delete(f"/api/runs/{rid}", headers=AUTH)
    assert r.status_code == 200 and r.json() == {"deleted": rid}
    assert rows(Lap) == 0 and rows(Sample) == 0 and rows(RunTag) == 0
    for path in ("", "/laps", "/samples"):
        assert client.get(f"/api/runs/{rid}{path}").status_code == 404
    assert int(client.get("/api/runs").headers["X-Total-Count"]) == total - 1
    assert [x["id"] for x in client.get("/api/runs?tag=doomed").json()] == [keep]
    r = client.delete(f"/api/runs/{rid}", headers=AUTH)
    assert r.status_code == 404 and str(rid) in _one_line(r)


def test_a_run_stopped_before_it_drove_has_no_report_in_any_format_and_says_why(client):
    store = _store(client)
    rid = make_run(store, store.get_track_by_name("L-track")["id"])["id"]
    store.set_run_status(rid, "stopped", error="stopped while queued")
    try:
        for fmt in ("pdf", "html", "csv", "parquet", "rrd"):  # each was a 500 ("no 'samples' columns")
            r = client.get(f"/api/runs/{rid}/report.{fmt}")
            assert r.status_code == 409 and f"run {rid} has no samples (stopped" in _one_line(r), (fmt, r.text)
    finally:
        assert client.delete(f"/api/runs/{rid}", headers=AUTH).status_code == 200


def test_a_run_left_queued_or_running_is_not_deleted(client):
    # A run the database has as queued or running (another server's, say): 409, kept.
    store = _store(client)
    tid = store.get_track_by_name("L-track")["id"]
    queued = make_run(store, tid)["id"]
    running = make_run(store, tid)["id"]
    store.set_run_status(running, "running")
    for rid in (queued, running):
        r = client.delete(f"/api/runs/{rid}", headers=AUTH)
        assert r.status_code == 409 and "stop it first" in _one_line(r), r.text
        assert client.get(f"/api/runs/{rid}").status_code == 200


# --------------------------------------------------------------------------- pages and filters
def test_the_list_comes_in_pages_with_tag_filters(client):
    store = _store(client)
    existing = int(client.get("/api/runs").headers["X-Total-Count"])
    on = _finished(store, 4, roll=True)
    off = _finished(store, 3, roll=False)
    for rid in on[:3]:
        client.patch(f"/api/runs/{rid}", json={"tags": ["wind", "tyres:new"]}, headers=AUTH)
    client.patch(f"/api/runs/{off[0]}", json={"tags": ["wind"]}, headers=AUTH)
    total = existing + 7

    # Newest first, all of them in pages that add up; the default page is 50.
    everything = [x["id"] for x in client.get("/api/runs?limit=500").json()]
    assert len(everything) == total and everything[:7] == [*reversed(off), *reversed(on)]
    r = client.get("/api/runs")
    assert len(r.json()) == min(50, total) and r.headers["X-Total-Count"] == str(total)
    seen, url = [], "/api/runs?limit=3"
    while url:
        r = client.get(url)
        assert r.status_code == 200 and r.headers["X-Total-Count"] == str(total)
        seen += [x["id"] for x in r.json()]
        link = r.headers.get("Link")
        assert (link is None) == (len(seen) == total), (link, len(seen))
        url = link[1:link.index(">")] if link else None
        assert link is None or link.endswith('>; rel="next"')
    assert seen == everything
    r = client.get(f"/api/runs?limit=3&offset={total}")
    assert r.json() == [] and "Link" not in r.headers

    # Tags: every one given must be there (repeatable), with the other filters.
    def ids(query: str) -> tuple[list[int], str]:
        r = client.get(f"/api/runs?{query}")
        assert r.status_code == 200, r.text
        return [x["id"] for x in r.json()], r.headers["X-Total-Count"]

    assert ids("tag=wind") == ([off[0], *reversed(on[:3])], "4")
    assert ids("tag=wind&tag=tyres:new") == ([*reversed(on[:3])], "3")
    assert ids("tag=tyres:new&tag=wind&roll=false") == ([], "0")
    assert ids("tag=wind&roll=false") == ([off[0]], "1")
    assert ids("tag=wind&limit=2&offset=1") == ([on[2], on[1]], "4")
    r = client.get("/api/runs?tag=wind&limit=2")
    assert r.headers["Link"] == '</api/runs?tag=wind&limit=2&offset=2>; rel="next"'
    assert ids("tag=nobody") == ([], "0")
    assert ids("status=completed&limit=1")[1] == str(sum(1 for x in client.get("/api/runs?limit=500").json()
                                                          if x["status"] == "completed"))


@pytest.mark.parametrize("query, fragment", [
    ("limit=501", "limit"), ("limit=0", "limit"), ("offset=-1", "offset"), ("limit=many", "limit"),
    ("tag=two%20words", "letters, digits"), (f"tag={'x' * 41}", "longer than 40"), ("status=flying", "status"),
    # past 2^63 SQLite's driver overflowed (a 500); 1000 tags nested past the database's limit (a 503)
    ("offset=9223372036854775808", "offset"), ("offset=2147483648", "less than or equal to 2147483647"),
    ("offset=1e20", "offset"), ("&".join(f"tag=t{i}" for i in range(1000)), "at most 20 tags"),
    ("&".join(f"tag=t{i}" for i in range(21)), "got 21"),
])
def test_bad_list_queries_are_one_line_422s(client, query, fragment):
    r = client.get(f"/api/runs?{query}")
    assert r.status_code == 422 and fragment in _one_line(r), r.text


def test_twenty_tags_and_the_last_offset_are_still_a_list(client):
    r = client.get("/api/runs?" + "&".join(["tag=t0"] * 1000 + [f"tag=t{i}" for i in range(20)]))
    assert r.status_code == 200 and r.json() == []  # repeats count once: 20 tags
    r = client.get("/api/runs?offset=2147483647")
    assert r.status_code == 200 and r.json() == [] and int(r.headers["X-Total-Count"]) >= 0
    r = client.get("/api/studies?offset=9223372036854775808")
    assert r.status_code == 422 and "offset" in _one_line(r), r.text
    assert client.get("/api/studies?offset=2147483647").json()["items"] == []


# --------------------------------------------------------------------------- the read cache
def test_the_read_cache_never_serves_a_deleted_or_retagged_run(client):
    st = client.app.state.rollrace
    cache, store = st.read_cache, client.app.state.store
    tid = store.get_track_by_name("L-track")["id"]
    rid = make_run(store, tid)["id"]
    store.set_run_status(rid, "running")
    store.add_lap(rid, *synthetic_lap(1, wheel_loads=False))
    store.set_run_status(rid, "completed")
    client.patch(f"/api/runs/{rid}", json={"tags": ["cached"]}, headers=AUTH)
    urls = ["/api/runs", "/api/runs?tag=cached", f"/api/runs/{rid}/laps", f"/api/runs/{rid}/samples"]
    for url in urls:  # twice each: the second from memory
        client.get(url)
        hits = cache.hits
        assert client.get(url).status_code == 200 and cache.hits > hits, url
    assert rid in [x["id"] for x in client.get("/api/runs?tag=cached").json()]

    client.patch(f"/api/runs/{rid}", json={"tags": ["recached"]}, headers=AUTH)
    assert client.get("/api/runs?tag=cached").json() == []
    assert client.get("/api/runs?tag=cached").headers["X-Total-Count"] == "0"
    assert next(x for x in client.get("/api/runs").json() if x["id"] == rid)["tags"] == ["recached"]

    assert client.delete(f"/api/runs/{rid}", headers=AUTH).status_code == 200
    assert rid not in [x["id"] for x in client.get("/api/runs").json()]
    assert client.get("/api/runs?tag=recached").json() == []
    assert client.get(f"/api/runs/{rid}/laps").status_code == 404
    assert client.get(f"/api/runs/{rid}/samples").status_code == 404


# --------------------------------------------------------------------------- a live run, a real one
@pytest.mark.realtime
def test_a_live_run_is_refused_until_it_has_ended(client):
    if _store(client).dialect != "sqlite":
        pytest.skip("one real run is enough: the rule is the API's, the same on both backends")
    tid = _store(client).get_track_by_name("L-track")["id"]
    r = client.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "laps": 50, "realtime": True},
                    headers=AUTH)
    assert r.status_code == 202, r.text
    rid = r.json()["id"]
    r = client.delete(f"/api/runs/{rid}", headers=AUTH)  # queued or already running: live either way
    assert r.status_code == 409 and "stop it first" in _one_line(r), r.text
    wait_until(lambda: client.get(f"/api/runs/{rid}").json()["status"] == "running", timeout=60, what="the run to drive",
               step=0.05)
    r = client.delete(f"/api/runs/{rid}", headers=AUTH)
    assert r.status_code == 409 and f"run {rid} is running; stop it first" in _one_line(r), r.text
    # Notes and tags of a live run may change (a remark while it drives).
    assert client.patch(f"/api/runs/{rid}", json={"tags": ["live"]}, headers=AUTH).json()["tags"] == ["live"]
    client.post(f"/api/runs/{rid}/stop", headers=AUTH)
    wait_until(lambda: client.get(f"/api/runs/{rid}").json()["status"] == "stopped"
               and rid not in client.app.state.rollrace.manager.processes(), timeout=60, what="the run to end",
               step=0.05)
    assert client.delete(f"/api/runs/{rid}", headers=AUTH).status_code == 200
    assert client.get(f"/api/runs/{rid}").status_code == 404


# --------------------------------------------------------------------------- the response size
def test_response_size_of_103_runs_before_and_after_paging(client, capsys):
    """Printed, not asserted: how much smaller the dashboard's first read got. Runs carry the
    full parameters and a summary, as a real run does."""
    from controller.params import Params, to_dict

    store = _store(client)
    if store.dialect != "sqlite":
        pytest.skip("measured once, on SQLite")
    existing = int(client.get("/api/runs").headers["X-Total-Count"])
    params = json.loads(json.dumps(to_dict(Params())))
    summary = {"mean_lap_time_s": 7.61, "fastest_lap_s": 7.55, "slowest_lap_s": 7.7, "mean_speed_mps": 1.62,
               "peak_speed_mps": 2.2, "mean_lateral_accel_mps2": 1.1, "peak_lateral_accel_mps2": 2.9,
               "mean_abs_cte_m": 0.02, "peak_abs_cte_m": 0.08, "mean_abs_ltr": 0.21, "peak_abs_ltr": 0.55,
               "completed_laps": 3}
    tid = store.get_track_by_name("L-track")["id"]
    for i in range(103 - existing):
        rid = make_run(store, tid, params=params, roll=i % 2 == 0)["id"]
        store.set_run_status(rid, "completed", summary=summary)
    everything = client.get("/api/runs?limit=500")
    first_page = client.get("/api/runs")
    assert everything.headers["X-Total-Count"] == first_page.headers["X-Total-Count"] == "103"
    assert len(everything.json()) == 103 and len(first_page.json()) == 50
    with capsys.disabled():
        print(f"\nGET /api/runs, 103 runs: all of them (before) {len(everything.content) / 1e6:.3f} MB, "
              f"the default first page of 50 (after) {len(first_page.content) / 1e6:.3f} MB")
