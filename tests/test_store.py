"""The store on SQLite (a temporary file) and on a real PostgreSQL server, same tests for both.

PostgreSQL: ROLLRACE_TEST_POSTGRES_URL, else postgresql+psycopg://postgres@127.0.0.1:5432/test;
every test gets a schema of its own (search_path), dropped afterwards. Where no server answers
within ~2 s, the PostgreSQL cases are skipped with the reason (shown by pytest -ra).
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timedelta
from pathlib import Path

import pytest
from machine_locks import using_postgresql
from sqlalchemy import func, inspect, select, text
from sqlalchemy.engine import make_url

from server.db import (
    LAP_METRICS,
    SAMPLE_COLUMNS,
    STALE_QUEUED_ERROR,
    STALE_RUN_ERROR,
    WHEEL_COLUMNS,
    NotFound,
    Store,
    Conflict,
    ServiceError,
    current,
    upgrade,
)
from rollrace.bench.ingest import SAMPLES_PER_LAP, bench_ingest, synthetic_lap
from server.db.engine import make_engine, mask_url
from server.db.migrate import head
from server.db.models import Base, Lap, Raceline, Sample
from server.errors import InvalidInput
from server.settings import Settings, get_settings

PG_DEFAULT_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
TABLES = {"tracks", "racelines", "runs", "laps", "samples", "run_tags", "alembic_version"}
L_TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def pg_base_url() -> str:
    url = os.environ.get("ROLLRACE_TEST_POSTGRES_URL") or PG_DEFAULT_URL
    engine = make_engine(url, connect_timeout_s=2)
    try:
        with using_postgresql(), engine.connect() as conn:  # not while test_db_outage has it stopped
            conn.execute(text("SELECT 1"))
    except Exception as exc:  # noqa: BLE001 - any failure to answer means: skip, saying why
        reason = (str(getattr(exc, "orig", None) or exc).strip().splitlines() or [type(exc).__name__])[0]
        pytest.skip(f"PostgreSQL not reachable at {mask_url(url)}: {reason}")
    finally:
        engine.dispose()
    return url


@contextmanager
def pg_schema(base: str, prefix: str) -> Iterator[str]:
    """The URL of a fresh schema `<prefix>_<random>` on the server at `base` (its search_path),
    dropped with everything in it afterwards."""
    schema = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with using_postgresql():  # test_db_outage stops the server: not while this schema is in use
        admin = make_engine(base, connect_timeout_s=2)
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        try:
            url = make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
            yield url.render_as_string(hide_password=False)
        finally:
            with admin.begin() as conn:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
            admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'nested' / 'dir' / 'rollrace.db'}"  # parent dirs do not exist yet
        return
    with pg_schema(request.getfixturevalue("pg_base_url"), "rr_test") as url:
        yield url


@pytest.fixture
def store(db_url):
    s = Store(db_url)
    yield s
    s.close()


def count(store: Store, model, **where) -> int:
    with store.engine.connect() as conn:
        q = select(func.count()).select_from(model)
        for k, v in where.items():
            q = q.where(getattr(model, k) == v)
        return conn.execute(q).scalar_one()


def make_run(store: Store, track_id: int, **kw):
    args = {"plant": "bicycle", "roll": True, "laps": 2, "v_max": 1.8, "seed": 7,
            "params": {"mpc": {"N": 20, "weights": [1.0, 2.5]}}, "code_version": "abc123"} | kw
    return store.create_run(track_id, **args)


def parse_ts(value: str) -> datetime:
    dt = datetime.fromisoformat(value)
    assert dt.tzinfo is not None and dt.utcoffset() == timedelta(0), value
    return dt


# ---------------------------------------------------------------- migrations
def test_a_deleted_runs_or_tracks_id_is_never_given_again(store):
    track = store.create_track("ids", L_TRACK)["id"]
    a = make_run(store, track)["id"]
    store.set_run_status(a, "completed")
    assert store.delete_run(a)
    b = make_run(store, track)["id"]
    assert b > a  # SQLite without AUTOINCREMENT gave the deleted newest run's id again
    other = store.create_track("ids-2", L_TRACK)["id"]
    assert store.delete_track(other)
    assert store.create_track("ids-3", L_TRACK)["id"] > other


def test_upgrading_a_sqlite_database_with_laps_keeps_them(tmp_path):
    """Migrations copy tables on SQLite (copy, drop, rename): with foreign keys on, the drop's
    implicit DELETE cascaded, and upgrading a 0003 database lost every lap and sample."""
    import sqlite3

    url = f"sqlite:///{tmp_path / 'old.db'}"
    upgrade(url, "0003")
    con = sqlite3.connect(tmp_path / "old.db")
    con.execute("INSERT INTO tracks (id, name, data, created_at, updated_at, version) "
                "VALUES (1, 't', '{}', '2026-01-01', '2026-01-01', 1)")
    con.execute("INSERT INTO runs (id, track_id, plant, roll, laps_requested, seed, params, code_version, realtime, "
                "status, notes, created_at) VALUES (4, 1, 'bicycle', 1, 1, 0, '{}', 'x', 0, 'completed', '', '2026-01-01')")
    con.execute("INSERT INTO laps (run_id, lap, time_s, created_at) VALUES (4, 1, 9.5, '2026-01-01')")
    con.commit()
    con.close()
    upgrade(url)
    store = Store(url, migrate=False)
    try:
        assert current(store.engine) == head()
        assert [lp["time_s"] for lp in store.get_laps(4)] == [9.5]
        with store.engine.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1  # back on after the upgrade
        assert make_run(store, 1)["id"] == 5  # the sequence starts past the copied ids
    finally:
        store.close()


def test_migrations_create_every_table_and_rerun_is_a_noop(db_url):
    store = Store(db_url)
    try:
        names = set(inspect(store.engine).get_table_names())
        assert TABLES <= names, names
        assert current(store.engine) == head() == "0007"
        upgrade(db_url)  # again: nothing to do, nothing breaks
        upgrade(store.engine)
        assert current(db_url) == head()
        assert set(inspect(store.engine).get_table_names()) == names

        # The hand-written migration is exactly the models (columns, types, indexes, FKs).
        from alembic.autogenerate import compare_metadata
        from alembic.runtime.migration import MigrationContext

        with store.engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
        assert diff == []
    finally:
        store.close()
    # A second Store on the same, already migrated database opens it as it is.
    with Store(db_url) as again:
        assert again.health()["schema_revision"] == head()


def test_sqlite_file_is_created_in_wal_mode_with_foreign_keys(tmp_path):
    path = tmp_path / "a" / "b" / "rollrace.db"
    with Store(f"sqlite:///{path}") as store:
        assert path.exists()
        with store.engine.connect() as conn:
            assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
            assert conn.execute(text("PRAGMA busy_timeout")).scalar() >= 5000
    raw = sqlite3.connect(path)  # WAL is a property of the file, seen by any client
    try:
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        raw.close()


def test_in_memory_sqlite_works():
    with Store("sqlite://") as store:
        track = store.create_track("mem", {"width_m": 1.0, "points": [[0, 0], [1, 0], [1, 1]]})
        assert store.list_tracks() == [track]


def test_columns_match_the_controller():
    from controller import laps, telemetry as loop

    assert SAMPLE_COLUMNS == loop.SAMPLE_COLUMNS
    assert WHEEL_COLUMNS == loop.WHEEL_COLUMNS
    assert LAP_METRICS == tuple(row[0] for row in laps.SAMPLE_METRICS)
    assert {c.name for c in Sample.__table__.columns} == {"id", "run_id", "lap", *SAMPLE_COLUMNS, *WHEEL_COLUMNS}
    assert {c.name for c in Lap.__table__.columns} >= {"lap", "time_s", *LAP_METRICS}


# -------------------------------------------------------------------- tracks
def test_track_crud(store):
    assert store.list_tracks() == []
    track = store.create_track("L-track", L_TRACK)
    assert track["name"] == "L-track" and track["data"] == L_TRACK
    assert parse_ts(track["created_at"]) == parse_ts(track["updated_at"])
    assert store.get_track(track["id"]) == track
    assert store.get_track_by_name("L-track") == track
    assert store.get_track_by_name("nope") is None
    assert store.get_track(track["id"] + 1000) is None

    with pytest.raises(Conflict, match="already exists"):
        store.create_track("L-track", {"width_m": 2.0, "segments": []})
    with pytest.raises(ServiceError):
        store.create_track("  ", L_TRACK)
    with pytest.raises(ServiceError):
        store.create_track("bad", [1, 2, 3])
    with pytest.raises(ServiceError):
        store.create_track("nan", {"width_m": float("nan")})  # not JSON, on either backend
    assert store.get_track_by_name("nan") is None

    other = store.create_track("Oval", {"width_m": 1.5, "points": [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]]})
    assert [t["name"] for t in store.list_tracks()] == ["L-track", "Oval"]
    json.dumps(store.list_tracks())  # JSON-ready

    changed = dict(L_TRACK, width_m=1.3)
    updated = store.update_track(track["id"], "L-track wide", changed)
    assert updated["name"] == "L-track wide" and updated["data"]["width_m"] == 1.3
    assert updated["created_at"] == track["created_at"]
    assert parse_ts(updated["updated_at"]) >= parse_ts(track["updated_at"])
    assert store.get_track(track["id"]) == updated
    with pytest.raises(Conflict):
        store.update_track(track["id"], "Oval", changed)
    assert store.update_track(10_000, "x", changed) is None

    assert store.delete_track(other["id"]) is True
    assert store.delete_track(other["id"]) is False
    assert [t["id"] for t in store.list_tracks()] == [track["id"]]


def test_delete_track_with_runs_conflicts(store):
    track = store.create_track("L", L_TRACK)
    store.save_raceline(track["id"], {"s": [0.0, 1.0]}, 8.0)
    run = make_run(store, track["id"])
    with pytest.raises(Conflict, match="run"):
        store.delete_track(track["id"])
    assert store.get_track(track["id"]) is not None
    assert store.get_raceline(track["id"]) is not None

    store.set_run_status(run["id"], "completed")
    assert store.delete_run(run["id"]) is True
    assert store.delete_track(track["id"]) is True
    assert count(store, Raceline) == 0  # its raceline went with it


def test_a_track_with_runs_is_immutable_its_edit_is_a_new_version(store):
    track = store.create_track("L", L_TRACK)
    assert track["version"] == 1 and track["parent_id"] is None
    store.save_raceline(track["id"], {"s": [0.0, 1.0]}, 8.0)
    run = make_run(store, track["id"])
    wide = dict(L_TRACK, width_m=1.4)
    v2 = store.update_track(track["id"], "L", wide)
    assert v2["id"] != track["id"] and v2["name"] == "L (v2)" and v2["version"] == 2
    assert v2["parent_id"] == track["id"] and v2["data"] == wide
    assert store.get_track(track["id"]) == track  # untouched: data, name, raceline
    assert store.get_raceline(track["id"]) is not None and store.get_raceline(v2["id"]) is None
    assert store.get_run(run["id"])["track_id"] == track["id"]
    # another edit of the same old track: the next free version; a new name is kept as given
    v3 = store.update_track(track["id"], "L", dict(L_TRACK, width_m=1.5))
    assert v3["name"] == "L (v3)" and v3["version"] == 3 and v3["parent_id"] == track["id"]
    named = store.update_track(track["id"], "L narrow", dict(L_TRACK, width_m=0.9))
    assert named["name"] == "L narrow" and named["parent_id"] == track["id"]
    # a rename alone (same data) is done in place; a version without runs changes in place
    renamed = store.update_track(track["id"], "L original", L_TRACK)
    assert renamed["id"] == track["id"] and renamed["data"] == L_TRACK
    same = store.update_track(v2["id"], "L (v2)", dict(wide, width_m=1.3))
    assert same["id"] == v2["id"] and same["version"] == 2
    with pytest.raises(Conflict):
        store.delete_track(track["id"])
    assert store.delete_track(v2["id"]) is True


@pytest.mark.parametrize("text", ["a\x00b", "\x00"])
def test_nul_characters_are_refused_on_both_backends(store, text):
    """PostgreSQL cannot store NUL (text or JSON); SQLite could: both refuse it alike."""
    track = store.create_track("ok", L_TRACK)
    with pytest.raises(InvalidInput, match="NUL"):
        store.create_track(f"name {text}", L_TRACK)
    with pytest.raises(InvalidInput, match="NUL"):
        store.create_track("desc", dict(L_TRACK, description=text))
    with pytest.raises(InvalidInput, match="NUL"):
        store.create_track("key", {**L_TRACK, text: 1})
    with pytest.raises(InvalidInput, match="NUL"):
        store.update_track(track["id"], "ok", dict(L_TRACK, description=text))
    with pytest.raises(InvalidInput, match="NUL"):
        make_run(store, track["id"], notes=text)
    with pytest.raises(InvalidInput, match="NUL"):
        make_run(store, track["id"], params={"note": [text]})
    run = make_run(store, track["id"])
    with pytest.raises(InvalidInput, match="NUL"):
        store.set_run_notes(run["id"], text)
    with pytest.raises(InvalidInput, match="NUL"):
        store.save_raceline(track["id"], {"track": text}, 1.0)
    assert [t["name"] for t in store.list_tracks()] == ["ok"] and store.get_track(track["id"]) == track
    # a backslash and the letters u0000 are not a NUL
    kept = store.create_track("escaped", dict(L_TRACK, description="\\u0000"))
    assert store.get_track(kept["id"])["data"]["description"] == "\\u0000"


@pytest.mark.parametrize("big", [2**31, 2**63, 2**64 + 1, -(2**63) - 1])
def test_ids_beyond_their_column_are_refused_alike_on_both_backends(store, big):
    track = store.create_track("L", L_TRACK)
    for call in (lambda: store.get_track(big), lambda: store.get_run(big), lambda: store.list_runs(track_id=big),
                 lambda: store.get_laps(big), lambda: store.get_samples(big), lambda: store.delete_track(big),
                 lambda: store.update_track(big, "x", L_TRACK), lambda: store.get_raceline(big),
                 lambda: store.create_run(big, "bicycle", True, 1, None, 0, {}, "x"),
                 *([lambda: make_run(store, track["id"], laps=big)] if big > 0 else [])):
        with pytest.raises(InvalidInput, match="does not fit"):
            call()


def test_seeds_use_all_64_bits_and_no_more(store):
    track = store.create_track("L", L_TRACK)
    assert make_run(store, track["id"], seed=2**63 - 1)["seed"] == 2**63 - 1
    for seed in (2**63, 2**64):
        with pytest.raises(InvalidInput, match="64-bit"):
            make_run(store, track["id"], seed=seed)
    assert len(store.list_runs()) == 1


def test_serve_prints_the_database_url_without_its_password(monkeypatch):
    import uvicorn
    from typer.testing import CliRunner

    import rollrace.app
    from rollrace.cli import app

    served = []
    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: served.append(kw))
    monkeypatch.setattr(rollrace.app, "create_app", lambda settings, **options: object())
    monkeypatch.setenv("DATABASE_URL", "postgresql://rollrace:s3cr3t-pw@db.example:5432/rollrace")
    get_settings.cache_clear()
    try:
        out = CliRunner().invoke(app, ["serve", "--port", "9"])
    finally:
        get_settings.cache_clear()
    assert out.exit_code == 0, out.output
    assert served and "s3cr3t-pw" not in out.output
    assert "rollrace:***@db.example" in out.output


# ----------------------------------------------------------------- racelines
def test_raceline_is_replaced(store):
    track = store.create_track("L", L_TRACK)
    assert store.get_raceline(track["id"]) is None
    first = {"s": [0.0, 0.5, 1.0], "x": [0.0, 0.5, 1.0], "v": [1.0, 1.2, 1.1], "kappa": [0.0, 0.1, 0.0]}
    saved = store.save_raceline(track["id"], first, 8.41)
    assert saved["data"] == first and saved["lap_time_s"] == 8.41
    assert store.get_raceline(track["id"]) == saved

    second = dict(first, v=[1.5, 1.6, 1.4])
    replaced = store.save_raceline(track["id"], second, 7.9)
    assert store.get_raceline(track["id"]) == replaced
    assert replaced["data"]["v"] == [1.5, 1.6, 1.4] and replaced["lap_time_s"] == 7.9
    assert count(store, Raceline) == 1

    with pytest.raises(NotFound):
        store.save_raceline(track["id"] + 100, first, 1.0)

    # Renaming keeps the raceline; new geometry drops it (it no longer fits the track).
    store.update_track(track["id"], "L renamed", L_TRACK)
    assert store.get_raceline(track["id"]) == replaced
    store.update_track(track["id"], "L renamed", dict(L_TRACK, width_m=0.9))
    assert store.get_raceline(track["id"]) is None


# ---------------------------------------------------------------------- runs
def test_run_lifecycle_sets_timestamps(store):
    track = store.create_track("L", L_TRACK)
    run = make_run(store, track["id"], plant="fourwheel", roll=False, realtime=True, notes="first try")
    assert run["status"] == "queued" and run["started_at"] is None and run["finished_at"] is None
    assert (run["plant"], run["roll"], run["realtime"], run["notes"]) == ("fourwheel", False, True, "first try")
    assert (run["laps_requested"], run["v_max"], run["seed"], run["code_version"]) == (2, 1.8, 7, "abc123")
    assert run["params"] == {"mpc": {"N": 20, "weights": [1.0, 2.5]}}
    assert run["track_name"] == "L" and run["laps_completed"] == 0 and run["summary"] is None
    created = parse_ts(run["created_at"])
    assert abs(created - datetime.now(created.tzinfo)) < timedelta(minutes=1)

    running = store.set_run_status(run["id"], "running")
    assert running["status"] == "running" and parse_ts(running["started_at"]) >= created
    assert running["finished_at"] is None
    again = store.set_run_status(run["id"], "running")
    assert again["started_at"] == running["started_at"]  # started once

    summary = {"mean_lap_time_s": 8.2, "fastest_lap_s": None, "completed_laps": 2}
    done = store.set_run_status(run["id"], "completed", summary=summary)
    assert done["status"] == "completed" and done["summary"] == summary and done["error"] is None
    assert parse_ts(done["finished_at"]) >= parse_ts(done["started_at"])
    assert store.get_run(run["id"]) == done

    with pytest.raises(Conflict, match="already completed"):
        store.set_run_status(run["id"], "running")
    with pytest.raises(ServiceError, match="unknown run status"):
        store.set_run_status(run["id"], "exploded")
    with pytest.raises(NotFound):
        store.set_run_status(9999, "running")
    assert store.get_run(9999) is None

    failed = store.set_run_status(make_run(store, track["id"])["id"], "failed", error="MPC infeasible")
    assert failed["error"] == "MPC infeasible" and failed["started_at"] is None and failed["finished_at"]

    with pytest.raises(NotFound):
        make_run(store, track["id"] + 1)
    with pytest.raises(ServiceError):
        make_run(store, track["id"], params={"gain": float("inf")})
    assert len(store.list_runs()) == 2

    noted = store.set_run_notes(run["id"], "wet floor")
    assert noted["notes"] == "wet floor" and noted["status"] == "completed"


def test_list_runs_filters_newest_first(store):
    a = store.create_track("A", L_TRACK)
    b = store.create_track("B", L_TRACK)
    r1 = make_run(store, a["id"], plant="bicycle", roll=True)
    r2 = make_run(store, a["id"], plant="bicycle", roll=False)
    r3 = make_run(store, b["id"], plant="fourwheel", roll=True)
    r4 = make_run(store, b["id"], plant="fourwheel", roll=False)
    store.set_run_status(r2["id"], "running")
    store.set_run_status(r3["id"], "completed")

    def ids(**kw):
        return [r["id"] for r in store.list_runs(**kw)]

    assert ids() == [r4["id"], r3["id"], r2["id"], r1["id"]]
    assert ids(track_id=a["id"]) == [r2["id"], r1["id"]]
    assert ids(plant="fourwheel") == [r4["id"], r3["id"]]
    assert ids(roll=True) == [r3["id"], r1["id"]]
    assert ids(roll=False, track_id=b["id"]) == [r4["id"]]
    assert ids(status="queued") == [r4["id"], r1["id"]]
    assert ids(status="running") == [r2["id"]]
    assert ids(plant="mujoco") == []
    assert ids(limit=2) == [r4["id"], r3["id"]]
    with pytest.raises(ServiceError):
        store.list_runs(status="nope")
    json.dumps(store.list_runs())


def test_delete_run_cascades_and_refuses_live_runs(store):
    track = store.create_track("L", L_TRACK)
    run = make_run(store, track["id"])
    store.set_run_status(run["id"], "running")
    store.add_lap(run["id"], *synthetic_lap(1, wheel_loads=False))
    with pytest.raises(Conflict, match="stop it first"):
        store.delete_run(run["id"])
    store.set_run_status(run["id"], "stopped")
    assert store.delete_run(run["id"]) is True
    assert store.delete_run(run["id"]) is False
    assert count(store, Lap) == 0 and count(store, Sample) == 0
    with pytest.raises(NotFound):
        store.get_laps(run["id"])


# ---------------------------------------------------------- laps and samples
def test_laps_and_samples_round_trip(store):
    track = store.create_track("L", L_TRACK)
    run = make_run(store, track["id"], plant="bicycle")
    sent = [synthetic_lap(k, wheel_loads=False) for k in (1, 2)]
    for lap_row, cols in sent:
        stored = store.add_lap(run["id"], lap_row, cols)
        assert stored["lap"] == lap_row["lap"] and stored["time_s"] == lap_row["time_s"]

    laps = store.get_laps(run["id"])
    assert [lap["lap"] for lap in laps] == [1, 2]
    for got, (lap_row, _) in zip(laps, sent):
        assert {k: got[k] for k in lap_row} == lap_row
    assert store.get_run(run["id"])["laps_completed"] == 2

    samples = store.get_samples(run["id"])
    assert list(samples) == ["lap", *SAMPLE_COLUMNS, *WHEEL_COLUMNS]
    assert len(samples["t"]) == 2 * SAMPLES_PER_LAP
    assert samples["lap"] == [1] * SAMPLES_PER_LAP + [2] * SAMPLES_PER_LAP
    assert samples["t"] == sorted(samples["t"])
    for name in SAMPLE_COLUMNS:
        assert samples[name] == sent[0][1][name] + sent[1][1][name], name  # doubles, exact
    for name in WHEEL_COLUMNS:
        assert samples[name] == [None] * (2 * SAMPLES_PER_LAP)  # a bicycle has no wheel loads
    json.dumps(samples)

    lap2 = store.get_samples(run["id"], lap=2, columns=["t", "v", "ltr"])
    assert list(lap2) == ["t", "v", "ltr"]
    assert lap2["t"] == sent[1][1]["t"] and lap2["ltr"] == sent[1][1]["ltr"]
    assert store.get_samples(run["id"], lap=3, columns=["t"]) == {"t": []}
    with pytest.raises(ServiceError, match="unknown sample column"):
        store.get_samples(run["id"], columns=["t", "speed"])
    with pytest.raises(NotFound):
        store.get_samples(run["id"] + 99)

    # A plant with per-wheel loads keeps them; the tail of a run is saved without a lap row.
    fw = make_run(store, track["id"], plant="fourwheel")
    lap_row, cols = synthetic_lap(1, wheel_loads=True)
    store.add_lap(fw["id"], lap_row, cols)
    tail = {k: v[:37] for k, v in synthetic_lap(2, wheel_loads=True)[1].items()}
    assert store.add_samples(fw["id"], 2, tail) == 37
    got = store.get_samples(fw["id"], columns=["lap", "load_fl", "load_rr"])
    assert got["load_fl"] == cols["load_fl"] + tail["load_fl"]
    assert got["lap"].count(2) == 37 and [lap["lap"] for lap in store.get_laps(fw["id"])] == [1]
    with pytest.raises(Conflict):
        store.add_samples(fw["id"], 1, tail)  # lap 1 is complete, its samples came with it

    # A run file's issued-command columns are accepted and not kept (the table has the command
    # as the low level got it).
    from controller.telemetry import ISSUED_COLUMNS

    lap_row3, cols3 = synthetic_lap(3, wheel_loads=True)
    store.add_lap(fw["id"], lap_row3, dict(cols3, **{c: cols3["a_x_cmd"] for c in ISSUED_COLUMNS}))
    assert not set(ISSUED_COLUMNS) & set(store.get_samples(fw["id"]))


def test_add_lap_is_all_or_nothing(store):
    track = store.create_track("L", L_TRACK)
    run = make_run(store, track["id"])
    store.add_lap(run["id"], *synthetic_lap(1, wheel_loads=False))

    lap2, cols2 = synthetic_lap(2, wheel_loads=False)
    broken = dict(cols2, v=cols2["v"][:399] + [None])  # the last sample violates NOT NULL
    with pytest.raises(ServiceError):
        store.add_lap(run["id"], lap2, broken)  # fails in the database, after the lap row
    assert [lap["lap"] for lap in store.get_laps(run["id"])] == [1]
    assert count(store, Sample) == SAMPLES_PER_LAP and count(store, Lap) == 1

    with pytest.raises(Conflict, match="already has lap 1"):
        store.add_lap(run["id"], *synthetic_lap(1, wheel_loads=False))
    with pytest.raises(ServiceError, match="unknown sample column"):
        store.add_lap(run["id"], lap2, dict(cols2, speed=cols2["v"]))
    with pytest.raises(ServiceError, match="non-finite"):
        store.add_lap(run["id"], lap2, dict(cols2, ltr=[math.nan] * SAMPLES_PER_LAP))
    with pytest.raises(ServiceError, match="expected 400"):
        store.add_lap(run["id"], lap2, dict(cols2, x=cols2["x"][:10]))
    with pytest.raises(ServiceError, match="lack"):
        store.add_lap(run["id"], lap2, {k: v for k, v in cols2.items() if k != "cte"})
    with pytest.raises(ServiceError, match="unknown lap field"):
        store.add_lap(run["id"], dict(lap2, bogus=1.0), cols2)
    with pytest.raises(ServiceError, match="time_s"):
        store.add_lap(run["id"], dict(lap2, time_s=math.inf), cols2)
    with pytest.raises(NotFound):
        store.add_lap(run["id"] + 99, lap2, cols2)
    assert count(store, Sample) == SAMPLES_PER_LAP and count(store, Lap) == 1

    store.add_lap(run["id"], dict(lap2, mean_abs_ltr=None), cols2)  # the failures left nothing behind
    assert [lap["mean_abs_ltr"] for lap in store.get_laps(run["id"])] == [0.3, None]
    assert count(store, Sample) == 2 * SAMPLES_PER_LAP


def test_abort_stale_runs_keeps_completed_laps(store):
    track = store.create_track("L", L_TRACK)
    running = make_run(store, track["id"])
    store.set_run_status(running["id"], "running")
    for k in (1, 2):
        store.add_lap(running["id"], *synthetic_lap(k, wheel_loads=False))
    queued = make_run(store, track["id"])
    done = store.set_run_status(make_run(store, track["id"])["id"], "completed")

    assert store.abort_stale_runs() == 2
    after = store.get_run(running["id"])
    assert after["status"] == "aborted" and after["error"] == STALE_RUN_ERROR and after["finished_at"]
    assert after["started_at"] == store.get_run(running["id"])["started_at"]
    assert [lap["lap"] for lap in store.get_laps(running["id"])] == [1, 2]
    assert len(store.get_samples(running["id"], columns=["t"])["t"]) == 2 * SAMPLES_PER_LAP
    q = store.get_run(queued["id"])  # never drove: it says so, and why it is not queued again
    assert q["status"] == "aborted" and q["error"] == STALE_QUEUED_ERROR and "start it again" in q["error"]
    assert store.get_run(done["id"]) == done
    assert store.abort_stale_runs() == 0


def test_abort_stale_runs_spares_a_live_process(db_url):
    """A run owned by another live process on this host (e.g. the CLI) is not stale."""
    Store(db_url).close()  # migrate first, so the child only creates a run
    code = (
        "import sys; from server.db import Store\n"
        "s = Store(sys.argv[1], migrate=False)\n"
        "t = s.create_track('child', {'width_m': 1.0})\n"
        "print(s.create_run(t['id'], 'bicycle', True, 1, None, 0, {}, 'x')['id'], flush=True)\n"
        "sys.stdin.read()\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code, db_url], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True, cwd=Path(__file__).resolve().parents[1])  # fmt: skip
    try:
        run_id = int(child.stdout.readline())
        with Store(db_url) as store:
            assert store.abort_stale_runs() == 0
            assert store.get_run(run_id)["status"] == "queued"
            child.stdin.close()
            assert child.wait(timeout=30) == 0
            assert store.abort_stale_runs() == 1  # its owner is gone now
            assert store.get_run(run_id)["status"] == "aborted"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_concurrent_add_lap_from_threads(db_url):
    """Two threads on one Store and one on a second Store (another connection pool, as a
    second process would have) write laps at once: no 'database is locked', nothing lost."""
    with Store(db_url) as store, Store(db_url) as other:
        track = store.create_track("L", L_TRACK)
        runs = [make_run(store, track["id"])["id"] for _ in range(3)]
        laps = [synthetic_lap(k, wheel_loads=False) for k in range(1, 7)]
        errors: list[BaseException] = []
        start = threading.Barrier(3)

        def writer(s: Store, run_id: int) -> None:
            try:
                start.wait()
                for lap_row, cols in laps:
                    s.add_lap(run_id, lap_row, cols)
                    s.get_laps(run_id)  # readers run alongside the writers
            except BaseException as exc:  # noqa: BLE001 - reported below
                errors.append(exc)

        threads = [threading.Thread(target=writer, args=(s, r)) for s, r in zip((store, store, other), runs)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=120)
        assert not errors, errors
        for run_id in runs:
            assert [lap["lap"] for lap in store.get_laps(run_id)] == list(range(1, 7))
        assert count(store, Sample) == 3 * 6 * SAMPLES_PER_LAP


# --------------------------------------------------------- health, settings
def test_health_reports_and_masks_the_password(store, db_url):
    h = store.health()
    assert h["ok"] is True and h["dialect"] == make_url(db_url).get_backend_name()
    assert h["schema_revision"] == head()
    assert mask_url("postgresql://rr:s3cret@db:5432/rollrace") == "postgresql+psycopg://rr:***@db:5432/rollrace"
    down = Store("postgresql://rr:s3cret@127.0.0.1:1/none", migrate=False)
    try:
        bad = down.health()  # never raises
        assert bad["ok"] is False and bad["error"] and "s3cret" not in json.dumps(bad)
    finally:
        down.close()


def test_bench_ingest_runs_and_cleans_up(db_url):
    rate = bench_ingest(db_url, n_samples=2 * SAMPLES_PER_LAP)
    assert rate > 1000  # samples/s; 50 Hz is the real-time need
    with Store(db_url) as store:
        assert store.list_tracks() == [] and store.list_runs() == []


def test_settings_defaults_and_environment(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # no stray .env
    for var in ("DATABASE_URL", "ROLLRACE_DATABASE_URL", "ROLLRACE_CORS_ORIGINS", "ROLLRACE_OPERATOR_TOKEN",
                "ROLLRACE_PORT", "ROLLRACE_MAX_CONCURRENT_RUNS", "ROLLRACE_ESTOP_REQUIRES_TOKEN"):
        monkeypatch.delenv(var, raising=False)
    s = Settings()
    assert s.database_url == "sqlite:///data/rollrace.db"
    assert (s.host, s.port, s.viser_port, s.max_concurrent_runs) == ("127.0.0.1", 8000, 8081, 2)
    assert s.operator_token is None and s.cors_origins == [] and s.data_dir == "data"
    assert s.estop_requires_token is False  # stopping is open unless a site asks otherwise

    db = tmp_path / "env" / "rr.db"
    monkeypatch.setenv("DATABASE_URL", f"sqlite:///{db}")
    monkeypatch.setenv("ROLLRACE_CORS_ORIGINS", "http://a:1, http://b:2")
    monkeypatch.setenv("ROLLRACE_OPERATOR_TOKEN", "xq-secret-7")
    monkeypatch.setenv("ROLLRACE_ESTOP_REQUIRES_TOKEN", "1")
    monkeypatch.setenv("ROLLRACE_PORT", "9001")
    get_settings.cache_clear()
    try:
        s = get_settings()
        assert s.database_url == f"sqlite:///{db}" and s.port == 9001 and s.operator_token == "xq-secret-7"
        assert s.cors_origins == ["http://a:1", "http://b:2"] and s.estop_requires_token is True
        assert "xq-secret-7" not in repr(s)
        (tmp_path / ".env").write_text("ROLLRACE_HOST=0.0.0.0\n")
        assert Settings().host == "0.0.0.0"
        # What a service built without settings runs with: the declared defaults, read from
        # neither the environment nor .env.
        d = Settings.defaults()
        assert (d.database_url, d.host, d.port, d.operator_token) == ("sqlite:///data/rollrace.db", "127.0.0.1", 8000, None)
        assert d.cors_origins == [] and d.estop_requires_token is False and d.executor == "local"
        (tmp_path / ".env").unlink()
        with Store() as store:  # DATABASE_URL picks the database
            assert store.dialect == "sqlite" and db.exists()
        monkeypatch.setenv("ROLLRACE_CORS_ORIGINS", '["http://c"]')
        assert Settings().cors_origins == ["http://c"]
        assert Settings(database_url="sqlite://").database_url == "sqlite://"
        monkeypatch.setenv("ROLLRACE_PORT", "0")
        with pytest.raises(ValueError):
            Settings()
    finally:
        get_settings.cache_clear()
