"""The study pages in a real browser (Playwright + Debian's Chromium) against a live server.

A finished study in the database (run for real, sequentially, without Ray): the studies list
links to it; its page shows the API's progress, a line chart and a heatmap of a metric against
its axes with roll ON and OFF, and the table of runs with links to each run and to the compare
page. Then a study started from the page's form (the server's own launcher, a driver process
with the sequential executor) is followed by the page until it completes. Any console error
or page error fails.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import httpx
import pyarrow.parquet as pq
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, assert_cells_equal, pixels, serve, sideways_overflow_px

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)]
pytest.importorskip("playwright.sync_api", reason="playwright (Python) is not installed")

TOKEN = "study-page-token"
ROOT = Path(__file__).resolve().parents[1]
SPEC = (f'name = "page-study"\ntrack = "{ROOT / "tracks" / "l_track.json"}"\nplants = ["bicycle"]\n'
        f'roll = ["on", "off"]\nlaps = 1\nseeds = [0]\n[axes]\n"mpc.bounds.v_max" = [2.5, 3.0]\n')
FORM_SPEC = 'name = "from-the-form"\ntrack = "L-track"\nroll = ["on"]\nlaps = 1\n[axes]\n"mpc.bounds.v_max" = [2.5, 3.0]\n'


PROGRESS_VIEWS_JS = """async () => {
  const m = await import('/static/js/study_state.js');
  const p = (done, failed) => ({total: 4, done, failed, remaining: 4 - done - failed});
  return {running: m.progressView({status: 'running', driver: {alive: true}, progress: p(2, 1)}),
          finishing: m.progressView({status: 'completed', driver: {alive: true}, progress: p(4, 0)}),
          done: m.progressView({status: 'completed', driver: {alive: false}, progress: p(4, 0)})};
}"""


def assert_fits(page, table: str) -> None:
    """The table's last heading ends inside its panel, and nothing scrolls sideways."""
    fit = page.evaluate("""(sel) => {
      const t = document.querySelector(sel), ths = t.querySelectorAll('thead th');
      const panel = t.closest('.panel'), pr = panel.getBoundingClientRect();
      return {last: ths[ths.length - 1].getBoundingClientRect().right,
              edge: pr.right - parseFloat(getComputedStyle(panel).paddingRight),
              scroll: t.parentElement.scrollWidth - t.parentElement.clientWidth};
    }""", table)
    assert fit["last"] <= fit["edge"] + 0.5 and fit["scroll"] <= 0, fit


@contextmanager
def study_server(tmp: Path):
    """The app without the 3D view, its studies run by the sequential executor (no Ray)."""
    from rollrace.app import create_app
    from server.settings import Settings

    settings = Settings(database_url=f"sqlite:///{tmp / 'ui.db'}", operator_token=TOKEN, data_dir=str(tmp / "data"),
                        study_executor="sequential")
    with serve(create_app(settings, live_view=False)) as hostport:
        yield f"http://{hostport}", settings


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from rollrace.study import prepare, run_study

    tmp = tmp_path_factory.mktemp("study-page")
    with study_server(tmp) as (url, settings):
        (tmp / "s.toml").write_text(SPEC)
        prep = prepare(tmp / "s.toml", settings.database_url, tmp / "data" / "racelines")
        assert run_study(prep, "sequential", parquet=tmp / "s.parquet")["status"] == "completed"
        yield url, prep.study["id"]


def test_a_finished_studys_page_shows_progress_chart_and_runs(site, browser):
    base_url, sid = site
    SHOTS.mkdir(parents=True, exist_ok=True)
    api = httpx.Client(base_url=base_url, timeout=30)
    study = api.get(f"/api/studies/{sid}").json()
    assert study["status"] == "completed" and len(study["rows"]) == 4
    page = browser.new_context(viewport={"width": 1360, "height": 900}).new_page()
    console = Console(page)

    # The studies list links to it.
    page.goto(base_url + "/studies")
    page.wait_for_selector(f"#studies-body tr[data-study-id='{sid}']")
    row = page.locator(f"#studies-body tr[data-study-id='{sid}']")
    assert "page-study" in row.inner_text() and "completed" in row.inner_text()
    row.locator("a", has_text="page-study").click()
    page.wait_for_url(f"**/studies/{sid}")
    page.wait_for_selector("body[data-ready=true]")

    # Progress: the API's numbers, a full bar.
    assert page.locator("#study-status").inner_text() == "completed"
    assert assert_cells_equal(page, "#progress-text", study) == 3
    assert "4 done" in page.locator("#progress-text").inner_text()
    assert page.evaluate("document.getElementById('bar-done').style.width") == "100%"
    assert "running" not in page.locator("#progress-text").inner_text()
    # What the page says of a study's answer (study_state.js), issue 23: a study marked completed
    # while its driver still writes the results file is not "running"; the page asks again until
    # the driver is gone, and says nothing more then.
    views = page.evaluate(PROGRESS_VIEWS_JS)
    assert views["running"] == {"done": 50, "failed": 25, "note": "running, refreshing every 2 s", "poll": True}
    assert views["finishing"]["done"] == 100 and views["finishing"]["poll"] is True
    assert "running" not in views["finishing"]["note"] and "finishing" in views["finishing"]["note"]
    assert views["done"] == {"done": 100, "failed": 0, "note": "", "poll": False}

    # The line chart: mean |LTR| against v_max, roll ON (blue) and OFF (orange).
    assert page.locator("#c-metric").input_value() == "mean_abs_ltr"
    assert page.locator("#c-x").input_value() == "mpc.bounds.v_max"
    assert page.locator("#heat-box").is_hidden()
    line = pixels(page, "#study-line canvas")
    assert line["blue"] > 50 and line["orange"] > 50, line
    assert "roll ON" in page.locator("#study-line").inner_text() and "roll OFF" in page.locator("#study-line").inner_text()
    page.select_option("#c-metric", "fastest_lap_s")
    assert pixels(page, "#study-line canvas")["hash"] != line["hash"]  # redrawn for the other metric

    # The heatmap: v_max x seed, one map per roll on one scale.
    page.select_option("#c-y", "seed")
    page.wait_for_selector("#heat-box:not([hidden])")
    assert page.locator("#line-box").is_hidden()
    for side in ("#heat-on", "#heat-off"):
        assert pixels(page, side)["colored"] > 1000, side
    assert pixels(page, "#heat-legend")["colored"] > 100
    page.screenshot(path=str(SHOTS / "study.png"), full_page=True)

    # The runs: every metric cell is the API's; links to each run and to its other-roll twin.
    rows = page.locator("#study-runs tbody tr")
    assert rows.count() == 4
    assert assert_cells_equal(page, "#study-runs", study) == 4 * 7
    # Counts are whole numbers (not "0.000"); the table's last column is inside its panel at this width.
    for key in ("lift_offs", "rollovers"):
        shown = page.eval_on_selector_all(f"#study-runs td[data-key$='.{key}']", "els => els.map(e => e.textContent)")
        assert shown == [str(int(r[key])) for r in study["rows"]], (key, shown)
    assert_fits(page, "#study-runs")
    by_id = {r["run_id"]: r for r in study["rows"]}
    hrefs = page.eval_on_selector_all("#study-runs a.run-link", "els => els.map(e => e.getAttribute('href'))")
    assert sorted(hrefs) == sorted(f"/runs/{i}" for i in by_id)
    on_row = next(r for r in study["rows"] if r["roll"])
    twin = next(r for r in study["rows"] if not r["roll"] and r["mpc.bounds.v_max"] == on_row["mpc.bounds.v_max"])
    link = page.locator(f"#study-runs tr[data-run-id='{on_row['run_id']}'] a.twin-link")
    assert link.get_attribute("href") == f"/compare?a={on_row['run_id']}&b={twin['run_id']}"
    # The result table as Parquet (built in the server's heavy-work pool): one row per run.
    with page.expect_download() as download:
        page.click("#dl-parquet")
    assert download.value.suggested_filename == f"study-{sid}-page-study.parquet"
    table = pq.read_table(download.value.path()).to_pylist()
    assert sorted(r["run_id"] for r in table) == sorted(by_id)
    assert all(r["mean_abs_ltr"] == by_id[r["run_id"]]["mean_abs_ltr"] for r in table)
    console.check("study page")

    # Any two runs: select them (OFF first), compare; A is the roll ON one.
    other = next(r for r in study["rows"] if not r["roll"] and r["run_id"] != twin["run_id"])
    assert page.locator("#compare-btn").is_disabled()
    page.check(f"#study-runs tr[data-run-id='{other['run_id']}'] input.pick")
    page.check(f"#study-runs tr[data-run-id='{on_row['run_id']}'] input.pick")
    page.click("#compare-btn")
    page.wait_for_url(f"**/compare?a={on_row['run_id']}&b={other['run_id']}")
    page.wait_for_function("document.querySelector('#cmp-title a.side-a') !== null", timeout=60_000)
    assert f"run {on_row['run_id']}" in page.locator("#cmp-title").inner_text()

    # A run's link opens its page.
    page.go_back()
    page.wait_for_selector("body[data-ready=true]")
    page.click(f"#study-runs tr[data-run-id='{twin['run_id']}'] a.run-link")
    page.wait_for_url(f"**/runs/{twin['run_id']}")
    console.check("compare and run pages", page_messages=False)


def test_the_studies_page_fits_800_px(site, browser):
    base_url, sid = site
    page = browser.new_context(viewport={"width": 800, "height": 900}).new_page()
    console = Console(page)
    page.goto(base_url + "/studies")
    page.wait_for_selector(f"#studies-body tr[data-study-id='{sid}']")
    assert sideways_overflow_px(page) <= 0
    console.check("studies page at 800 px")
    page.close()


def test_a_study_started_from_the_form_is_followed_until_it_completes(site, browser):
    base_url, _ = site
    page = browser.new_context(viewport={"width": 1360, "height": 900}).new_page()
    console = Console(page)
    page.goto(base_url + "/studies")
    page.wait_for_selector("body[data-ready=true]")
    page.fill("#study-spec", FORM_SPEC)
    page.fill("#token", TOKEN)
    page.click("#study-start")
    page.wait_for_url("**/studies/*")
    page.wait_for_selector("body[data-ready=true]")
    # The page polls the API while the driver runs, until the study is marked.
    page.wait_for_selector("body[data-status=completed]", timeout=180_000)
    page.wait_for_function("document.querySelectorAll('#study-runs tbody tr').length === 2")
    sid = int(page.url.rstrip("/").rsplit("/", 1)[1])
    # Once its driver is gone, the page stops asking and no longer says it runs (issue 23).
    page.wait_for_function("!document.querySelector('#progress-text').textContent.includes('refreshing')"
                           " && !document.querySelector('#progress-text').textContent.includes('finishing')", timeout=60_000)
    assert page.evaluate("document.getElementById('bar-done').style.width") == "100%"
    study = httpx.get(f"{base_url}/api/studies/{sid}", timeout=30).json()
    assert study["name"] == "from-the-form" and study["progress"]["done"] == 2
    assert assert_cells_equal(page, "#progress-text", study) == 3
    assert pixels(page, "#study-line canvas")["blue"] > 50  # roll ON only: one curve
    # A spec the server refuses: its one line on the form, nothing started.
    page.goto(base_url + "/studies")
    page.wait_for_selector("body[data-ready=true]")
    page.fill("#study-spec", FORM_SPEC.replace("v_max", "v_maxx"))
    page.click("#study-start")
    page.wait_for_selector("#study-form-msg.error")
    assert "unknown parameter 'mpc.bounds.v_maxx'" in page.locator("#study-form-msg").inner_text()
    console.take_expected("status of 422", 1)
    console.check("studies page", page_messages=False)
