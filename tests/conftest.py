import math
from pathlib import Path

import numpy as np
import pytest

from controller.mpc.reference import RacelineReference
from machine_locks import on_the_wall_clock
from tiers import MARKERS, check_item

REPO = Path(__file__).resolve().parents[1]  # paths from here, never from the working directory


def pytest_runtest_setup(item):
    check_item(item)  # a test that drives a browser, Ray or the wall clock carries its tier's marker


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    """A real-time test's body runs alone among the real-time tests of every worker
    (machine_locks). Its body, not its fixtures: a fixture may hold the PostgreSQL lock (a
    module's shared one, test_db_outage's exclusive one), and taking that lock always before this
    one is what keeps the two workers from waiting on each other for ever."""
    if item.get_closest_marker("realtime") is None:
        yield
        return
    with on_the_wall_clock():
        yield


# Tests of the fast tier (no tier marker) that took longer than this, set-up included, are listed
# at the end of the run: the candidates for `slow` (or for a shorter run of the same rule).
FAST_TIER_MAX_S = 5.0
_fast_tier_seconds: dict[str, float] = {}


def pytest_runtest_logreport(report):
    if not set(MARKERS) & set(report.keywords):
        _fast_tier_seconds[report.nodeid] = _fast_tier_seconds.get(report.nodeid, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter):
    slow = sorted(((s, n) for n, s in _fast_tier_seconds.items() if s > FAST_TIER_MAX_S), reverse=True)
    if slow:
        terminalreporter.section(f"fast-tier tests over {FAST_TIER_MAX_S:.0f} s (mark them slow, or shorten them)")
        for seconds, nodeid in slow:
            terminalreporter.write_line(f"{seconds:7.1f} s  {nodeid}")


@pytest.fixture(scope="module")
def browser():
    """Chromium for a module's browser tests. Not one per session: a running Playwright (sync API)
    holds an event loop in the main thread, so every later test's asyncio.run() and another
    Chromium with other flags (tests/test_reports.py) would fail until it closes."""
    pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")
    from browser import chromium

    with chromium() as b:
        yield b


def circle_reference(radius=1.2, speed=1.2, n=400) -> RacelineReference:
    """A counter-clockwise circle driven at constant speed, starting at the origin heading +x."""
    length = 2 * math.pi * radius
    s = np.linspace(0, length, n, endpoint=False)
    th = s / radius
    return RacelineReference(s, radius * np.sin(th), radius * (1 - np.cos(th)), th, np.full(n, speed),
                             s / speed, length, length / speed)


@pytest.fixture(scope="session")
def circle_ref():
    return circle_reference()


@pytest.fixture(scope="session")
def l_track():
    from controller.track.geometry import load_track

    return load_track(REPO / "tracks" / "l_track.json")


@pytest.fixture(scope="session")
def l_raceline(l_track, tmp_path_factory):
    from controller.params import Params
    from controller.raceline.cache import cached_raceline

    return cached_raceline(l_track, Params(), cache_dir=tmp_path_factory.mktemp("racelines"))


@pytest.fixture
def store(tmp_path):
    """A real Store on a fresh SQLite file (the run manager's and the lap book's tests)."""
    from server.db.store import Store

    s = Store(f"sqlite:///{tmp_path}/t.db")
    yield s
    s.close()


@pytest.fixture
def track(store, l_raceline):
    """The L-track, with its raceline already stored, in `store` (a run needs no optimization)."""
    import json

    from controller.raceline.files import raceline_to_dict

    t = store.create_track("L-track", json.loads((REPO / "tracks" / "l_track.json").read_text()))
    store.save_raceline(t["id"], raceline_to_dict(l_raceline), l_raceline.lap_time_s)
    return t["id"]
