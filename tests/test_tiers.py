"""The suite's tiers (tests/tiers.py): a test that drives a browser, starts Ray or runs on the
wall clock without its marker fails, so `make test-fast` cannot silently take in slow tests."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import tomllib

from tiers import MARKERS, needs_of

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("source, needs", [
    ('with chromium() as b:\n    b.new_page()', {"browser"}),
    ('data = run_in_loopback_namespace("study_cluster.py", work)', {"ray"}),
    ('    import ray\n    ray.init()', {"ray"}),
    ('run_laps(track, raceline, plant, p, laps=1, clock="realtime")', {"realtime"}),
    ('client.post("/api/runs", json={"track_id": tid, "laps": 50, "realtime": True})', {"realtime"}),
    ('m.start(track, "bicycle", True, 5, realtime=True)["id"]', {"realtime"}),
    ('sc.start_run(TOKEN, "bicycle", True, 2, v_max=2.5, realtime=True)', {"realtime"}),
    ('subprocess.Popen([exe, "robot-sim", "--domain", "7"])', {"realtime"}),
    ('sim = Go2WSimServer(p)', {"realtime"}),
    ('[exe, "run", "--plant", "go2w", "--clock", "realtime"]', {"realtime"}),
    # not a tier: a stored run's column, a help text, the lockstep clock, an import of the browser helpers
    ('make_run(store, tid, plant="fourwheel", realtime=True)', set()),
    ('runner.invoke(app, ["robot-sim", "--help"])', set()),
    ('run_laps(track, raceline, plant, p, laps=1, clock="lockstep")', set()),
    ('from browser import HAVE_CHROMIUM, chromium', set()),
])
def test_what_a_test_needs_is_read_from_its_source(source, needs):
    assert needs_of(source) == needs


def test_the_markers_are_the_registered_ones_and_make_test_fast_leaves_them_all_out():
    ini = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--strict-markers" in ini["addopts"]  # a misspelt marker is an error, not a new tier
    assert {line.split(":")[0] for line in ini["markers"]} == set(MARKERS)
    fast = next(ln for ln in (ROOT / "Makefile").read_text().splitlines() if ln.startswith("FAST :="))
    assert all(f"not {m}" in fast for m in MARKERS), fast


PLANTED = '''
import pytest

from helpers import live_run


def chromium():
    raise AssertionError("the planted tests never launch anything")


def test_a_browser_test_without_its_marker():
    if False:
        chromium()


@pytest.mark.browser
def test_a_browser_test_with_its_marker():
    if False:
        chromium()


def test_a_realtime_run_started_by_a_helper():
    if False:
        live_run()


@pytest.fixture
def cluster():
    if False:
        import ray  # noqa: F401
    return "cluster"


def test_ray_in_a_fixture(cluster):
    assert cluster == "cluster"


@pytest.mark.parametrize("n", [1, 2])
def test_a_plain_test(n):
    assert n > 0
'''

HELPERS = '''
def live_run():
    return {"track_id": 1, "laps": 50, "realtime": True}
'''

CONFTEST = f'''
import sys

sys.path.insert(0, {str(ROOT / "tests")!r})
from tiers import MARKERS, check_item


def pytest_configure(config):
    for name, why in MARKERS.items():
        config.addinivalue_line("markers", f"{{name}}: {{why}}")


def pytest_runtest_setup(item):
    check_item(item)
'''


def test_a_planted_unmarked_test_fails_and_a_marked_one_runs(tmp_path):
    """The conftest's check on a planted suite: the browser test without its marker, the one whose
    helper (in another module) starts a realtime run and the one whose fixture imports Ray fail at
    set-up, each naming the marker; the marked one and the plain ones pass; `-m "not browser"` deselects."""
    for name, text in {"conftest.py": CONFTEST, "helpers.py": HELPERS, "test_planted.py": PLANTED}.items():
        (tmp_path / name).write_text(textwrap.dedent(text))
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf", "--rootdir",
                          str(tmp_path), str(tmp_path)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    out = run.stdout + run.stderr
    assert run.returncode == 1 and "3 passed, 3 errors" in out, out
    assert ("test_a_browser_test_without_its_marker is not marked @pytest.mark.browser but it drives Chromium"
            in out), out
    assert "test_a_realtime_run_started_by_a_helper is not marked @pytest.mark.realtime" in out, out
    assert "test_ray_in_a_fixture is not marked @pytest.mark.ray" in out, out
    fast = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                           "-m", "not browser", str(tmp_path)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert "1 deselected" in fast.stdout, fast.stdout + fast.stderr
