"""Experiments end to end on the bicycle plant (short runs): files written, numbers consistent."""

import json

import numpy as np
import pytest

from controller.experiment import PlantSpec, format_sweep, paper_table, speed_sweep
from controller.params import Params


def test_paper_table_writes_runs_table_and_figures(tmp_path, l_track):
    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path)
    for name in ("run_roll_on.json", "run_roll_off.json", "table.txt", "compare.json", "ltr_vs_ay.png", "ltr_vs_ay.svg"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "ltr_vs_ay.png").read_bytes()[:4] == b"\x89PNG"
    assert "<svg" in (tmp_path / "ltr_vs_ay.svg").read_text()[:500]
    cmp = json.loads((tmp_path / "compare.json").read_text())
    on = json.loads((tmp_path / "run_roll_on.json").read_text())
    off = json.loads((tmp_path / "run_roll_off.json").read_text())
    assert on["meta"]["roll"] is True and off["meta"]["roll"] is False
    # the table's columns are the runs' own summaries: B = roll OFF, A = roll ON
    m = cmp["metrics"]["mean_lap_time_s"]
    assert m["a"] == pytest.approx(on["summary"]["mean_lap_time_s"])
    assert m["b"] == pytest.approx(off["summary"]["mean_lap_time_s"])
    assert "Mean lap time" in res["table"] and "roll OFF" in res["table"]
    # both LTRs named: the bicycle has the paper's formula only
    kinds = cmp["ltr_kinds"]
    assert kinds["contact"] is None  # its `ltr` column is the formula: the same numbers
    assert kinds["formula"]["mean_abs_ltr"]["b"] == pytest.approx(cmp["metrics"]["mean_abs_ltr"]["b"])
    assert "LTR by kind" in res["table"] and "(not measured by this plant)" in res["table"]


@pytest.mark.slow
def test_both_baselines_drive_two_roll_off_runs_against_one_roll_on(tmp_path, l_track):
    from controller.mpc.problem import stage_terms
    from controller.mpc.roll_off import FAIR_LTR_MAX, roll_off_params

    fair = roll_off_params(Params(), "fair")
    assert fair.mpc.weights.theta_star == 0.0 and fair.mpc.ltr_bound.ltr_max == FAIR_LTR_MAX
    assert roll_off_params(Params(), "paper") == Params()
    assert "ltr" in stage_terms(fair.mpc, fair.vehicle) and "ltr" not in stage_terms(Params().mpc, Params().vehicle)
    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path, baseline="both")
    assert set(res["compares"]) == {"paper", "fair"} and res["compare"] is res["compares"]["paper"]
    off_fair = json.loads((tmp_path / "run_roll_off_fair.json").read_text())
    assert off_fair["meta"]["baseline"] == "fair" and off_fair["meta"]["params"]["mpc"]["weights"]["theta_star"] == 0.0
    for name in ("compare.json", "compare_fair.json", "ltr_vs_ay.png", "ltr_vs_ay_fair.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    # one roll ON run against both: the same A column, a different B
    a = {b: c["metrics"]["mean_lap_time_s"]["a"] for b, c in res["compares"].items()}
    bb = {b: c["metrics"]["mean_lap_time_s"]["b"] for b, c in res["compares"].items()}
    assert a["paper"] == a["fair"] and bb["paper"] != bb["fair"]
    assert "fair baseline" in res["table"] and "paper's baseline" in res["table"]
    with pytest.raises(Exception, match="baseline must be one of paper, fair"):
        paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path, baseline="kind")


def test_the_two_ltrs_are_the_formula_and_the_wheel_loads():
    import numpy as np

    from controller.ltr_kinds import ltr_series
    from controller.model import ltr

    n = 50
    a_y, theta = np.linspace(-3, 3, n), np.linspace(0.1, -0.1, n)
    fr, fl = np.full(n, 60.0), np.full(n, 20.0)
    series = ltr_series({"a_y": a_y, "theta": theta, "load_fr": fr, "load_fl": fl, "load_rr": fr, "load_rl": fl},
                        Params())
    np.testing.assert_allclose(series["formula"], ltr(a_y, theta, Params().vehicle))
    np.testing.assert_allclose(series["contact"], 0.5)  # (120 - 40) / 160
    assert "contact" not in ltr_series({"a_y": a_y, "theta": theta, "load_fr": fr * np.nan, "load_fl": fl,
                                        "load_rr": fr, "load_rl": fl}, Params())


def test_the_ltr_bound_is_zero_inside_and_grows_outside():
    import casadi as ca
    import numpy as np

    from controller.model import PSI_DOT, V, ltr
    from controller.mpc.problem import stage_terms
    from controller.mpc.roll_off import roll_off_params

    p = roll_off_params(Params(), "fair")
    term = stage_terms(p.mpc, p.vehicle)["ltr"]
    z, zd = ca.SX.sym("z", 8), ca.SX.sym("zd", 8)
    f = ca.Function("r", [z, zd], [ca.vertcat(*term.func(z, zd))])
    for v, psi_dot in ((1.0, 0.5), (3.0, 1.2), (3.0, -1.2)):
        x = np.zeros(8)
        x[V], x[PSI_DOT] = v, psi_dot
        want = max(0.0, abs(ltr(v * psi_dot, 0.0, p.vehicle)) - p.mpc.ltr_bound.ltr_max)
        assert float(ca.sumsqr(f(x, np.zeros(8)))) == pytest.approx(want**2)


@pytest.mark.slow
def test_speed_sweep_reports_the_highest_clean_vmax(tmp_path, l_track):
    res = speed_sweep(l_track, PlantSpec("bicycle"), Params(), [1.0, 2.0], laps=1, out_dir=tmp_path)
    assert len(res["rows"]) == 4
    clean = {(r["v_max"], r["roll"]) for r in res["rows"] if r["clean"]}
    for key in ("on", "off"):
        expect = max((v for v, k in clean if k == key), default=None)
        assert res["highest_clean_v_max"][key] == expect
    # a higher speed limit gives a faster raceline
    lap = {r["v_max"]: r["raceline_lap_time_s"] for r in res["rows"]}
    assert lap[2.0] < lap[1.0]
    assert json.loads((tmp_path / "sweep.json").read_text())["rows"] == res["rows"]
    assert "Highest clean v_max" in format_sweep(res)


@pytest.mark.slow
def test_params_off_drives_the_roll_off_runs_with_their_own_model(tmp_path, l_track):
    """paper-table --params-off: roll OFF runs get their own (identified) vehicle model, roll ON
    keeps --params', on one raceline."""
    from controller.params import with_overrides

    off_model = with_overrides(Params(), {"vehicle": {"i_z": 4.0, "c_af": 900.0}})
    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path, baseline="both",
                      params_off=off_model)
    for name in ("run_roll_off.json", "run_roll_off_fair.json"):
        meta = json.loads((tmp_path / name).read_text())["meta"]
        assert meta["params"]["vehicle"]["i_z"] == 4.0 and meta["params"]["vehicle"]["c_af"] == 900.0
    on = json.loads((tmp_path / "run_roll_on.json").read_text())["meta"]
    assert on["params"]["vehicle"]["i_z"] == Params().vehicle.i_z
    assert res["status"]["off"] == "completed" and res["status"]["on"] == "completed"


def test_the_ltr_figure_names_its_kind_on_the_axis(tmp_path):
    from controller.plots import ltr_figure

    ay, ltr = np.linspace(0, 3, 50), np.linspace(0, 0.5, 50)
    for kind, words in (("contact", "contact LTR (wheel loads)"), ("formula", "formula LTR"), (None, None)):
        label = ltr_figure([("A", "tab:blue", ay, ltr)], kind=kind).axes[0].get_ylabel()
        assert label.startswith("|LTR| [-]") and (words is None and label == "|LTR| [-]" or words in label)


@pytest.mark.slow
def test_a_pair_with_different_geometry_gets_one_formula(tmp_path, l_track):
    """Each configuration its own identified model (h, w differ): both runs' formula LTR uses the
    paper's table, and says so; with one model it uses the runs' own."""
    from controller.ltr_kinds import ltr_series, two_ltrs
    from controller.params import with_overrides

    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path,
                      params_off=with_overrides(Params(), {"vehicle": {"h": 0.30}}))
    on = json.loads((tmp_path / "run_roll_on.json").read_text())
    off = json.loads((tmp_path / "run_roll_off.json").read_text())
    kinds = two_ltrs(on, off)
    assert kinds["formula_geometry"]["h"] == Params().vehicle.h and "differ" in kinds["formula_geometry"]["source"]
    same = two_ltrs(on, on)
    assert same["formula_geometry"]["source"] == "the runs' parameters"
    off_series = ltr_series({k: np.asarray(v, float) for k, v in off["samples"].items()}, Params())["formula"]
    assert kinds["formula"]["peak_abs_ltr"]["b"] <= np.max(np.abs(off_series)) + 1e-9
    assert "the paper's table (the two runs' h, w differ)" in res["table"]


@pytest.mark.slow
def test_the_fidelity_table_reads_paper_table_outputs(tmp_path, l_track):
    """rollrace experiment table: the three rows of each output from its run files, beside the
    paper's hardware rows; one-line refusals for what is not an output."""
    from typer.testing import CliRunner

    from controller.calibrate import PAPER
    from controller.experiment_table import fidelity_table
    from rollrace.cli import app

    out = tmp_path / "bicycle"
    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=out, baseline="both")
    rows = fidelity_table([("bicycle", out)])
    assert [r["run"] for r in rows] == ["roll OFF (paper baseline)", "roll OFF (fair baseline)", "roll ON",
                                        "roll OFF", "roll ON"]
    cmp = res["compares"]["paper"]
    assert rows[0]["mean_lap_s"] == pytest.approx(cmp["metrics"]["mean_lap_time_s"]["b"])
    assert rows[2]["peak_a_y"] == pytest.approx(cmp["metrics"]["peak_lateral_accel_mps2"]["a"])
    assert rows[1]["cut_formula"] == pytest.approx(res["compares"]["fair"]["ltr_kinds"]["formula"]["ltr_reduction_max_pct"])
    assert rows[0]["ltr_contact"] is None and rows[-2]["mean_lap_s"] == PAPER["mean_lap_time_s"][0]
    cli = CliRunner().invoke(app, ["experiment", "table", f"bicycle={out}"])
    assert cli.exit_code == 0 and "| bicycle | roll ON | 1 |" in cli.output and "paper (hardware)" in cli.output
    for bad, words in (([str(tmp_path / "nope")], "not a folder"), ([str(tmp_path)], "no run_roll_on.json")):
        r = CliRunner().invoke(app, ["experiment", "table", *bad])
        assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output
