"""The long commands say how far they are on stderr (a line per lap when piped, with the ETA), keep
stdout for results, and print no progress under --json. Run as a user runs them, on 1-2 laps."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

from rollrace.cli.progress import Progress

ROOT = Path(__file__).resolve().parents[1]
LAP_LINE = re.compile(r"^(?P<what>[\w-]+): (?P<run>roll (?:ON|OFF)): lap (?P<n>\d+)/(?P<laps>\d+) (?P<t>\d+\.\d+) s "
                      r"\| (?P<done>\d+)/(?P<total>\d+) laps, \d+:\d\d:\d\d elapsed, ETA \d+:\d\d:\d\d$")


def _rollrace(*args):
    exe = Path(sys.executable).with_name("rollrace")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=ROOT, timeout=600)


def _lap_lines(stderr: str) -> list[dict]:
    return [m.groupdict() for m in map(LAP_LINE.match, stderr.splitlines()) if m]


def test_demo_shows_each_lap_with_the_eta_on_stderr(tmp_path):
    res = _rollrace("demo", "--laps", "2", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = _lap_lines(res.stderr)
    assert [(x["run"], x["n"], x["done"]) for x in lines] == [
        ("roll ON", "1", "1"), ("roll ON", "2", "2"), ("roll OFF", "1", "3"), ("roll OFF", "2", "4")], res.stderr
    assert all(x["what"] == "demo" and x["laps"] == "2" and x["total"] == "4" for x in lines)
    # the lap times shown are the laps the run files hold
    on = json.loads((tmp_path / "demo_bicycle_roll_on.json").read_text())
    assert [f"{lp['time_s']:.2f}" for lp in on["laps"]] == [x["t"] for x in lines[:2]]
    assert "driving 2 laps with roll ON" in res.stderr
    assert not _lap_lines(res.stdout) and "lap 1/2" not in res.stdout  # stdout: the results only
    assert "Max mean |LTR| reduction" in res.stdout


def test_demo_json_prints_no_progress(tmp_path):
    res = _rollrace("demo", "--laps", "1", "--out", str(tmp_path), "--json")
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == "", res.stderr
    cmp = json.loads(res.stdout)
    assert set(cmp["metrics"]) >= {"mean_lap_time_s", "mean_abs_ltr"}


def test_paper_table_shows_each_run_and_lap(tmp_path):
    res = _rollrace("experiment", "paper-table", "--plant", "bicycle", "--laps", "1", "-o", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = _lap_lines(res.stderr)
    assert [(x["what"], x["run"], x["done"], x["total"]) for x in lines] == [
        ("paper-table", "roll OFF", "1", "2"), ("paper-table", "roll ON", "2", "2")], res.stderr
    assert "paper-table: bicycle: 1 laps roll OFF" in res.stderr
    assert "lap 1/1" not in res.stdout


def test_progress_lines_count_eta_and_throttle():
    out = io.StringIO()
    p = Progress("job", 4, "runs", stream=out, tty=False)
    p.note("starting")
    p.step("first")
    for k in range(200):  # a solver's many callbacks: lines at most every 2 s, and the last one
        p.set(1 + 3 * k / 199, "solving")
    lines = out.getvalue().splitlines()
    assert lines[0] == "job: starting"
    assert re.fullmatch(r"job: first \| 1/4 runs, 0:00:\d\d elapsed, ETA 0:00:\d\d", lines[1])
    assert 2 <= len(lines) <= 4 and lines[-1].startswith("job: solving | 4/4 runs"), lines
    quiet = io.StringIO()
    q = Progress("job", 2, quiet=True, stream=quiet, tty=False)
    q.note("x"), q.step("y"), q.on_lap("roll ON", 2)(type("Lap", (), {"lap": 1, "time_s": 8.0})())
    assert quiet.getvalue() == "" and q.done == 2


def test_on_lap_per_run_counts_a_run_at_its_last_lap():
    out = io.StringIO()
    p = Progress("calibrate", 2, "runs", stream=out, tty=False)
    cb = p.on_lap("roll ON", 2, per_run=True)
    for n in (0, 1, 2):
        cb(type("Lap", (), {"lap": n, "time_s": 8.0})())
    lines = out.getvalue().splitlines()
    assert lines[:2] == ["calibrate: roll ON: out-lap done 8.00 s", "calibrate: roll ON: lap 1/2 8.00 s"]
    assert lines[2].startswith("calibrate: roll ON: lap 2/2 8.00 s | 1/2 runs") and p.done == 1
