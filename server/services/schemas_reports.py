"""The API's response objects for comparisons and the files it serves (see schemas.py for the
rules). A file's answer is its bytes: OpenAPI gets each media type with a named binary schema
(`file_responses`). The media types are written out here because server.reports (matplotlib)
is imported only when a report is built; tests/test_openapi.py holds them to
server.reports.MEDIA_TYPES."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from server.services.schemas import Open

# format -> media type, as server.reports.MEDIA_TYPES has them (without the charset)
RUN_REPORT_MEDIA = {"csv": "text/csv", "html": "text/html", "parquet": "application/vnd.apache.parquet",
                    "pdf": "application/pdf", "rrd": "application/octet-stream", "mcap": "application/octet-stream"}
COMPARE_REPORT_MEDIA = {f: RUN_REPORT_MEDIA[f] for f in ("html", "pdf")}


class MetricPair(Open):
    a: float | None = None
    b: float | None = None
    delta_pct: float | None = None


class Comparison(Open):
    """GET /api/compare: run A (roll ON) against run B (roll OFF), the paper's table
    (controller.laps.compare) and what the page draws (server.services.compare_view)."""

    metrics: dict[str, MetricPair] | None = Field(None, description="metric -> A, B and A's change from B [%]")
    ltr_bins: list[dict[str, Any]] | None = None
    ltr_reduction_max_pct: float | None = None
    ltr_bin_width: float | None = None
    a: dict[str, Any] | None = None
    b: dict[str, Any] | None = None
    nothing_to_compare: Any = None
    ltr_headline_pct: float | None = None
    track_outline: dict[str, Any] | None = None


class LapsComparison(Open):
    """GET /api/compare/laps: the picked laps against the reference lap
    (server.services.lap_compare.compare_laps), with each track's outline."""

    ref: dict[str, Any] | None = None
    channel: str | None = None
    n_sectors: int | None = None
    points: int | None = None
    normalised: bool | None = None
    note: str | None = None
    laps: list[dict[str, Any]] | None = None
    best: Any = None
    hist: dict[str, Any] | None = None
    runs: list[dict[str, Any]] | None = None
    tracks: dict[str, Any] | None = None


def file_responses(name: str, media_types) -> dict:
    """The 200 entry of a route answering a file: each media type with the binary schema `name`."""
    content = {mt: {"schema": {"title": name, "type": "string", "format": "binary"}} for mt in media_types}
    return {200: {"description": f"the {name} file (Content-Disposition: attachment)", "content": content}}


RUN_REPORT_RESPONSES = file_responses("RunReport", RUN_REPORT_MEDIA.values())
COMPARE_REPORT_RESPONSES = file_responses("ComparisonReport", COMPARE_REPORT_MEDIA.values())
PARQUET_RESPONSES = file_responses("StudyResults", (RUN_REPORT_MEDIA["parquet"],))
