"""Dashboard pages served by FastAPI: runs, one run, a roll ON / OFF comparison, studies, the
track designer.

The pages are static HTML shells; their JavaScript (webui/static/js, plain ES modules, no
build step) reads everything from the REST API (/api/runs..., /api/compare) and the live
WebSocket. Plots use the vendored uPlot (webui/static/vendor/uplot); the LTR-vs-a_y scatter
and the track map are drawn on canvases by our own code. Nothing is fetched from a CDN.

    app.include_router(webui.pages.router)   # GET /, /runs/{id}, /compare, /studies[/{id}], /tracks/design, /static/...
"""

from __future__ import annotations

import html
import json
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from controller.laps import LAP_TIME_METRICS, METRIC_KEYS, METRIC_LABELS, SAMPLE_METRICS
from controller.registry import PLANTS
from controller.study import METRICS as STUDY_METRICS
from server.reports.colors import COLORS
from server.services.run_manager import ACTIVE_STATUSES, RUN_STATUSES, TERMINAL_STATUSES

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
TEMPLATES = Path(__file__).resolve().parent / "templates"

router = APIRouter(tags=["pages"], include_in_schema=False)
router.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

# What the pages' JavaScript needs before its first request: plant names, run statuses and the
# labels of the paper's table rows, in the paper's order (compare() and summarize() keys). The
# start form's ranges come from GET /api/limits.
CONFIG = {
    "plants": list(PLANTS),
    "run_statuses": list(RUN_STATUSES),
    "live_statuses": list(ACTIVE_STATUSES),
    "terminal_statuses": list(TERMINAL_STATUSES),
    "metric_keys": list(METRIC_KEYS),
    "metric_labels": dict(METRIC_LABELS),
    "lap_metric_keys": [r[0] for r in SAMPLE_METRICS],
    "lap_time_keys": [k for k, _ in LAP_TIME_METRICS],
    # a study's result rows: the metrics of each run (controller.study.results.METRICS)
    "study_metrics": list(STUDY_METRICS),
    # the run colours of every view: a / roll_on blue, b / roll_off orange (server/reports/colors.py)
    "colors": dict(COLORS),
}


@lru_cache(maxsize=None)
def _template(name: str) -> str:
    return (TEMPLATES / name).read_text(encoding="utf-8")


def _page(title: str, body: str, script: str) -> HTMLResponse:
    config = json.dumps(CONFIG).replace("</", "<\\/")
    text = (
        _template("layout.html")
        .replace("{{title}}", html.escape(title))
        .replace("{{config}}", config)
        .replace("{{script}}", script)
        .replace("{{body}}", _template(body))
    )
    return HTMLResponse(text, headers={"Cache-Control": "no-cache"})


def _error_page(status: int, heading: str, message: str, back: str, back_text: str) -> HTMLResponse:
    """A page's own error (an address that names no run): a page with the reason and a link
    back, not the API's JSON 422. No script: nothing on it to load."""
    body = (_template("error.html").replace("{{heading}}", html.escape(heading)).replace("{{message}}", html.escape(message))
            .replace("{{back}}", html.escape(back)).replace("{{back_text}}", html.escape(back_text)))
    text = (_template("layout.html").replace("{{title}}", html.escape(f"rollrace: {heading}"))
            .replace("{{config}}", json.dumps(CONFIG).replace("</", "<\\/"))
            .replace('<script type="module" src="/static/js/{{script}}"></script>\n', "")
            .replace("{{body}}", body))
    return HTMLResponse(text, status_code=status, headers={"Cache-Control": "no-cache"})


def _page_id(text: str) -> int | None:
    """A page address's id: a positive integer of at most 18 digits, else None."""
    return int(text) if text.isascii() and text.isdigit() and 0 < len(text) <= 18 and int(text) > 0 else None


@router.get("/", response_class=HTMLResponse)
def dashboard() -> HTMLResponse:
    """Runs table with filters and compare selection; start / stop / e-stop panel."""
    return _page("rollrace: runs", "dashboard.html", "dashboard.js")


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(run_id: str) -> HTMLResponse:
    """One run: status (live over the WebSocket while it runs), laps, plots, reports."""
    rid = _page_id(run_id)
    if rid is None:
        return _error_page(404, "No such run", f"'{run_id[:40]}' is not a run id: a run's page is /runs/ and its number.",
                           "/", "Back to the runs")
    return _page(f"rollrace: run {rid}", "run.html", "run.js")


@router.get("/compare", response_class=HTMLResponse)
def compare_page() -> HTMLResponse:
    """A (roll ON) vs B (roll OFF): the paper's table, LTR vs a_y, laps overlaid, reports."""
    return _page("rollrace: compare", "compare.html", "compare.js")


@router.get("/compare/laps", response_class=HTMLResponse)
def compare_laps_page() -> HTMLResponse:
    """Any laps of any runs against a reference lap: traces, delta time, sectors, theoretical
    best, a delta-time map with the track's edges, histograms, channel math."""
    return _page("rollrace: compare laps", "compare_laps.html", "compare_laps.js")


@router.get("/tracks/design", response_class=HTMLResponse)
def track_design_page() -> HTMLResponse:
    """The track designer: both kinds of track edited top-down in SVG (?id=N: a stored track),
    checked live by the server, saved through the track API, its raceline computed as a job."""
    return _page("rollrace: track designer", "track_design.html", "track_designer.js")


@router.get("/studies", response_class=HTMLResponse)
def studies_page() -> HTMLResponse:
    """The studies, newest first, with their progress; start one from a spec."""
    return _page("rollrace: studies", "studies.html", "studies.js")


@router.get("/studies/{study_id}", response_class=HTMLResponse)
def study_page(study_id: str) -> HTMLResponse:
    """One study: progress while it runs, a metric against one or two axes (roll ON vs OFF),
    the runs with links to each run and to compare any two."""
    sid = _page_id(study_id)
    if sid is None:
        return _error_page(404, "No such study", f"'{study_id[:40]}' is not a study id: a study's page is /studies/ and its "
                           "number.", "/studies", "Back to the studies")
    return _page(f"rollrace: study {sid}", "study.html", "study.js")
