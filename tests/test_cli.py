"""The `rollrace` command line, run as a user runs it: real files, real exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rollrace.cli import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


def _rollrace(*args, cwd=ROOT):
    exe = Path(sys.executable).with_name("rollrace")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_every_command_has_help():
    for cmd in (["--help"], ["run", "--help"], ["raceline", "--help"], ["compare", "--help"], ["demo", "--help"],
                ["track", "--help"], ["track", "validate", "--help"], ["track", "show", "--help"],
                ["bench", "--help"], ["bench", "mpc", "--help"], ["bench", "raceline", "--help"], ["bench", "all", "--help"],
                ["bench", "plants", "--help"], ["experiment", "--help"], ["experiment", "paper-table", "--help"],
                ["experiment", "sweep", "--help"], ["report", "--help"], ["robot-sim", "--help"]):
        res = runner.invoke(app, cmd)
        assert res.exit_code == 0, (cmd, res.output)
        assert "Usage" in res.output


@pytest.fixture(scope="module")
def bad_tracks(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "malformed.json").write_text('{"width_m": 1.1, "segments": [[1, 0],')
    (d / "open.json").write_text(json.dumps({"width_m": 1.1, "segments": [[2.0, 0.0], [3.0, 1.0]]}))
    # figure eight from control points: the centerline crosses itself
    import math
    pts = [[math.sin(2 * math.pi * k / 24) * 3, math.sin(4 * math.pi * k / 24) * 1.5] for k in range(24)]
    (d / "eight.json").write_text(json.dumps({"width_m": 0.8, "points": pts}))
    (d / "negative.json").write_text(json.dumps({"width_m": -1.0, "segments": [[3.14159265, 1.0]] * 2}))
    return d


@pytest.mark.parametrize("args, message", [
    (["run", "--track", "{d}/missing.json", "--laps", "1"], "not found"),
    (["run", "--track", "{d}/malformed.json", "--laps", "1"], "not valid JSON"),
    (["run", "--track", "{d}/open.json", "--laps", "1"], "not closed"),
    (["run", "--track", "{d}/eight.json", "--laps", "1"], "crosses itself"),
    (["run", "--track", "{d}/negative.json", "--laps", "1"], "width"),
    (["run", "--plant", "tank", "--laps", "1"], "unknown plant 'tank'"),
    (["run", "--roll", "sideways", "--laps", "1"], "--roll must be on or off (or true/false), got 'sideways'"),
    (["run", "--v-max", "-1", "--laps", "1"], "mpc.bounds.v_max (-1.0) must exceed mpc.bounds.v_min (0.3)"),
    # the API answers the same words for the same value (test_api.test_v_max_at_or_below_v_min_is_refused)
    (["run", "--v-max", "0.2", "--laps", "1"], "mpc.bounds.v_max (0.2) must exceed mpc.bounds.v_min (0.3)"),
    (["run", "--vmax", "0.2", "--laps", "1"], "mpc.bounds.v_max (0.2) must exceed mpc.bounds.v_min (0.3)"),
    (["run", "--v-max", "2", "--vmax", "2", "--laps", "1"], "give --v-max only"),
    (["run", "--v-max", "6.5", "--laps", "1"], "mpc.bounds.v_max (6.5) must be at most 6.0 m/s for a run"),
    (["run", "--laps", "0"], "laps must be between 1 and 100, got 0"),
    (["run", "--laps", "101"], "laps must be between 1 and 100, got 101"),
    (["run", "--seed", "-1", "--laps", "1"], "seed must be between 0 and"),
    (["run", "--roll-model", "paper", "--plant", "fourwheel", "--laps", "1"], "roll_model applies to the bicycle plant"),
    (["run", "--roll-model", "stiff", "--laps", "1"], "unknown roll model 'stiff'"),
    (["raceline", "{d}/open.json", "-o", "{d}/out.json"], "not closed"),
    (["compare", "{d}/missing.json", "{d}/malformed.json"], "not found"),
    (["run", "--plant", "bicycle", "--robot-model", "{d}/missing.xml", "--laps", "1"],
     "robot_model applies to the mujoco and go2w plants, not to 'bicycle'"),
    (["run", "--plant", "mujoco", "--robot-model", "{d}/missing.xml", "--laps", "1"], "robot model not found"),
    (["experiment", "sweep", "--from", "0.3", "--to", "2"], "mpc.bounds.v_max (0.3) must exceed mpc.bounds.v_min (0.3)"),
    (["experiment", "paper-table", "--plant", "tank"], "unknown plant 'tank'"),
    (["experiment", "sweep", "--from", "3", "--to", "2"], "need 0 < --from <= --to"),
])
def test_bad_input_is_one_line_and_exit_code_2(bad_tracks, args, message):
    res = _rollrace(*[a.format(d=bad_tracks) for a in args])
    assert res.returncode == 2, res.stderr
    err_lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(err_lines) == 1 and message in err_lines[0], res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.slow
def test_run_json_and_output_file_then_compare(tmp_path):
    out_on, out_off = tmp_path / "on.json", tmp_path / "off.json"
    res = _rollrace("run", "--track", "tracks/l_track.json", "--plant", "bicycle", "--roll", "on", "--laps", "1",
                    "--seed", "1", "--json", "-o", str(out_on))
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["laps"][0]["lap"] == 1 and doc["laps"][0]["time_s"] > 0
    s = doc["summary"]
    for key in ("mean_lap_time_s", "fastest_lap_s", "slowest_lap_s", "mean_speed_mps", "peak_speed_mps",
                "mean_lateral_accel_mps2", "peak_lateral_accel_mps2", "mean_abs_cte_m", "peak_abs_cte_m",
                "mean_abs_ltr", "peak_abs_ltr", "deadline_misses", "rollovers", "completed_laps"):
        assert key in s, key
    assert set(s["mpc_solve_ms"]) == {"median", "p90", "p99", "max"}
    assert s["completed_laps"] == 1
    run = json.loads(out_on.read_text())
    assert run["meta"]["roll"] is True and run["meta"]["seed"] == 1
    assert run["meta"]["params"]["mpc"]["n"] == 35  # the run records its parameters
    assert len(run["samples"]["t"]) == len(run["samples"]["ltr"]) > 100

    res = _rollrace("run", "--roll", "off", "--laps", "1", "-o", str(out_off))
    assert res.returncode == 0, res.stderr
    assert "Mean lap time" in res.stdout
    res = _rollrace("compare", str(out_on), str(out_off), "--json")
    assert res.returncode == 0, res.stderr
    cmp = json.loads(res.stdout)
    assert set(cmp) >= {"metrics", "ltr_bins", "ltr_reduction_max_pct"}
    m = cmp["metrics"]["mean_lap_time_s"]
    assert m["delta_pct"] == pytest.approx(100 * (m["a"] - m["b"]) / m["b"])
    assert cmp["ltr_reduction_max_pct"] > 30  # roll ON leans: less load transfer at the same a_y
    res = _rollrace("compare", str(out_on), str(out_off))
    assert "Mean lap time" in res.stdout and "reduction" in res.stdout

    # reports from the same files: one run's, and A vs B
    html = tmp_path / "rep" / "on.html"
    res = _rollrace("report", str(out_on), "-o", str(html), "--track", "tracks/l_track.json")
    assert res.returncode == 0, res.stderr
    page = html.read_text()
    assert page.startswith("<!DOCTYPE html>") and "Mean lap time" in page and "http://" not in page
    pdf = tmp_path / "cmp.pdf"
    res = _rollrace("report", str(out_on), str(out_off), "-o", str(pdf))
    assert res.returncode == 0, res.stderr
    assert pdf.read_bytes()[:5] == b"%PDF-"
    res = _rollrace("report", str(out_on), "-o", str(tmp_path / "s.dat"), "--format", "csv")
    assert res.returncode == 0 and (tmp_path / "s.dat").read_text().count("\n") == len(run["samples"]["t"]) + 1
    for args, message in ((["-o", str(tmp_path / "x.docx")], "unknown report format 'docx'"),
                          ([str(out_off), "-o", str(tmp_path / "x.csv")], "unknown comparison report format 'csv'"),
                          ([str(out_off), str(out_off), "-o", str(tmp_path / "x.pdf")], "not 3")):
        res = _rollrace("report", str(out_on), *args)
        assert res.returncode == 2 and res.stderr.startswith("error:") and message in res.stderr, res.stderr


def test_params_file_is_applied_and_recorded(tmp_path):
    pf = tmp_path / "p.toml"
    pf.write_text("[plant]\nlatency_s = 0.02\n")
    out = tmp_path / "run.json"
    res = _rollrace("run", "--laps", "1", "--params", str(pf), "--v-max", "2.5", "-o", str(out), "--json")
    assert res.returncode == 0, res.stderr
    meta = json.loads(out.read_text())["meta"]
    assert meta["params"]["plant"]["latency_s"] == 0.02
    assert meta["params"]["mpc"]["bounds"]["v_max"] == 2.5
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\nlatency = 1\n")
    res = _rollrace("run", "--laps", "1", "--params", str(bad))
    assert res.returncode == 2 and "unknown parameter 'plant.latency'" in res.stderr


def test_help_shows_no_type_beside_a_flag():
    """A flag takes no value: its help line has no type ("--json <bool>" read as if it took one),
    while an option that takes a value keeps its type."""
    from typer.testing import CliRunner

    from rollrace.cli import app

    for cmd in (["compare", "--help"], ["run", "--help"], ["identify", "--help"], ["--help"]):
        out = CliRunner().invoke(app, cmd, terminal_width=160)
        assert out.exit_code == 0, out.output
        assert "<bool>" not in out.output, (cmd, out.output)
    run_help = CliRunner().invoke(app, ["run", "--help"], terminal_width=160).output
    assert "<int>" in run_help and "--help" in run_help
