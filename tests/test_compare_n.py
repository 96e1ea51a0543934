"""GET /api/compare/laps (any laps of any runs against one reference lap) and what GET
/api/compare gained for its page (nothing to compare, events, unstable |LTR| bins, track
edges), on real runs: roll ON and OFF on the L-track, a run on a longer version of it, and a
run stopped before its first lap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import api_client, finished_runs, wait_until

pytestmark = pytest.mark.realtime

TOKEN = "compare-n-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=2)


@pytest.fixture(scope="module")
def runs(client):
    """2-lap runs roll ON and OFF (bicycle, fourwheel) on the L-track; a 1-lap bicycle run on a
    version of it scaled by 1.1 (longer); a realtime run stopped before it completed a lap."""
    out = finished_runs(client, plants=("bicycle", "fourwheel"), laps=2, headers=AUTH)
    track = next(t for t in client.get("/api/tracks").json() if t["name"] == "L-track")
    data = dict(track["data"], segments=[[l * 1.1, r * 1.1] for l, r in track["data"]["segments"]])
    r = client.put(f"/api/tracks/{track['id']}", json={"name": "L-track", **data}, headers=AUTH)
    assert r.status_code == 200 and r.json()["new_version"], r.text
    long_tid = r.json()["id"]
    rid = client.post("/api/runs", json={"track_id": long_tid, "plant": "bicycle", "laps": 1}, headers=AUTH).json()["id"]
    wait_until(lambda: client.get(f"/api/runs/{rid}").json()["status"] == "completed", timeout=300, step=0.1,
               what="the run on the longer track")
    out["long"] = rid
    rid = client.post("/api/runs", json={"track_id": track["id"], "plant": "bicycle", "laps": 5, "realtime": True},
                      headers=AUTH).json()["id"]
    wait_until(lambda: (client.get(f"/api/runs/{rid}").json().get("live") or {}).get("sim_time_s", 0) > 2.0,
               timeout=60, what="the realtime run to drive 2 s", step=0.1)
    assert client.post(f"/api/runs/{rid}/stop", headers=AUTH).json()["status"] == "stopped"
    out["no_lap"] = rid
    return out


def _laps(client, **params):
    r = client.get("/api/compare/laps", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def test_three_laps_of_two_runs_against_the_fastest(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    d = _laps(client, laps=f"{on}:1,{on}:2,{off}:1")
    assert [l["key"] for l in d["laps"]] == [f"{on}:1", f"{on}:2", f"{off}:1"]
    stored = {(rid, l["lap"]): l["time_s"] for rid in (on, off) for l in client.get(f"/api/runs/{rid}/laps").json()}
    for l in d["laps"]:  # re-segmented as compare does: the stored lap times
        assert l["time_s"] == pytest.approx(stored[(l["run_id"], l["lap"])], abs=1e-3)
    fastest = min(d["laps"], key=lambda l: l["time_s"])
    assert d["ref"]["key"] == fastest["key"] and fastest["is_ref"] and sum(l["is_ref"] for l in d["laps"]) == 1
    assert not d["normalised"] and d["note"] is None
    assert d["s_m"][0] == 0 and d["s_m"][-1] == pytest.approx(d["ref_length_m"], abs=1e-3) == pytest.approx(17.461, abs=1e-3)
    n = len(d["s_m"])
    for l in d["laps"]:
        assert len(l["t"]) == len(l["dt"]) == len(l["value"]) == len(l["x"]) == n
        assert l["dt"][0] == 0 and l["dt"][-1] == pytest.approx(l["time_s"] - fastest["time_s"], abs=1e-3)
        assert l["delta_s"] == pytest.approx(l["time_s"] - fastest["time_s"], abs=1e-9)
        assert np.all(np.diff(l["t"]) >= 0), "time in lap goes backwards"
        assert sum(l["sectors_s"]) == pytest.approx(l["time_s"], abs=1e-9) and all(s > 0 for s in l["sectors_s"])
        assert 0.2 < min(l["value"]) and max(l["value"]) < 4.0  # speed [m/s] of a bicycle run at v_max 3
    assert all(v == 0 for v in fastest["dt"])
    # The roll OFF lap is slower, and the lap rows carry the lap metrics of the laps table.
    assert d["laps"][2]["delta_s"] > 0.2 and 0 < d["laps"][2]["mean_abs_ltr"] < d["laps"][2]["peak_abs_ltr"]
    # Each run is listed with all its laps; the track with both edges and its start pose.
    assert [(r["run_id"], r["completed_laps"]) for r in d["runs"]] == [(on, 2), (off, 2)]
    (outline,) = d["tracks"].values()
    left, right = np.array(outline["left"]), np.array(outline["right"])
    assert np.linalg.norm(left[0] - right[0]) == pytest.approx(1.1, abs=1e-3)
    assert outline["start"][:2] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_the_reference_is_any_picked_lap(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    d = _laps(client, laps=f"{on}:1,{on}:2,{off}:1", ref=f"{off}:1")
    assert d["ref"] == {"run_id": off, "lap": 1, "key": f"{off}:1", "time_s": d["laps"][2]["time_s"]}
    assert d["laps"][2]["is_ref"] and all(v == 0 for v in d["laps"][2]["dt"])
    assert d["laps"][0]["dt"][-1] < 0 and d["laps"][1]["dt"][-1] < 0  # roll ON laps gain on it
    r = client.get("/api/compare/laps", params={"laps": f"{on}:1", "ref": f"{off}:1"})
    assert r.status_code == 422 and r.json()["detail"] == f"reference {off}:1 is not one of the picked laps"


def test_no_laps_given_picks_the_fastest_of_each_run(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    d = _laps(client, runs=f"{on},{off}")
    fast = {r["run_id"]: r["fastest_lap"] for r in d["runs"]}
    assert [l["key"] for l in d["laps"]] == [f"{on}:{fast[on]}", f"{off}:{fast[off]}"]


def test_theoretical_best_is_the_sum_of_the_best_sectors(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    d = _laps(client, laps=f"{on}:1,{on}:2,{off}:1,{off}:2", sectors=4)
    picked, *per_run = d["best"]
    assert picked["scope"] == "picked" and [b["run_id"] for b in per_run] == [on, off]
    secs = np.array([l["sectors_s"] for l in d["laps"]])
    assert secs.shape == (4, 4)
    assert [s["time_s"] for s in picked["sectors"]] == pytest.approx(secs.min(axis=0).tolist(), abs=1e-12)
    assert picked["total_s"] == pytest.approx(secs.min(axis=0).sum(), abs=1e-9)
    assert picked["total_s"] <= min(l["time_s"] for l in d["laps"]) + 1e-9
    by_key = {l["key"]: l for l in d["laps"]}
    for j, s in enumerate(picked["sectors"]):  # the lap that gave each sector is named, and gave it
        assert by_key[f"{s['run_id']}:{s['lap']}"]["sectors_s"][j] == pytest.approx(s["time_s"], abs=1e-12)
    t = np.array(picked["t"])
    assert t[0] == 0 and t[-1] == pytest.approx(picked["total_s"], abs=1e-4) and np.all(np.diff(t) >= -1e-4)
    assert picked["dt"][-1] == pytest.approx(picked["total_s"] - d["ref"]["time_s"], abs=1e-3)
    for b in per_run:  # a run's best: its own laps only
        assert {s["run_id"] for s in b["sectors"]} == {b["run_id"]} and b["laps_used"] == 2
        own = secs[[i for i, l in enumerate(d["laps"]) if l["run_id"] == b["run_id"]]]
        assert b["total_s"] == pytest.approx(own.min(axis=0).sum(), abs=1e-9)


def test_channel_math_is_plotted_like_a_channel(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    laps = f"{on}:1,{off}:1"
    v = _laps(client, laps=laps, channel="v")
    e = _laps(client, laps=laps, channel="v**2 / 9.81")
    # Evaluated on the samples, then resampled at distance: v**2 of the samples, not of the
    # resampled v (the same within the curvature of v**2 between two samples).
    for lv, le in zip(v["laps"], e["laps"]):
        np.testing.assert_allclose(le["value"], np.square(lv["value"]) / 9.81, rtol=2e-3)
    th = _laps(client, laps=laps, channel="theta")
    deg = _laps(client, laps=laps, channel="deg(theta)")
    np.testing.assert_allclose(deg["laps"][0]["value"], np.degrees(th["laps"][0]["value"]), rtol=1e-9)
    assert max(abs(x) for x in deg["laps"][0]["value"]) > 1.0  # roll ON leans by degrees, not radians
    assert e["channel"] == "v**2 / 9.81"


@pytest.mark.parametrize("channel, needle", [
    ("__import__('os').system('true')", "only the functions"),
    ("v.real", "attribute access is not allowed"),
    ("speed * 2", "unknown channel 'speed'"),
    ("v +", "bad syntax"),
    ("v" + " + v" * 60, "too long"),
    ("2 ** 2 ** 99", "too large"),
])
def test_a_bad_expression_is_a_one_line_422(client, runs, channel, needle):
    on = runs[("bicycle", True)]
    r = client.get("/api/compare/laps", params={"laps": f"{on}:1", "channel": channel})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert needle in detail and "\n" not in detail and "Traceback" not in detail, detail


def test_a_bad_histogram_expression_names_its_field(client, runs):
    r = client.get("/api/compare/laps", params={"laps": f"{runs[('bicycle', True)]}:1", "hist": "abs(roll)"})
    assert r.status_code == 422 and r.json()["detail"].startswith("hist 'abs(roll)': unknown channel 'roll'"), r.text


def test_histograms_share_bins_and_sum_to_one(client, runs):
    on, off = runs[("fourwheel", True)], runs[("fourwheel", False)]
    d = _laps(client, laps=f"{on}:1,{off}:1", hist="abs(ltr)", bins=20)
    h = d["hist"]
    assert h["expr"] == "abs(ltr)" and len(h["edges"]) == 21 and h["edges"][0] >= 0
    assert [r["run_id"] for r in h["runs"]] == [on, off]
    mids = (np.array(h["edges"][1:]) + np.array(h["edges"][:-1])) / 2
    means = {}
    for r in h["runs"]:
        assert len(r["share"]) == 20 and sum(r["share"]) == pytest.approx(1.0) and r["n"] > 100
        means[r["run_id"]] = float(np.dot(mids, r["share"]))
    # Each run's samples of its completed laps: roll ON loads its wheels more evenly.
    assert means[on] < means[off]
    samples = client.get(f"/api/runs/{on}/samples").json()
    laps = client.get(f"/api/runs/{on}/laps").json()
    done = {l["lap"] for l in laps}
    in_laps = [abs(x) for x, k in zip(samples["ltr"], samples["lap"]) if k in done]
    assert abs(h["runs"][0]["n"] - len(in_laps)) <= 2 * len(laps)  # the same samples, give or take the lap edges
    deg = _laps(client, laps=f"{on}:1", hist="deg(theta)")["hist"]
    assert deg["expr"] == "deg(theta)" and deg["edges"][0] < 0 < deg["edges"][-1]


def test_another_track_version_is_normalised_to_the_reference_length(client, runs):
    on, long_run = runs[("bicycle", True)], runs["long"]
    d = _laps(client, laps=f"{on}:1,{long_run}:1", ref=f"{on}:1")
    lengths = {l["run_id"]: l["length_m"] for l in d["laps"]}
    assert lengths[long_run] == pytest.approx(1.1 * lengths[on], rel=1e-3)
    assert d["normalised"] and "normalised to the reference lap's length" in d["note"]
    assert f"{lengths[on]:.2f} m" in d["note"]
    assert d["s_m"][-1] == pytest.approx(lengths[on], abs=1e-3)
    versions = sorted((t["name"], t["version"]) for t in d["tracks"].values())
    assert [v for _, v in versions] == [1, 2]
    long_lap = d["laps"][1]
    assert long_lap["track_version"] == 2 and long_lap["dt"][-1] == pytest.approx(long_lap["delta_s"], abs=1e-3)
    # The longer lap's x, y follow its own (larger) track: further from the origin.
    assert max(np.hypot(long_lap["x"], long_lap["y"])) > 1.05 * max(np.hypot(d["laps"][0]["x"], d["laps"][0]["y"]))


def test_repeated_reads_come_from_the_cache(client, runs):
    on, off = runs[("bicycle", True)], runs[("bicycle", False)]
    cache = client.app.state.rollrace.read_cache
    params = {"laps": f"{on}:2,{off}:2", "channel": "abs(ltr) * 100"}
    first = client.get("/api/compare/laps", params=params)
    hits = cache.hits
    second = client.get("/api/compare/laps", params=params)
    assert second.content == first.content and cache.hits == hits + 1


@pytest.mark.parametrize("params, status, needle", [
    ({"laps": "x"}, 422, "is not RUN:LAP"),
    ({"laps": "1:0"}, 422, "is not RUN:LAP"),
    ({}, 422, "no runs to compare"),
    ({"laps": "99999:1"}, 404, "run 99999 not found"),
    ({"laps": "1:1", "sectors": "1"}, 422, "sectors"),
    ({"laps": "1:1", "ref": "1:1,2:1"}, 422, "ref: one lap"),
])
def test_bad_picks_are_clear_4xx(client, runs, params, status, needle):
    r = client.get("/api/compare/laps", params=params)
    assert r.status_code == status and needle in r.json()["detail"], r.text


def test_a_lap_a_run_did_not_complete_is_named(client, runs):
    on, no_lap = runs[("bicycle", True)], runs["no_lap"]
    r = client.get("/api/compare/laps", params={"laps": f"{on}:3"})
    assert r.status_code == 422 and r.json()["detail"] == f"run {on} has no completed lap 3 (its laps: 1-2)"
    r = client.get("/api/compare/laps", params={"laps": f"{no_lap}:1"})
    assert r.status_code == 422 and r.json()["detail"] == f"run {no_lap} completed no lap: nothing to compare"
    d = _laps(client, laps=f"{on}:1", runs=str(no_lap))  # listed beside, with nothing to pick
    assert [(r["run_id"], r["completed_laps"]) for r in d["runs"]] == [(no_lap, 0), (on, 1 + 1)]


# --- GET /api/compare (the A/B page) -------------------------------------------------------


def test_ab_compare_with_a_run_of_no_lap_says_there_is_nothing_to_compare(client, runs):
    on, no_lap = runs[("bicycle", True)], runs["no_lap"]
    cmp = client.get("/api/compare", params={"a": on, "b": no_lap}).json()
    assert cmp["b"]["completed_laps"] == 0
    assert cmp["nothing_to_compare"] == f"run {no_lap} (B) completed no lap: nothing to compare " \
                                        "(lap times and metrics need completed laps)"
    assert cmp["ltr_headline_pct"] is None
    ok = client.get("/api/compare", params={"a": on, "b": runs[("bicycle", False)]}).json()
    assert ok["nothing_to_compare"] is None


def test_ab_compare_carries_the_run_summaries_events(client, runs):
    a, b = runs[("fourwheel", True)], runs[("fourwheel", False)]
    cmp = client.get("/api/compare", params={"a": a, "b": b}).json()
    sa, sb = (client.get(f"/api/runs/{r}").json()["summary"] for r in (a, b))
    assert list(cmp["events"]) == ["off_tracks", "deadline_misses", "solve_failures", "lift_offs", "rollovers"]
    for key, row in cmp["events"].items():
        assert row["a"] == sa[key] and row["b"] == sb[key] and isinstance(row["a"], int), (key, row)


def test_ab_headline_leaves_out_bins_with_a_small_ltr_denominator(client, runs):
    a, b = runs[("fourwheel", True)], runs[("fourwheel", False)]
    cmp = client.get("/api/compare", params={"a": a, "b": b}).json()
    limit, min_n = cmp["ltr_unstable_below"], cmp["ltr_stable_min_samples"]
    assert (limit, min_n) == (0.05, 20)  # the reports' rule (server.reports.ltr_bins)
    bins = cmp["ltr_bins"]
    assert all(x["unstable"] == (x["ltr_b"] < limit or min(x["n_a"], x["n_b"]) < min_n) for x in bins)
    assert all((x["unstable_reason"] is None) != x["unstable"] for x in bins)
    assert "left out" in cmp["ltr_headline_note"]
    stable = [x["reduction_pct"] for x in bins if not x["unstable"]]
    assert cmp["ltr_headline_pct"] == max(stable)
    # The fourwheel pair's low-|a_y| bins divide by a few hundredths: flagged, and they hold
    # the wildest reductions, which the headline no longer shows.
    unstable = [x for x in bins if x["unstable"]]
    assert unstable and min(x["ay_hi"] for x in unstable) <= min(x["ay_hi"] for x in bins if not x["unstable"])
    assert min(x["reduction_pct"] for x in unstable) < min(stable)


def test_ab_compare_has_both_tracks_edges(client, runs):
    cmp = client.get("/api/compare", params={"a": runs[("bicycle", True)], "b": runs["long"]}).json()
    ta, tb = cmp["track_outline"]["a"], cmp["track_outline"]["b"]
    assert tb["length_m"] == pytest.approx(1.1 * ta["length_m"], rel=1e-3)
    for t in (ta, tb):
        left, right, center = (np.array(t[k]) for k in ("left", "right", "center"))
        assert left.shape == right.shape == center.shape and left.shape[1] == 2 and len(left) >= 100
        # each edge half the width from the centerline; the start pose faces +x (heading 0)
        half = np.linalg.norm(left - center, axis=1)
        assert np.allclose(half, 0.55, atol=2e-3), (half.min(), half.max())  # both rounded to 1 mm
        assert t["start"][2] == pytest.approx(0.0, abs=1e-9) and math.isfinite(t["start"][0])
