"""Identification of the MPC's vehicle model (controller.sysid, `rollrace identify --maneuver/--model`):
excitation maneuvers, the grey-box fit on plants with known parameters, the MJCF's own numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from controller.params import Params, load_params, with_overrides
from controller.registry import make_plant
from controller.sysid.fit import CHANNELS, FitError, Series, combinations, fit_vehicle, prediction_errors
from controller.sysid.maneuver import Maneuver, run_maneuver, steady_m_psi
from controller.model import lateral_exact

ROOT = Path(__file__).resolve().parents[1]
UNITREE = ROOT.parent / "shared" / "models" / "unitree_go2w" / "go2w.xml"
# A vehicle unlike the paper's table, delivered as commanded, roll by the paper's equation: the
# model class the fit assumes, so the determined combinations must come back.
TRUTH = {"vehicle": {"m": 19.0, "i_z": 1.2, "i_x": 2.0, "h": 0.34, "w": 0.40, "l_f": 0.19, "l_r": 0.21,
                     "c_af": 600.0, "c_ar": 900.0},
         "delivery": {"a_x": 1.0, "m_psi": 1.0, "m_theta": 1.0}, "plant": {"roll_model": "paper"}}
# (C_ar L_r - C_af L_f)/I_z moves psi_dot little (the axles nearly balance): not asserted, see fit.py.
DETERMINED = ("(C_af+C_ar)/m", "(C_af L_f^2+C_ar L_r^2)/I_z", "I_z", "m h / I_x", "I_x", "2h/w")


def _maneuver(params: Params, plant: str = "bicycle", **kw) -> dict:
    kw.setdefault("duration_s", 12.0)
    kw.setdefault("m_theta_frac", 0.3)
    return run_maneuver(make_plant(plant, params), params, Maneuver(**kw))


def test_the_steady_m_psi_holds_the_yaw_rate_in_the_model():
    p = Params().vehicle
    for v, r in ((1.0, 0.8), (2.5, -0.6)):
        m = steady_m_psi(v, r, p)
        beta0 = 0.0
        # from any start the exact lateral solution settles at psi_dot = r under that moment
        _, r_end = lateral_exact(beta0, 0.0, v, m, 30.0, p)
        assert r_end == pytest.approx(r, rel=1e-6)


def test_a_maneuver_excites_yaw_and_roll_within_its_caps_and_repeats_by_seed():
    p = Params()
    a = _maneuver(p, duration_s=10.0)
    b = _maneuver(p, duration_s=10.0)
    c = _maneuver(p, duration_s=10.0, seed=3)
    s = a["samples"]
    assert a["status"] == "completed" and len(s["t"]) == 500
    assert np.array_equal(s["m_psi_cmd"], b["samples"]["m_psi_cmd"])
    assert not np.array_equal(s["m_psi_cmd"], c["samples"]["m_psi_cmd"])
    assert np.std(s["psi_dot"]) > 0.1 and np.std(s["m_theta_cmd"]) > 0.5
    # the yaw reference is capped at v |psi_dot| <= a_y_max (2.0) by the model: the plant stays near it
    assert np.max(np.abs(s["v"] * s["psi_dot"])) < 2.5
    assert np.max(s["v"]) <= p.mpc.bounds.v_max + 0.05
    off = run_maneuver(
        make_plant("bicycle", p), p, Maneuver(duration_s=4.0), roll=False)
    assert np.all(off["samples"]["m_theta_cmd"] == 0.0)
    with pytest.raises(ValueError, match="unknown maneuver"):
        Maneuver(kind="zigzag")


def test_the_fit_recovers_a_known_vehicle_on_the_bicycle_plant():
    truth = with_overrides(Params(), TRUTH)
    run = _maneuver(truth)
    assert run["status"] == "completed"
    fit = fit_vehicle([Series.of(run["samples"], t0=1.0)], Params().vehicle, channels=CHANNELS)
    want, got = combinations(truth.vehicle), combinations(fit.vehicle)
    start = combinations(Params().vehicle)
    for k in DETERMINED:
        assert got[k] == pytest.approx(want[k], rel=0.05), (k, got[k], want[k])
        if abs(start[k] / want[k] - 1) > 0.2:  # the fit moved it there, the prior did not
            assert abs(got[k] / want[k] - 1) < abs(start[k] / want[k] - 1) / 4, k
    assert fit.cost < 0.01 * fit.cost_prior


def test_a_delivery_gain_shows_as_an_effective_inertia():
    """Default bicycle: M_psi delivered at 0.76, M_theta at 1.05. The model sees I_z / 0.76 and
    I_x / 1.05 (a moment at gain g is every inertia divided by g)."""
    p = with_overrides(Params(), {"plant": {"roll_model": "paper"}})
    run = _maneuver(p)
    fit = fit_vehicle([Series.of(run["samples"], t0=1.0)], p.vehicle)
    assert fit.vehicle.i_z == pytest.approx(p.vehicle.i_z / p.delivery.m_psi, rel=0.05)
    assert fit.vehicle.i_x == pytest.approx(p.vehicle.i_x / p.delivery.m_theta, rel=0.05)


def test_the_identified_model_predicts_a_held_out_run_better():
    truth = with_overrides(Params(), TRUTH)
    fit = fit_vehicle([Series.of(_maneuver(truth)["samples"], t0=1.0)], Params().vehicle)
    held_out = Series.of(_maneuver(truth, seed=5, kind="chirp")["samples"], t0=1.0)
    prior, ident = prediction_errors(held_out, Params().vehicle), prediction_errors(held_out, fit.vehicle)
    assert set(prior) == {0.1, 1.0}
    for h in (0.1, 1.0):
        for c in ("psi_dot", "theta"):
            assert ident[h][c] < 0.5 * prior[h][c], (h, c, prior[h][c], ident[h][c])


def test_the_fit_refuses_what_it_cannot_fit():
    s = Series.of(_maneuver(Params(), duration_s=3.0)["samples"])
    with pytest.raises(FitError, match="cannot fit"):
        fit_vehicle([s], Params().vehicle, names=("mass",))
    with pytest.raises(FitError, match="channels"):
        fit_vehicle([s], Params().vehicle, channels=("yaw",))
    with pytest.raises(FitError, match="too few"):
        Series.of({c: [0.0] * 10 for c in ("t", "x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta",
                                           "a_x_cmd", "m_psi_cmd", "m_theta_cmd", "a_y", "ltr")})
    with pytest.raises(FitError, match="lack"):
        Series.of({"t": [0.0]})


def test_the_mjcf_numbers_are_the_models_own():
    from controller.params.sim import Go2WModelParams
    from controller.robot.go2w_model import load_model
    from controller.robot.mass_props import model_prior, vehicle_of_model

    g = Go2WModelParams()
    mass = g.trunk_mass_kg + 4 * (g.hip_mass_kg + g.thigh_mass_kg + g.calf_mass_kg + g.wheel_mass_kg)
    ours = vehicle_of_model(load_model())
    assert ours["m"] == pytest.approx(mass, rel=1e-6)
    assert 0.1 < ours["l_f"] < 0.3 and 0.1 < ours["l_r"] < 0.3 and 0.3 < ours["w"] < 0.45
    assert ours["i_x_floor"] == pytest.approx(ours["i_x"] + ours["m"] * ours["h"] ** 2)
    assert ours["i_z"] > ours["i_x"] > 0  # a long body: more yaw than roll inertia
    assert model_prior(ours)["i_x"] == ours["i_x_floor"]
    if UNITREE.exists():  # the reference model: our model's masses and layout are its
        theirs = vehicle_of_model(load_model(str(UNITREE)))
        for k in ("m", "h", "w", "l_f", "l_r", "i_z"):
            assert ours[k] == pytest.approx(theirs[k], rel=0.02), k


def test_identify_maneuver_and_model_from_the_cli(tmp_path):
    from rollrace.cli import app

    run = CliRunner()
    man, paper_roll = tmp_path / "man.json", tmp_path / "paper_roll.toml"
    paper_roll.write_text('[plant]\nroll_model = "paper"\n')
    out = run.invoke(app, ["identify", "--maneuver", "steps", "--plant", "bicycle", "--duration-s", "8",
                           "--params", str(paper_roll), "-o", str(man)])
    assert out.exit_code == 0, out.output
    doc = json.loads(man.read_text())
    assert doc["meta"]["maneuver"]["kind"] == "steps" and len(doc["samples"]["t"]) == 400
    toml = tmp_path / "ident.toml"
    out = run.invoke(app, ["identify", "--model", str(man), "--check", str(man), "-o", str(toml)])
    assert out.exit_code == 0, out.output
    assert "| I_z [kg m^2] |" in out.output and "| man.json | identified | 1 |" in out.output
    ident = load_params(toml).vehicle
    assert ident.i_z == pytest.approx(Params().vehicle.i_z / Params().delivery.m_psi, rel=0.1)
    js = run.invoke(app, ["identify", "--model", str(man), "--fit", "i_z,i_x", "--json"])
    assert js.exit_code == 0, js.output
    got = json.loads(js.output[js.output.index("{"):])
    assert set(got["identified"]) == {"i_z", "i_x"} and got["mjcf"] is None
    # the delivery identification still reads a maneuver's run file
    assert run.invoke(app, ["identify", str(man), "--resamples", "0"]).exit_code == 0
    for args, words in ((["--maneuver", "zigzag", "--plant", "bicycle"], "unknown maneuver"),
                        (["--model"], "at least one run"),
                        (["--model", str(man), "--fit", "mass"], "cannot fit"),
                        (["--maneuver", "steps", str(man)], "no run files"),
                        ([], "give run files")):
        bad = run.invoke(app, ["identify", *args])
        assert bad.exit_code == 2 and words in bad.output and "Traceback" not in bad.output, (args, bad.output)


def test_a_mujoco_maneuver_is_identified_and_predicts_better_than_the_paper_table():
    """Our Go2-W model: the identified effective model predicts a held-out maneuver's yaw rate and
    roll better than the paper's table (numbers: docs/identification.md)."""
    p = Params()
    fit_run = _maneuver(p, plant="mujoco", duration_s=10.0, m_theta_frac=0.6)
    check = _maneuver(p, plant="mujoco", duration_s=10.0, m_theta_frac=0.6, seed=4)
    assert fit_run["status"] == "completed" and "load_fr" in fit_run["samples"]
    fit = fit_vehicle([Series.of(fit_run["samples"], t0=1.0)], p.vehicle)
    held = Series.of(check["samples"], t0=1.0)
    prior, ident = prediction_errors(held, p.vehicle), prediction_errors(held, fit.vehicle)
    for h in (0.1, 1.0):
        assert ident[h]["psi_dot"] < prior[h]["psi_dot"], (h, prior[h], ident[h])
    assert ident[1.0]["theta"] < prior[1.0]["theta"]


@pytest.mark.slow
def test_the_shipped_identified_mujoco_models_load_and_drive_a_lap(l_track, l_raceline):
    """controller/params/presets/identified_mujoco_roll_{on,off}.toml: all nine fields, the MJCF's
    mass and geometry, and the roll ON model drives our Go2-W round the L-track."""
    from controller.loop import run_laps
    from controller.robot.go2w_model import load_model
    from controller.robot.mass_props import vehicle_of_model

    presets = ROOT / "controller" / "params" / "presets"
    mj = vehicle_of_model(load_model())
    for cfg in ("on", "off"):
        v = load_params(presets / f"identified_mujoco_roll_{cfg}.toml").vehicle
        for k in ("m", "w", "l_f", "l_r"):
            assert getattr(v, k) == pytest.approx(mj[k], rel=1e-4), (cfg, k)
        assert v.i_z > 5 * mj["i_z"]  # the delivered yaw response is slower than the bare body's
    p = load_params(presets / "identified_mujoco_roll_on.toml")
    res = run_laps(l_track, l_raceline, make_plant("mujoco", p), p, roll=True, laps=1)
    assert res.status == "completed" and res.summary["completed_laps"] == 1
