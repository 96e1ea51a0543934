"""rollrace study: spec checks and point expansion (no Ray), idempotent study runs in the
database, and a real two-node Ray cluster on loopback (tests/study_cluster.py, in a network
namespace of its own): a 2x2x2 study, the second node killed mid-study, the driver killed and
the study resumed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from controller.study import StudyError, expand, load_spec, parse_spec
from test_store import db_url, pg_base_url  # noqa: F401 - the store's fixtures: SQLite and PostgreSQL
from support import loopback_namespace_missing, run_in_loopback_namespace

ROOT = Path(__file__).resolve().parents[1]
TRACK = str(ROOT / "tracks" / "l_track.json")
BASE = {"name": "s", "track": TRACK, "plants": ["bicycle"], "roll": ["on", "off"], "laps": 1, "seeds": [0, 1],
        "axes": {"mpc.bounds.v_max": [2.5, 3.0]}, "params": {"plant": {"mocap_noise_std": 0.001}}}  # noise: seeds differ


def spec(**changes):
    return parse_spec({**BASE, **changes})


# ------------------------------------------------------------------ spec and points (no Ray)
def test_grid_expands_to_every_combination_with_stable_keys():
    points = expand(spec())
    assert len(points) == 8
    assert {(p.roll, p.seed, dict(p.values)["mpc.bounds.v_max"]) for p in points} == {
        (r, s, v) for r in (True, False) for s in (0, 1) for v in (2.5, 3.0)}
    assert len({p.key for p in points}) == 8
    assert [p.key for p in expand(spec())] == [p.key for p in points]  # a rerun finds the same points
    assert {p.v_max for p in points} == {2.5, 3.0}  # the axis reached the run's parameters


def test_monte_carlo_ranges_are_seeded_draws_inside_the_range():
    s = spec(axes={"plant.latency_s": {"low": 0.0, "high": 0.05}, "mpc.bounds.v_max": [3.0]}, samples=3,
             roll=["on"], seeds=[0])
    points = expand(s)
    lat = [dict(p.values)["plant.latency_s"] for p in points]
    assert len(points) == 3 and len(set(lat)) == 3 and all(0.0 <= v <= 0.05 for v in lat)
    assert [p.params["plant"]["latency_s"] for p in points] == lat
    assert [p.key for p in expand(s)] == [p.key for p in points]
    other = expand(spec(axes={"plant.latency_s": {"low": 0.0, "high": 0.05}}, samples=3, mc_seed=1))
    assert {dict(p.values)["plant.latency_s"] for p in other}.isdisjoint(lat)


def test_seeds_count_and_params_table():
    s = spec(seeds={"count": 3}, params={"plant": {"latency_s": 0.02, "noise_std": 0.01}})
    assert s.seeds == (0, 1, 2)
    assert all(p.params["plant"]["latency_s"] == 0.02 for p in expand(s))


@pytest.mark.parametrize("changes, words", [
    ({"axes": {"mpc.bounds.vmax": [3.0]}}, "unknown parameter 'mpc.bounds.vmax'"),
    ({"axes": {"mpc.bounds": [3.0]}}, "mpc.bounds"),
    ({"axes": {"mpc.bounds.v_max": ["fast"]}}, "must be a number"),
    ({"axes": {"mpc.bounds.v_max": [3.0, 9.0]}}, "at most"),
    ({"axes": {"mpc.bounds.v_max": [3.0, 3.0]}}, "repeated"),
    ({"axes": {"plant.latency_s": {"low": 0.1, "high": 0.0}}, "samples": 2}, "must be below"),
    ({"axes": {"plant.latency_s": {"low": 0.0, "high": 0.1}}}, "samples = N"),
    ({"samples": 4}, "no axis is a range"),
    ({"plants": ["tricycle"]}, "unknown plant"),
    ({"plants": ["go2w"]}, "simulated time"),
    ({"track": "/nowhere/track.json"}, "track file not found"),
    ({"laps": 0}, "laps"),
    ({"seeds": [0, 0]}, "seeds repeat"),
    ({"roll": ["sideways"]}, "roll"),
    ({"params": {"plant": {"latncy_s": 0.1}}}, "unknown parameter 'plant.latncy_s'"),
    ({"vmax": 3.0}, "unknown key(s) vmax"),
])
def test_bad_specs_are_one_line_errors(changes, words):
    with pytest.raises(StudyError) as err:
        expand(spec(**changes))
    assert words in str(err.value) and "\n" not in str(err.value)


def test_load_spec_reads_toml_relative_to_its_file(tmp_path):
    (tmp_path / "t.json").write_text(Path(TRACK).read_text())
    (tmp_path / "s.toml").write_text('name = "x"\ntrack = "t.json"\n[axes]\n"mpc.bounds.v_max" = [3.0]\n')
    assert load_spec(tmp_path / "s.toml").track == tmp_path / "t.json"
    (tmp_path / "bad.toml").write_text("name = \n")
    with pytest.raises(StudyError, match="not valid TOML"):
        load_spec(tmp_path / "bad.toml")
    with pytest.raises(StudyError, match="not found"):
        load_spec(tmp_path / "none.toml")


def test_the_shipped_example_spec_expands():
    points = expand(load_spec(ROOT / "studies" / "example.toml"))
    assert len(points) == 64 and all(p.params["mpc"]["predict_s"] == 0.05 for p in points)


def test_cli_refuses_a_bad_spec_with_one_line(tmp_path):
    bad = tmp_path / "s.toml"
    bad.write_text(f'name = "x"\ntrack = "{TRACK}"\n[axes]\n"mpc.bounds.nope" = [1.0]\n')
    p = subprocess.run([sys.executable, "-m", "rollrace", "study", str(bad), "--database-url",
                        f"sqlite:///{tmp_path / 'db.sqlite'}"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().count("\n") == 0 and p.stderr.startswith("error: axis 'mpc.bounds.nope'")
    assert not (tmp_path / "db.sqlite").exists()  # refused before anything ran


# ------------------------------------------------------------------ database (no Ray)
def test_sequential_study_stores_each_point_once_and_resumes(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    from rollrace.study import prepare, run_study
    from server.db.store import Store
    from server.db.studies import StudyStore
    from server.services.studies import execute_point

    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(f'name = "seq"\ntrack = "{TRACK}"\nroll = ["on"]\nlaps = 1\n'
                                     f'[axes]\n"mpc.bounds.v_max" = [2.5, 3.0]\n')
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    prep = prepare(tmp_path / "s.toml", url)
    assert (len(prep.tasks), prep.skipped) == (2, 0)
    first = run_study(prep, "sequential", parquet=tmp_path / "seq.parquet")
    assert (first["ran"], first["stored"], first["status"], first["parquet_rows"]) == (2, 2, "completed", 2)
    table = pq.read_table(tmp_path / "seq.parquet").to_pylist()
    assert sorted(r["mpc.bounds.v_max"] for r in table) == [2.5, 3.0]
    assert all(r["status"] == "completed" and r["mean_lap_time_s"] > 0 and r["mean_abs_ltr"] >= 0 for r in table)

    again = prepare(tmp_path / "s.toml", url)  # resumed: nothing left to run
    assert (len(again.tasks), again.skipped) == (0, 2)
    # A retried task whose run already landed drives nothing and writes nothing.
    redo = execute_point(prep.tasks[0])
    assert (redo["inserted"], redo["drove"]) == (False, False)
    with Store(url, migrate=False) as store:
        studies = StudyStore(store)
        runs = studies.study_runs(prep.study["id"])
        assert len(runs) == 2 and all(len(store.get_laps(r["id"])) == 1 for r in runs)
        assert all(len(store.get_samples(r["id"], columns=["t"])["t"]) > 100 for r in runs)
    spec2 = (tmp_path / "s.toml").read_text().replace("[2.5, 3.0]", "[2.0, 3.0]")
    (tmp_path / "s.toml").write_text(spec2)
    with pytest.raises(StudyError, match="another spec"):
        prepare(tmp_path / "s.toml", url)


def test_a_stop_ends_the_study_between_points_and_it_resumes(tmp_path, monkeypatch):
    """The driver's stop flag (its SIGINT, whether or not a CasADi solve swallowed the interrupt):
    no point starts after it, the study is marked incomplete, and a resume runs only the rest."""
    import threading

    from rollrace.study import prepare, run_study
    from server.db.store import Store
    from server.db.studies import StudyStore

    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(f'name = "stopped"\ntrack = "{TRACK}"\nroll = ["on"]\nlaps = 1\n'
                                     f'[axes]\n"mpc.bounds.v_max" = [2.5, 3.0, 3.5]\n')
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    prep = prepare(tmp_path / "s.toml", url)
    stop = threading.Event()
    seen = []

    def on(kind, info):
        seen.append(kind)
        stop.set()  # after the first point, as a SIGINT inside its solves would have

    with pytest.raises(KeyboardInterrupt):
        run_study(prep, "sequential", on=on, stop=stop)
    assert seen == ["done"]
    with Store(url, migrate=False) as store:
        studies = StudyStore(store)
        assert studies.get_study(prep.study["id"])["status"] == "incomplete"
        assert len(studies.study_runs(prep.study["id"])) == 1
    again = prepare(tmp_path / "s.toml", url)
    assert (len(again.tasks), again.skipped) == (2, 1)


def test_a_point_run_is_stored_once_on_both_databases(db_url):
    """Whole runs, one per (study, point), also when two writers race past the first check."""
    from rollrace.bench.ingest import synthetic_lap
    from server.db.store import Store
    from server.db.studies import StudyStore

    with Store(db_url) as store:
        studies = StudyStore(store)
        track = studies.ensure_track("L", {k: v for k, v in json.loads(Path(TRACK).read_text()).items()
                                           if k != "name"})
        study = studies.open_study("db", {"x": 1}, 2)
        laps = [synthetic_lap(1), synthetic_lap(2)]
        args = dict(track_id=track["id"], plant="bicycle", roll=True, laps=2, v_max=3.0, seed=0,
                    params={"a": 1}, code_version="t", status="completed", error=None, summary={"k": 1},
                    lap_rows=laps, tail=(3, synthetic_lap(3, n=7)[1]))
        run, wrote = studies.add_point_run(study["id"], "p", **args)
        again, wrote_again = studies.add_point_run(study["id"], "p", **args)
        assert (wrote, wrote_again, again["id"]) == (True, False, run["id"])
        assert run["study_id"] == study["id"] and run["laps_completed"] == 2 and run["status"] == "completed"
        assert len(store.get_samples(run["id"], columns=["t"])["t"]) == 2 * 400 + 7
        real = StudyStore.run_of_point
        calls = []

        def late(self, sid, key):  # the first check sees nothing, as a racing writer's would
            calls.append(key)
            return None if len(calls) == 1 else real(self, sid, key)

        StudyStore.run_of_point = late
        try:
            raced, wrote_raced = studies.add_point_run(study["id"], "p", **args)
        finally:
            StudyStore.run_of_point = real
        assert (wrote_raced, raced["id"]) == (False, run["id"])  # the unique key caught it
        assert len(studies.study_runs(study["id"])) == 1 and studies.done_points(study["id"]) == {"p"}
        assert studies.open_study("db", {"x": 1}, 2)["runs"] == 1  # reopened: the same study
        assert studies.delete_study(study["id"]) and not studies.delete_study(study["id"])
        assert studies.get_study(study["id"]) is None and store.get_run(run["id"]) is None


# ------------------------------------------------------------------ a real Ray cluster on loopback
@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    why = loopback_namespace_missing()
    if why:
        pytest.skip(why)
    work = tmp_path_factory.mktemp("cluster")
    return work, run_in_loopback_namespace("study_cluster.py", work)


def _complete(part: dict) -> None:
    s = part["summary"]
    assert s["rc"] == 0 and s["status"] == "completed", s
    runs = part["runs"]
    assert len(runs) == 8 and len({r["point"] for r in runs}) == 8  # exactly one run per point
    assert all(r["status"] == "completed" and r["timed_laps"] == 1 and r["samples"] > 100 for r in runs)


@pytest.mark.ray
def test_two_node_study_stores_8_runs_and_the_parquet_file(cluster):
    import pyarrow.parquet as pq

    work, data = cluster
    _complete(data["plain"])
    assert data["plain"]["summary"]["ran"] == 8
    assert len({r["node"] for r in data["plain"]["runs"]}) == 2  # both nodes drove points
    rows = pq.read_table(work / "plain.parquet").to_pylist()
    assert len(rows) == 8
    assert {(r["roll"], r["seed"], r["mpc.bounds.v_max"]) for r in rows} == {
        (roll, s, v) for roll in (True, False) for s in (0, 1) for v in (2.5, 3.0)}
    assert all(r["peak_lateral_accel_mps2"] > 0 and r["mean_lap_time_s"] > 0 for r in rows)


@pytest.mark.ray
def test_killing_the_second_node_mid_study_still_gives_exactly_8_runs(cluster):
    _, data = cluster
    part = data["node_kill"]
    assert 2 <= part["runs_before_kill"] < 8  # killed mid-study
    assert any(cmd.startswith("ray::_ray_point") for cmd in part["node_processes"]), part["node_processes"]
    _complete(part)
    assert part["summary"]["failed"] == 0


@pytest.mark.ray
def test_resume_after_the_driver_was_killed_runs_only_the_missing_points(cluster):
    _, data = cluster
    part = data["resume"]
    landed = part["runs_after_kill"]
    assert 3 <= len(landed) < 8
    s = part["summary"]
    # every stored point skipped (a run the dead driver's last task landed late counts too) ...
    assert s["skipped"] >= len(landed)
    # ... and only the missing ones run; a task that finds its point stored writes nothing
    assert s["ran"] + s["already_stored"] == 8 - s["skipped"] and s["ran"] >= 1
    _complete(part)
    assert {r["id"] for r in landed} <= {r["id"] for r in part["runs"]}  # the first session's runs kept as they were
