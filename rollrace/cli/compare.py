"""`rollrace compare A.json B.json`: the paper's results table for two recorded runs."""

from __future__ import annotations

import typer

from rollrace.cli.common import fail, print_json, read_json_file


def register(app: typer.Typer) -> None:
    @app.command("compare")
    def compare_cmd(
        run_a: str = typer.Argument(..., help="Candidate run (e.g. roll ON), from `rollrace run -o`."),
        run_b: str = typer.Argument(..., help="Baseline run (e.g. roll OFF)."),
        as_json: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
    ) -> None:
        """Compare candidate run A against baseline run B (lap times, speed, a_y, |CTE|, LTR)."""
        # Imported here so `rollrace --help` does not pay for NumPy.
        from controller.laps import LapsError, compare, format_compare
        from controller.ltr_kinds import format_two_ltrs, two_ltrs
        from controller.params import ParamsError

        a = read_json_file(run_a, "run A")
        b = read_json_file(run_b, "run B")
        try:
            result = compare(a, b)
            result["ltr_kinds"] = two_ltrs(a, b)  # the paper's formula and the contact forces, named
        except (LapsError, ParamsError) as exc:
            fail(str(exc).replace("\n", " "))
        if as_json:
            print_json(result)
        else:
            typer.echo(format_compare(result) + "\n\n" + format_two_ltrs(result["ltr_kinds"]))
