"""Calibration to the paper's roll OFF row (controller/calibrate.py): the objective, a short
fit on the four-wheel plant, its preset and report, and the CLI's refusals."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from controller.calibrate import CALIBRATED, FAILED, FIT_ON, PAPER, calibrate, objective
from controller.params import Params, load_params


def test_the_objective_is_zero_on_the_papers_row_and_grows_off_it():
    row = {m: PAPER[m][0] for m in FIT_ON} | {"completed_laps": 3}
    assert objective(row, 3) == 0.0
    slower = dict(row, mean_lap_time_s=1.1 * PAPER["mean_lap_time_s"][0])
    assert objective(slower, 3) == pytest.approx(0.01)
    assert objective(dict(row, completed_laps=2), 3) == FAILED


@pytest.mark.slow
def test_a_short_fit_writes_a_preset_that_loads_and_a_report_of_every_row(l_track, tmp_path):
    res = calibrate(l_track, "fourwheel", Params(), tmp_path, evaluations=3, fit_laps=1, report_laps=1)
    assert res["evaluations"] == 3 and len(res["history"]) == 3
    assert res["objective"] == min(h["objective"] for h in res["history"])
    fitted = load_params(tmp_path / "calibrated_fourwheel.toml")
    for knob in CALIBRATED["fourwheel"]:
        section, name = knob.path.split(".")
        value = getattr(getattr(fitted, section), name)
        assert knob.lo <= value <= knob.hi and value == pytest.approx(res["fitted"][section][name])
    assert fitted.laps.out_lap is True  # the preset's metrics leave the start out, as the fit's did
    assert [r["metric"] for r in res["rows"]] == list(PAPER)
    doc = json.loads((tmp_path / "calibration.json").read_text())
    assert doc["rows"] == res["rows"]
    report = (tmp_path / "report.md").read_text()
    assert "| mean_lap_time_s | 11.030 |" in report and "roll OFF only" in report


@pytest.mark.slow
def test_a_roll_on_model_of_its_own_gets_the_fitted_knobs_and_a_preset(l_track, tmp_path):
    """calibrate --params-on: the fit drives roll OFF on --params; roll ON drives its own model with
    the fitted plant knobs; each configuration's preset is one --params file with its start table."""
    from rollrace.cli import app

    off_file, on_file = tmp_path / "off.toml", tmp_path / "on.toml"
    off_file.write_text("[vehicle]\ni_z = 3.1\n")
    on_file.write_text("[vehicle]\ni_z = 3.6\n")
    out = CliRunner().invoke(app, ["calibrate", "--plant", "fourwheel", "-o", str(tmp_path / "cal"), "--evaluations", "2",
                                   "--fit-laps", "1", "--laps", "1", "-q", "--params", str(off_file),
                                   "--params-on", str(on_file)])
    assert out.exit_code == 0, out.output
    off, on = (load_params(tmp_path / "cal" / n) for n in ("calibrated_fourwheel.toml", "calibrated_fourwheel_roll_on.toml"))
    assert off.vehicle.i_z == 3.1 and on.vehicle.i_z == 3.6
    assert off.plant == on.plant and off.delivery == on.delivery and on.laps.out_lap is True
    fitted = json.loads((tmp_path / "cal" / "calibration.json").read_text())["fitted"]
    assert on.plant.latency_s == pytest.approx(fitted["plant"]["latency_s"])


@pytest.mark.parametrize("args, words", [
    (["--target", "paper-on"], "--target must be paper-off"),
    (["--plant", "bicycle"], "--plant must be one of fourwheel, mujoco"),
    (["--evaluations", "0"], "--evaluations and --fit-laps must be at least 1"),
])
def test_calibrate_cli_refuses_with_one_line(args, words, tmp_path):
    from rollrace.cli import app

    out = CliRunner().invoke(app, ["calibrate", "-o", str(tmp_path), *args])
    assert out.exit_code == 2 and words in out.output and "Traceback" not in out.output


def test_the_shipped_fourwheel_preset_drives_roll_off_near_the_papers_lap(l_track, l_raceline):
    """controller/params/presets/calibrated_fourwheel.toml (rollrace calibrate, 40 runs): roll
    OFF within 5 % of the paper's mean lap of 11.03 s, where the default plant laps in 9.26 s."""
    from pathlib import Path

    from controller.loop import run_laps
    from controller.registry import make_plant

    preset = Path(__file__).resolve().parents[1] / "controller" / "params" / "presets" / "calibrated_fourwheel.toml"
    params = load_params(preset)
    assert params.laps.out_lap and params.plant.latency_s > Params().plant.latency_s
    res = run_laps(l_track, l_raceline, make_plant("fourwheel", params), params, roll=False, laps=2)
    assert res.status == "completed"
    assert res.summary["mean_lap_time_s"] == pytest.approx(PAPER["mean_lap_time_s"][0], rel=0.05)


@pytest.mark.slow
def test_the_shipped_mujoco_presets_drive_roll_off_near_the_papers_lap(l_track, l_raceline):
    """controller/params/presets/calibrated_mujoco{,_roll_on}.toml (calibrate on the identified
    models): the plant knobs shared, each configuration its own identified vehicle model, and
    roll OFF on our Go2-W within 5 % of the paper's 11.03 s (the paper-model MuJoCo laps in 8.39 s)."""
    from pathlib import Path

    from controller.loop import run_laps
    from controller.registry import make_plant

    presets = Path(__file__).resolve().parents[1] / "controller" / "params" / "presets"
    off, on = (load_params(presets / n) for n in ("calibrated_mujoco.toml", "calibrated_mujoco_roll_on.toml"))
    assert off.plant == on.plant and off.mujoco == on.mujoco and off.delivery == on.delivery
    assert off.vehicle == load_params(presets / "identified_mujoco_roll_off.toml").vehicle
    assert on.vehicle == load_params(presets / "identified_mujoco_roll_on.toml").vehicle
    res = run_laps(l_track, l_raceline, make_plant("mujoco", off), off, roll=False, laps=2)
    assert res.status == "completed"
    assert res.summary["mean_lap_time_s"] == pytest.approx(PAPER["mean_lap_time_s"][0], rel=0.05)
