"""`rollrace --help` and every command's own help, as a terminal 120 columns wide shows them.

A listing (`rollrace --help`, `rollrace bench --help`, ...) gives each command one line: a summary
sentence; the rest belongs in the command's own help. Help texts go through Rich markup, which
drops a lowercase word in brackets ("[s]", "[m/s]") unless it is escaped.
"""

import pytest
from rich.text import Text
from typer.main import get_command
from typer.testing import CliRunner

from rollrace.cli import app

WIDTH = 120
runner = CliRunner()


def _commands(group, path=()):
    """(path, command) for every command under the group, the group's own included."""
    yield path, group
    for name, cmd in getattr(group, "commands", {}).items():
        if not cmd.hidden:
            yield from _commands(cmd, (*path, name))


ALL = list(_commands(get_command(app)))
GROUPS = [(path, cmd) for path, cmd in ALL if hasattr(cmd, "commands")]


def _name(path) -> str:
    return " ".join(("rollrace", *path))


def _help(path) -> str:
    res = runner.invoke(app, [*path, "--help"], env={"COLUMNS": str(WIDTH)}, terminal_width=WIDTH)
    assert res.exit_code == 0, (path, res.output)
    return res.output


def listing(output: str) -> dict[str, list[str]]:
    """The Commands panel of a group's help: each command's name and its rows of text."""
    rows: dict[str, list[str]] = {}
    panel = output.split("─ Commands ", 1)[1].split("╰", 1)[0]
    for line in panel.splitlines()[1:]:
        body = line.strip().strip("│").rstrip()
        if not body.strip():
            continue
        if body.startswith(" ") and body[1] != " ":  # "│ name   summary": a new command
            name, _, text = body.strip().partition(" ")
            rows[name] = [text.strip()]
        else:  # "│             more": the row before goes on
            rows[list(rows)[-1]].append(body.strip())
    return rows


@pytest.mark.parametrize("path, group", GROUPS, ids=[" ".join(p) or "rollrace" for p, _ in GROUPS])
def test_a_listing_gives_each_command_one_sentence_on_one_line(path, group):
    rows = listing(_help(path))
    assert set(rows) == {name for name, cmd in group.commands.items() if not cmd.hidden}
    for name, text in rows.items():
        assert len(text) == 1, f"`{_name(path)} --help`: {name} takes {len(text)} lines: {text}"
        assert text[0].endswith("."), f"{name}: its summary does not end a sentence: {text[0]!r}"


def test_the_listing_parser_sees_a_summary_that_runs_on():
    """The check above can fail: two rows of one command read as two lines."""
    panel = ("╭─ Commands ──╮\n"
             "│ run       Drive laps.                │\n"
             "│ identify  The delay of delivered vs  │\n"
             "│           commanded                  │\n"
             "╰─────────────╯\n")
    assert listing(panel) == {"run": ["Drive laps."], "identify": ["The delay of delivered vs", "commanded"]}


def _texts(cmd):
    yield cmd.help or ""
    for p in cmd.params:
        yield getattr(p, "help", None) or ""


@pytest.mark.parametrize("path, cmd", ALL, ids=[" ".join(p) or "rollrace" for p, _ in ALL])
def test_every_help_text_shows_its_brackets(path, cmd):
    for text in _texts(cmd):
        shown = Text.from_markup(text).plain
        assert shown == text.replace("\\[", "["), f"`{_name(path)}`: Rich drops part of {text!r}"


@pytest.mark.parametrize("path, cmd", ALL, ids=[" ".join(p) or "rollrace" for p, _ in ALL])
def test_every_command_help_opens_with_a_sentence(path, cmd):
    out = _help(path)
    assert "Usage:" in out
    summary = (cmd.help or "").split("\n\n", 1)[0]
    assert summary and "\n" not in summary.strip(), f"`{_name(path)}`: a summary of several lines"
    assert summary.strip().endswith("."), f"`{_name(path)}`: {summary!r} does not end a sentence"
