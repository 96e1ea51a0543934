"""`rollrace report RUN [RUN_B] -o FILE`: a run's report, or the A vs B comparison, from run files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rollrace.cli.common import fail, read_json_file


def report(
    runs: Annotated[list[Path], typer.Argument(help="One run file (`rollrace run -o`), or two: A (roll ON) and B (roll OFF).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="File to write; its suffix picks the format.")],
    fmt: Annotated[Optional[str], typer.Option("--format", help="html, pdf, csv, parquet or rrd (one run); html or pdf (two).")] = None,
    track: Annotated[Optional[Path], typer.Option("--track", "-t", help="Track file: its boundaries on the maps.")] = None,
) -> None:
    """Write the report of one run (html, pdf, csv samples, parquet, rerun .rrd) or of A vs B (html, pdf)."""
    # The report builders live with the server (they serve the same files over HTTP); imported
    # here, at the command's edge, as `serve` does.
    from controller.laps import LapsError
    from controller.track.geometry import TrackError, load_track
    from server.reports import COMPARE_FORMATS, REPORT_FORMATS, ReportError, build_compare_report, build_run_report

    if not 1 <= len(runs) <= 2:
        fail(f"give one run (its report) or two (A vs B), not {len(runs)}")
    f = (fmt or output.suffix.lstrip(".")).lower()
    allowed = REPORT_FORMATS if len(runs) == 1 else COMPARE_FORMATS
    if f not in allowed:
        fail(f"unknown {'report' if len(runs) == 1 else 'comparison report'} format '{f or output.name}' "
             f"(use --format or a suffix: {', '.join(sorted(allowed))})")
    trk = None
    if track is not None:
        try:
            trk = load_track(track)
        except TrackError as exc:
            fail(str(exc))
        except OSError as exc:
            fail(f"cannot read {track}: {exc.strerror}")
    docs = [read_json_file(str(p), f"run {'AB'[k] if len(runs) == 2 else ''}".strip()) for k, p in enumerate(runs)]
    try:
        if len(docs) == 1:
            data, _, _ = build_run_report(docs[0], f, track=trk)
        else:
            data, _, _ = build_compare_report(docs[0], docs[1], None, f, track=trk)
    except (ReportError, LapsError, ValueError) as exc:
        fail(str(exc).replace("\n", " "))
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        tmp = output.with_name(output.name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(output)
    except OSError as exc:
        fail(f"cannot write {output}: {exc.strerror}")
    typer.echo(f"wrote {output} ({f}, {len(data)} bytes)")


def register(app: typer.Typer) -> None:
    app.command("report")(report)
