"""The hot reads' cache (server.api.read_cache): a read after any write of this server sees the
write, repeated reads are served from memory, and a zero age turns it off. Real SQLite, the real
app over TestClient."""

from __future__ import annotations

import pytest
from support import api_client
from test_store import make_run, synthetic_lap

TOKEN = "read-cache-token"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=1)


def test_a_write_is_seen_by_the_next_read_and_repeats_are_hits(client):
    st = client.app.state.rollrace
    cache, store = st.read_cache, client.app.state.store
    tid = store.get_track_by_name("L-track")["id"]
    run = make_run(store, tid)
    url = f"/api/runs/{run['id']}/laps"
    assert client.get(url).json() == []
    hits = cache.hits
    assert client.get(url).json() == [] and cache.hits == hits + 1  # nothing written: from memory
    g, rg = store.generation, store.run_generation(run["id"])
    other = make_run(store, tid)
    store.add_lap(other["id"], *synthetic_lap(1, wheel_loads=False))  # another run's lap: ours stays cached
    hits = cache.hits
    assert client.get(url).json() == [] and cache.hits == hits + 1
    store.add_lap(run["id"], *synthetic_lap(1, wheel_loads=False))
    assert store.generation > g and store.run_generation(run["id"]) > rg
    laps = client.get(url).json()
    assert [lap["lap"] for lap in laps] == [1]  # the write, at once
    samples = client.get(f"/api/runs/{run['id']}/samples?lap=1").json()
    assert len(samples["t"]) == len(synthetic_lap(1, wheel_loads=False)[1]["t"])
    listed = client.get("/api/runs").json()
    assert run["id"] in [r["id"] for r in listed]
    store.set_run_notes(run["id"], "seen")
    assert next(r for r in client.get("/api/runs").json() if r["id"] == run["id"])["notes"] == "seen"
    store.set_run_status(run["id"], "completed")
    assert store.delete_run(run["id"]) and client.get(url).status_code == 404
    # an unknown run is still a 404, never cached as a body
    assert client.get("/api/runs/999999/laps").status_code == 404
    assert client.get("/api/runs/999999/laps").status_code == 404


def test_a_zero_age_reads_the_database_every_time(client):
    from server.api.read_cache import ReadCache

    st = client.app.state.rollrace
    saved = st.read_cache
    st.read_cache = ReadCache(max_age_s=0.0)
    try:
        tid = client.app.state.store.get_track_by_name("L-track")["id"]
        run = make_run(client.app.state.store, tid)
        for _ in range(3):
            assert client.get(f"/api/runs/{run['id']}/laps").json() == []
        assert st.read_cache.hits == 0 and st.read_cache.misses == 3
    finally:
        st.read_cache = saved


def test_a_heartbeat_leaves_the_cached_reads_alone_and_a_status_change_does_not(client):
    st = client.app.state.rollrace
    store = client.app.state.store
    run = make_run(store, store.get_track_by_name("L-track")["id"])
    store.set_run_status(run["id"], "running")
    g = store.generation
    store.heartbeat([run["id"]])  # heartbeat_at is in no response
    assert store.generation == g
    store.set_run_status(run["id"], "completed")
    assert store.generation > g
    assert next(r for r in client.get("/api/runs").json() if r["id"] == run["id"])["status"] == "completed"


def test_repeats_are_answered_before_routing_with_the_routes_own_headers(client):
    """FastReads: the second and later reads of a current entry never reach the route; they
    carry the headers the route sent (a runs page's X-Total-Count), and a write sends the next
    read to the route again."""
    st = client.app.state.rollrace
    cache, store = st.read_cache, client.app.state.store
    run = make_run(store, store.get_track_by_name("L-track")["id"])
    url = "/api/runs?limit=2"
    first = client.get(url)
    fast = cache.fast_hits
    again = client.get(url)
    assert cache.fast_hits == fast + 1
    assert again.content == first.content and again.headers["x-total-count"] == first.headers["x-total-count"]
    assert again.headers["content-type"] == "application/json"
    store.set_run_notes(run["id"], "after")
    fresh = client.get(url)
    assert cache.fast_hits == fast + 1  # the write: routed, queried anew
    assert next(r for r in fresh.json() if r["id"] == run["id"])["notes"] == "after"
    # A 404 is never kept, so never answered early.
    fast = cache.fast_hits
    for _ in range(2):
        assert client.get("/api/runs/999998/laps").status_code == 404
    assert cache.fast_hits == fast
