"""Progress on the dashboard (issue 23, item 8), in Chromium against the live app: a running run's
stage ("lap k of n" with the share of the lap driven) in the runs table and on its page, moving
with the live socket, gone once the run has ended; a running study in the dashboard's "Studies
running" panel with its runs done, linking its page. What the pages say is compared with the API."""

from __future__ import annotations

import httpx
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, Console, app_server

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "progress-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from server.db.studies import StudyStore

    with app_server(tmp_path_factory.mktemp("progress"), TOKEN) as (url, app):
        store = app.state.store
        track = store.get_track_by_name("L-track")["id"]
        studies = StudyStore(store)
        study = studies.open_study("seeded-study", {"name": "seeded-study"}, 4)
        studies.add_point_run(study["id"], "p0", track_id=track, plant="bicycle", roll=True, laps=1, v_max=2.5, seed=0,
                              params={}, code_version="test", status="completed", error=None, summary={},
                              lap_rows=[])
        yield url, httpx.Client(base_url=url, timeout=30), track, study["id"]


def test_a_runs_stage_and_a_running_study_show_on_the_dashboard_and_the_run_page(served, browser):
    url, api, track, study_id = served
    page = browser.new_page(viewport={"width": 1366, "height": 900})
    console = Console(page)
    page.goto(f"{url}/")
    # the running study: its name links its page, with its runs done of its total
    page.wait_for_selector(f"#studies-live li[data-study-id='{study_id}']")
    line = page.text_content(f"#studies-live li[data-study-id='{study_id}']")
    assert "seeded-study" in line and "1 of 4 runs" in line, line
    assert page.get_attribute(f"#studies-live li[data-study-id='{study_id}'] a", "href") == f"/studies/{study_id}"

    # A long lockstep run (the raceline stage lasts ~1.5 s on the L-track, too short to catch by
    # polling: test_run_stage.py sees it in the status messages; the rows draw every stage alike).
    r = api.post("/api/runs", json={"track_id": track, "plant": "bicycle", "roll": True, "laps": 100}, headers=AUTH)
    assert r.status_code == 202, r.text
    rid = r.json()["id"]
    row = f"#runs-body tr[data-run-id='{rid}']"
    try:
        page.wait_for_selector(f"{row} .stage[data-stage='lap']", timeout=120_000)
        shown = page.text_content(f"{row} .stage")
        k = int(shown.split()[1])
        assert shown.startswith("lap ") and " of 100, " in shown and shown.endswith("%"), shown
        stage = api.get(f"/api/runs/{rid}").json()["live"]["stage"]
        assert stage["name"] == "lap" and stage["n"] == 100 and k <= stage["k"] <= k + 8, (shown, stage)

        run_page = browser.new_page(viewport={"width": 1366, "height": 900})
        run_console = Console(run_page)
        run_page.goto(f"{url}/runs/{rid}")
        run_page.wait_for_selector("#run-stage .stage[data-stage='lap']", timeout=60_000)
        first = run_page.text_content("#run-stage")
        # it moves with the live socket's status messages, the share of the lap with it
        run_page.wait_for_function("(t) => document.getElementById('run-stage').textContent !== t", arg=first,
                                   timeout=30_000)
        assert " of 100, " in run_page.text_content("#run-stage")
    finally:
        assert api.post(f"/api/runs/{rid}/stop", headers=AUTH).status_code == 200
    # once the run is over its stage is gone from both pages
    page.wait_for_function(f"() => document.querySelector(\"{row}\")?.dataset.status === 'stopped'", timeout=60_000)
    assert page.query_selector(f"{row} .stage") is None
    run_page.wait_for_function("() => document.getElementById('run-stage').hidden", timeout=60_000)
    console.check("dashboard")
    run_console.check("run page")
    page.close()
    run_page.close()
