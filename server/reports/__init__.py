"""Report builders: pure functions from run documents to bytes.

A run document is {"meta", "laps", "summary", "samples": {column: [...]}, "events"} as
controller.runfile.run_document writes it (the server builds the same shape from its database);
a comparison takes two of them plus controller.laps.compare(a, b). Optional `track` arguments
(a controller.track.Track or a track dict; default doc["track"] when present) add the track's
boundaries to maps, replays and recordings.
"""

from __future__ import annotations

from typing import Any, Mapping

from server.reports._doc import ReportError, compare_stem, filename_stem
from server.reports.html import compare_report_html, run_report_html
from server.reports.ltr_bins import ltr_headline
from server.reports.mcap import MCAP_MAGIC, run_recording_mcap
from server.reports.pdf import compare_report_pdf, run_report_pdf
from server.reports.rrd import RRD_MAGIC, run_recording_rrd
from server.reports.tables import laps_csv, samples_csv, samples_parquet

REPORT_FORMATS = frozenset({"csv", "parquet", "html", "pdf", "rrd", "mcap"})
COMPARE_FORMATS = frozenset({"html", "pdf"})

MEDIA_TYPES = {
    "csv": "text/csv; charset=utf-8",
    "parquet": "application/vnd.apache.parquet",
    "html": "text/html; charset=utf-8",
    "pdf": "application/pdf",
    "rrd": "application/octet-stream",  # rerun registers no media type
    "mcap": "application/octet-stream",  # nor does MCAP
}


def _format(fmt: Any, allowed: frozenset[str], what: str) -> str:
    f = fmt.strip().lower().lstrip(".") if isinstance(fmt, str) else None
    if f not in allowed:
        raise ValueError(f"unknown {what} format {fmt!r} (use one of: {', '.join(sorted(allowed))})")
    return f


def build_run_report(doc: Mapping[str, Any], fmt: str, track: Any = None,
                     raceline: Any = None) -> tuple[bytes, str, str]:
    """(content, media type, file name) of one run's report in `fmt` (one of REPORT_FORMATS).

    csv: the samples, one row per sample with a lap column (laps_csv gives the lap table).
    raceline (mcap only; default doc["raceline"]): drawn by speed in the recording's scene.
    """
    f = _format(fmt, REPORT_FORMATS, "report")
    if f == "csv":
        data = samples_csv(doc)
    elif f == "parquet":
        data = samples_parquet(doc)
    elif f == "html":
        data = run_report_html(doc, track=track).encode("utf-8")
    elif f == "pdf":
        data = run_report_pdf(doc, track=track)
    elif f == "mcap":
        data = run_recording_mcap(doc, track=track, raceline=raceline)
    else:
        data = run_recording_rrd(doc, track=track)
    return data, MEDIA_TYPES[f], f"{filename_stem(doc)}.{f}"


def build_compare_report(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any] | None,
                         fmt: str, track: Any = None) -> tuple[bytes, str, str]:
    """(content, media type, file name) of the A (roll ON) vs B (roll OFF) report: html or pdf.
    cmp: controller.laps.compare(doc_a, doc_b) (computed when None)."""
    f = _format(fmt, COMPARE_FORMATS, "comparison report")
    if f == "html":
        data = compare_report_html(doc_a, doc_b, cmp, track=track).encode("utf-8")
    else:
        data = compare_report_pdf(doc_a, doc_b, cmp, track=track)
    return data, MEDIA_TYPES[f], f"{compare_stem(doc_a, doc_b)}.{f}"


__all__ = [
    "COMPARE_FORMATS", "MCAP_MAGIC", "MEDIA_TYPES", "REPORT_FORMATS", "RRD_MAGIC", "ReportError", "build_compare_report",
    "build_run_report", "compare_report_html", "compare_report_pdf", "laps_csv", "ltr_headline", "run_recording_mcap",
    "run_recording_rrd",
    "run_report_html", "run_report_pdf", "samples_csv", "samples_parquet",
]
