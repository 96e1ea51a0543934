"""`rollrace report RUN [RUN_B] -o FILE`: a run's report, or the A vs B comparison, from run files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rollrace.cli.common import fail, read_json_file


def _write(path: Path, data: bytes) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError as exc:
        fail(f"cannot write {path}: {exc.strerror}")


def report(
    runs: Annotated[list[Path], typer.Argument(help="One run file (`rollrace run -o`), or two: A (roll ON) and B (roll OFF).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="File to write; its suffix picks the format.")],
    fmt: Annotated[Optional[str], typer.Option("--format", help="html, pdf, csv, parquet, rrd or mcap (one run); html or pdf (two).")] = None,
    track: Annotated[Optional[Path], typer.Option("--track", "-t", help="Track file: its boundaries on the maps.")] = None,
    raceline: Annotated[Optional[Path], typer.Option("--raceline", help="Raceline file (`rollrace raceline -o`): drawn by speed in the .mcap's scene.")] = None,
) -> None:
    """Write one run's report (html, pdf, csv, parquet, rerun .rrd, Foxglove .mcap) or A vs B's (html, pdf).

    An .mcap gets the Foxglove layout beside it (NAME.foxglove-layout.json: import it in Foxglove's layouts menu).
    """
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
    if raceline is not None and f != "mcap":
        fail(f"--raceline is drawn in .mcap recordings only, not in {f}")
    trk = None
    if track is not None:
        try:
            trk = load_track(track)
        except TrackError as exc:
            fail(str(exc))
        except OSError as exc:
            fail(f"cannot read {track}: {exc.strerror}")
    rl = None
    if raceline is not None:
        from controller.raceline.files import load_raceline_json
        from controller.raceline.line import RacelineError

        try:
            rl = load_raceline_json(raceline)
        except RacelineError as exc:
            fail(str(exc))
    docs = [read_json_file(str(p), f"run {'AB'[k] if len(runs) == 2 else ''}".strip()) for k, p in enumerate(runs)]
    try:
        if len(docs) == 1:
            data, _, _ = build_run_report(docs[0], f, track=trk, raceline=rl)
        else:
            data, _, _ = build_compare_report(docs[0], docs[1], None, f, track=trk)
    except (ReportError, LapsError, ValueError) as exc:
        fail(str(exc).replace("\n", " "))
    _write(output, data)
    typer.echo(f"wrote {output} ({f}, {len(data)} bytes)")
    if f == "mcap":  # Foxglove opens the file; the layout arranges it (Layouts, Import from file)
        from server.reports.foxglove_layout import shipped_layout

        layout = output.with_name(output.stem + ".foxglove-layout.json")
        _write(layout, shipped_layout())
        typer.echo(f"wrote {layout} (the Foxglove layout: import it in Foxglove's Layouts menu)")


def register(app: typer.Typer) -> None:
    app.command("report")(report)
