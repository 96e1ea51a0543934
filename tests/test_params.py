"""Parameters: the paper's table transcribed exactly, overrides validated, runs recordable."""

import json
import math
import re
from pathlib import Path

import pytest

from controller.params import Params, ParamsError, dump_params, load_params, to_dict, with_overrides

PAPER = Path(__file__).resolve().parents[2] / "shared" / "paper" / "racing-wheeled-quadruped.tex"

# paper symbol -> path in Params
SYMBOLS = {
    r"$m$": "vehicle.m", r"$h$": "vehicle.h", r"$w$": "vehicle.w", r"$L_f$": "vehicle.l_f",
    r"$L_r$": "vehicle.l_r", r"$I_x$": "vehicle.i_x", r"$I_z$": "vehicle.i_z",
    r"$C_{\alpha f}$": "vehicle.c_af", r"$C_{\alpha r}$": "vehicle.c_ar", r"$g$": "vehicle.g",
    r"$N$": "mpc.n", r"$\Delta t$": "mpc.dt",
    r"$v_{\min}$": "mpc.bounds.v_min", r"$v_{\max}$": "mpc.bounds.v_max",
    r"$a_{x,\min}$": "mpc.bounds.a_x_min", r"$a_{x,\max}$": "mpc.bounds.a_x_max",
    r"$M_{\theta,\max}$": "mpc.bounds.m_theta_max",
    r"$\beta_{\max}$": "mpc.soft.beta_max", r"$\dot\psi_{\max}$": "mpc.soft.psi_dot_max",
    r"$\theta_{\max}$": "mpc.soft.theta_max",
    r"$w_\psi$": "mpc.weights.psi", r"$w_v$": "mpc.weights.v", r"$w_p$": "mpc.weights.p",
    r"$w_\beta$": "mpc.weights.beta", r"$w_{\dot\psi}$": "mpc.weights.psi_dot", r"$w_{tb}$": "mpc.weights.tb",
    r"$w_{\theta^\star}$": "mpc.weights.theta_star", r"$w_\theta$": "mpc.weights.theta",
    r"$r_{a_x}$": "mpc.r.a_x", r"$r_{M_\psi}$": "mpc.r.m_psi", r"$r_{M_\theta}$": "mpc.r.m_theta",
    r"$r_{\Delta a_x}$": "mpc.r_delta.a_x", r"$r_{\Delta M_\psi}$": "mpc.r_delta.m_psi",
    r"$r_{\Delta M_\theta}$": "mpc.r_delta.m_theta",
}


def _get(obj, path):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _paper_value(text: str) -> float:
    text = text.strip().strip("$")
    if text == r"\pi/3":
        return math.pi / 3
    return float(text)


@pytest.mark.skipif(not PAPER.exists(), reason=f"paper not found at {PAPER}")
def test_every_value_of_the_paper_table_is_transcribed():
    rows = {}
    for line in PAPER.read_text().splitlines():
        cells = [c.strip() for c in line.rstrip("\\ ").split("&")]
        if len(cells) == 4 and cells[0] in SYMBOLS:
            rows[cells[0]] = _paper_value(cells[2])
    assert set(rows) == set(SYMBOLS), set(SYMBOLS) - set(rows)
    p = Params()
    for sym, path in SYMBOLS.items():
        assert _get(p, path) == pytest.approx(rows[sym]), (sym, path)


def test_rates_and_delivery_gains():
    p = Params()
    assert (p.rates.mocap_hz, p.rates.mpc_hz, p.rates.policy_hz, p.rates.pd_hz) == (100, 10, 50, 500)
    assert (p.delivery.a_x, p.delivery.m_psi, p.delivery.m_theta) == (0.95, 0.76, 1.05)


def test_params_are_frozen():
    with pytest.raises(Exception):
        Params().vehicle.m = 3.0  # type: ignore[misc]


def test_toml_and_json_overrides(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text("[mpc]\nn = 20\n[mpc.bounds]\nv_max = 2.5\n[vehicle]\nm = 16\n")
    p = load_params(toml)
    assert (p.mpc.n, p.mpc.bounds.v_max, p.vehicle.m) == (20, 2.5, 16.0)
    assert p.mpc.dt == 0.1  # untouched entries keep the paper's value
    js = tmp_path / "p.json"
    js.write_text(json.dumps({"delivery": {"m_psi": 1.0}}))
    assert load_params(js, {"mpc": {"dt": 0.05}}).delivery.m_psi == 1.0
    assert load_params(js, {"mpc": {"dt": 0.05}}).mpc.dt == 0.05


@pytest.mark.parametrize("bad, message", [
    ({"vehicle": {"mass": 3}}, "unknown parameter 'vehicle.mass'"),
    ({"vehicle": {"m": "heavy"}}, "must be a number"),
    ({"mpc": {"n": 3.5}}, "must be an integer"),
    ({"mpc": 4}, "expected a table"),
    ({"vehicle": {"m": float("nan")}}, "must be finite"),
    ({"plant": {"targets": "cubic"}}, "parameter 'plant.targets' must be one of interpolated, step"),
    ({"plant": {"lean_source": "guess"}}, "parameter 'plant.lean_source' must be one of predicted, theta_star"),
])
def test_bad_overrides_are_rejected_with_the_parameter_named(bad, message):
    with pytest.raises(ParamsError, match=re.escape(message)):
        with_overrides(Params(), bad)


def test_unreadable_files(tmp_path):
    with pytest.raises(ParamsError, match="cannot read"):
        load_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mpc\n")
    with pytest.raises(ParamsError, match="not valid"):
        load_params(bad)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_dump_and_reload_is_identity(tmp_path, suffix):
    p = with_overrides(Params(), {"mpc": {"weights": {"tb": 1.0}}})
    path = tmp_path / f"p{suffix}"
    dump_params(p, path)
    assert to_dict(load_params(path)) == to_dict(p)
