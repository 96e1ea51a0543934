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


@pytest.mark.skipif(not PAPER.exists(), reason=f"missing {PAPER}: the paper is the reference copy in ../shared (not shipped with the repository); a fresh clone without ../shared skips this")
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
    assert (p.rates.mocap_hz, p.rates.mpc_hz, p.rates.policy_hz) == (100, 10, 50)
    assert p.plant.dt == 1 / 500  # the firmware PD rate is the plant's step (no separate rate)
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


# --- each dataclass's own rules (__post_init__), named by their dotted path -----------------

@pytest.mark.parametrize("bad, message", [
    ({"mpc": {"bounds": {"v_max": 0.2}}}, "mpc.bounds.v_max (0.2) must exceed mpc.bounds.v_min (0.3)"),
    ({"mpc": {"bounds": {"v_min": 3.0}}}, "mpc.bounds.v_max (3.0) must exceed mpc.bounds.v_min (3.0)"),
    ({"mpc": {"bounds": {"v_min": 0}}}, "mpc.bounds.v_min (0.0) must be positive"),
    ({"mpc": {"bounds": {"a_x_min": 1}}}, "mpc.bounds.a_x_min (1.0) must be negative"),
    ({"mpc": {"bounds": {"a_x_max": 0}}}, "mpc.bounds.a_x_max (0.0) positive"),
    ({"mpc": {"bounds": {"m_theta_max": -1}}}, "mpc.bounds.m_theta_max (-1.0) must be zero or positive"),
    ({"mpc": {"dt": 0}}, "mpc.dt (0.0) must be positive"),
    ({"mpc": {"n": 0}}, "mpc.n (0) must be at least 1"),
    ({"mpc": {"scheme": {"substeps": 0}}}, "mpc.scheme.substeps (0) must be at least 1"),
    ({"mpc": {"scheme": {"name": "euler"}}}, "parameter 'mpc.scheme.name' must be one of exp-rk4, rk4, got 'euler'"),
    ({"mpc": {"solver": {"hpipm_mode": "fast"}}}, "parameter 'mpc.solver.hpipm_mode' must be one of speed"),
    ({"mpc": {"weights": {"tb": -1}}}, "mpc.weights.tb (-1.0) must be zero or positive"),
    ({"vehicle": {"m": -1}}, "vehicle.m (-1.0) must be positive"),
    ({"vehicle": {"h": 0}}, "vehicle.h (0.0) must be positive"),
    ({"vehicle": {"i_x": 0}}, "vehicle.i_x (0.0) must be positive"),
    ({"vehicle": {"g": 0}}, "vehicle.g (0.0) must be positive"),
    ({"rates": {"mpc_hz": 0}}, "rates.mpc_hz (0.0) must be positive"),
    ({"rates": {"pd_hz": 500}}, "unknown parameter 'rates.pd_hz'"),  # the PD rate is plant.dt
    ({"plant": {"dt": 0}}, "plant.dt (0.0) must be positive"),
    ({"plant": {"latency_s": -0.01}}, "plant.latency_s (-0.01) must be zero or positive"),
    ({"plant": {"noise_std": -1}}, "plant.noise_std (-1.0) must be zero or positive"),
    ({"plant": {"suspension": {"wn": 0}}}, "plant.suspension.wn (0.0) must be positive"),
    ({"plant": {"roll_model": "stiff"}}, "parameter 'plant.roll_model' must be one of suspension, paper, got 'stiff'"),
    ({"plant": {"solve_time_model": "wall"}},
     "parameter 'plant.solve_time_model' must be one of none, measured, fixed, got 'wall'"),
    ({"plant": {"solve_time_model": "fixed", "solve_time_s": -0.1}}, "plant.solve_time_s (-0.1) must be zero or positive"),
    # a solve time only the "fixed" model reads is refused rather than silently ignored
    ({"plant": {"solve_time_s": 0.2}}, "plant.solve_time_s (0.2) applies to solve_time_model 'fixed', not 'none'"),
    ({"mujoco": {"timestep_s": 0}}, "mujoco.timestep_s (0.0) must be positive"),
    ({"mujoco": {"contact_every": 0}}, "mujoco.contact_every (0) must be at least 1"),
    ({"dds": {"state_timeout_s": 0}}, "dds.state_timeout_s (0.0) must be positive"),
    ({"dds": {"domain": -1}}, "dds.domain (-1) must be zero or positive"),
    ({"raceline": {"ds": 0}}, "raceline.ds (0.0) must be positive"),
    ({"laps": {"ltr_bin_min_samples": 0}}, "laps.ltr_bin_min_samples (0) must be at least 1"),
    ({"model_based": {"kp_leg": -1}}, "model_based.kp_leg (-1.0) must be zero or positive"),
    ({"rl": {"randomization": {"static_friction": [1.0, 0.3]}}},
     "rl.randomization.static_friction (1.0, 0.3) must be a range: low <= high"),
])
def test_each_rule_names_the_dotted_parameter(bad, message):
    with pytest.raises(ParamsError) as err:
        with_overrides(Params(), bad)
    assert message in str(err.value)
    assert "{at}" not in str(err.value) and "\n" not in str(err.value)


def test_a_parameter_file_breaking_a_rule_is_named_too(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[mpc.bounds]\nv_max = 0.25\n")
    with pytest.raises(ParamsError, match=re.escape("mpc.bounds.v_max (0.25) must exceed mpc.bounds.v_min (0.3)")):
        load_params(f)


def test_direct_construction_checks_the_same_rules_without_a_path():
    from controller.params import Bounds, MPCParams

    with pytest.raises(ParamsError, match=re.escape("v_max (0.1) must exceed v_min (0.3)")):
        Bounds(v_max=0.1)
    with pytest.raises(ParamsError, match=re.escape("dt (-0.1) must be positive")):
        MPCParams(dt=-0.1)


def test_the_paper_values_pass_every_rule_and_with_v_max_is_the_override():
    from controller.params import with_v_max

    p = Params()  # would raise if a default broke its own rule
    assert with_v_max(p, 2.5) == with_overrides(p, {"mpc": {"bounds": {"v_max": 2.5}}})
    assert with_v_max(p, 2).mpc.bounds.v_max == 2.0 and isinstance(with_v_max(p, 2).mpc.bounds.v_max, float)
    for bad, message in ((True, "must be a number"), ("fast", "must be a number"), (float("inf"), "must be finite"),
                         (0.3, "must exceed mpc.bounds.v_min (0.3)")):
        with pytest.raises(ParamsError, match=re.escape(message)):
            with_v_max(p, bad)


def test_lockstep_solve_time_is_machine_free_by_default_and_a_deliberate_time_when_asked():
    plant = Params().plant
    assert (plant.solve_time_model, plant.solve_time_s) == ("none", 0.0)
    fixed = with_overrides(Params(), {"plant": {"solve_time_model": "fixed", "solve_time_s": 0.25}}).plant
    assert (fixed.solve_time_model, fixed.solve_time_s) == ("fixed", 0.25)
    assert with_overrides(Params(), {"plant": {"solve_time_model": "measured"}}).plant.solve_time_s == 0.0


# --- run inputs (controller.run_inputs) and plant options (controller.registry) --------------

@pytest.mark.parametrize("value, expected", [
    (True, True), (False, False), ("on", True), ("OFF", False), (" true ", True), ("false", False),
    ("yes", True), ("no", False), ("1", True), ("0", False),
])
def test_on_off_words(value, expected):
    from controller.run_inputs import parse_on_off

    assert parse_on_off(value) is expected


@pytest.mark.parametrize("value", ["sideways", "", 1, 0, None, 2.0])
def test_on_off_refuses_anything_else(value):
    from controller.run_inputs import parse_on_off

    with pytest.raises(ParamsError, match=re.escape(f"roll must be on or off (or true/false), got {value!r}")):
        parse_on_off(value, "roll")


def test_run_limits_are_the_ranges_every_entry_checks():
    from controller.run_inputs import RUN_LIMITS, check_int, check_run_params, limits, ui_v_max_range

    assert (RUN_LIMITS["laps"]["min"], RUN_LIMITS["laps"]["max"]) == (1, 100)
    assert (RUN_LIMITS["seed"]["min"], RUN_LIMITS["seed"]["max"]) == (0, 2**63 - 1)
    assert RUN_LIMITS["v_max"]["min_exclusive"] == Params().mpc.bounds.v_min
    assert RUN_LIMITS["v_max"]["default"] == Params().mpc.bounds.v_max
    assert check_int(100, "laps") == 100 and check_int(3.0, "laps") == 3
    for bad, message in ((0, "laps must be between 1 and 100, got 0"), (101, "got 101"),
                         ("3", "laps must be an integer, got '3'"), (True, "must be an integer"), (2.5, "integer")):
        with pytest.raises(ParamsError, match=re.escape(message)):
            check_int(bad, "laps")
    with pytest.raises(ParamsError, match=re.escape("seed must be between 0 and 9223372036854775807, got -1")):
        check_int(-1, "seed")
    lo, hi, step = ui_v_max_range()
    assert (lo, hi, step) == (0.4, 6.0, 0.1)  # the first step above v_min: v_min itself is refused
    check_run_params(with_overrides(Params(), {"mpc": {"bounds": {"v_max": hi}}}))
    with pytest.raises(ParamsError, match=re.escape("mpc.bounds.v_max (6.01) must be at most 6.0 m/s for a run")):
        check_run_params(with_overrides(Params(), {"mpc": {"bounds": {"v_max": 6.01}}}))
    served = json.loads(json.dumps(limits()))
    assert served["v_max"]["ui_min"] == lo and served["laps"] == RUN_LIMITS["laps"]


@pytest.mark.parametrize("plant, options, message", [
    ("tank", {}, "unknown plant 'tank'"),
    ("bicycle", {"robot_model": "x.xml"}, "robot_model applies to the mujoco and go2w plants, not to 'bicycle'"),
    ("fourwheel", {"robot_model": "x.xml"}, "robot_model applies to the mujoco and go2w plants"),
    ("mujoco", {"robot_model": "/no/such.xml"}, "robot model not found: /no/such.xml"),
    ("mujoco", {"roll_model": "paper"}, "roll_model applies to the bicycle plant, not to 'mujoco'"),
    ("bicycle", {"roll_model": "stiff"}, "unknown roll model 'stiff'"),
])
def test_plant_options_have_one_rule(plant, options, message):
    from controller.registry import check_plant_options, make_plant

    with pytest.raises(ParamsError, match=re.escape(message)):
        check_plant_options(plant, **options)
    with pytest.raises(ValueError, match=re.escape(message)):  # make_plant applies the same rule
        make_plant(plant, Params(), **options)


def test_plant_options_that_fit(tmp_path):
    from controller.registry import check_plant_options

    model = tmp_path / "go2w.xml"
    model.write_text("<mujoco/>")
    check_plant_options("bicycle", roll_model="paper")
    check_plant_options("mujoco", robot_model=str(model))
    check_plant_options("go2w", robot_model=str(model))


def test_safety_parameters_of_a_run_stay_in_their_documented_ranges():
    """The link's and the PD's settings (controller.run_inputs.SAFETY_RANGES; the rest in
    tests/test_link_safety.py): one rule for every entry, the dotted name and the range in the words."""
    from controller.run_inputs import SAFETY_RANGES, check_run_params

    assert SAFETY_RANGES["dds.state_timeout_s"][:2] == (0.05, 1.0)
    with pytest.raises(ParamsError, match=re.escape("dds.state_timeout_s (30.0) must be between 0.05 and 1.0 s for a run")):
        check_run_params(with_overrides(Params(), {"dds": {"state_timeout_s": 30}}))
    with pytest.raises(ParamsError, match=re.escape("model_based.kp_leg (500.0) must be between 10.0 and 200.0 N m/rad")):
        check_run_params(with_overrides(Params(), {"model_based": {"kp_leg": 500}}))
    assert Params().go2w.wheel_speed_max_rad_s == Params().fourwheel.wheel_speed_max == 30.1  # one source


@pytest.mark.parametrize("vehicle", [{"m": 1e-9}, {"m": 0.05}, {"i_x": 1e-7}, {"i_z": 0.0}])
def test_a_vehicle_of_almost_no_mass_or_inertia_is_refused(vehicle):
    # Positive is not enough: a 1e-9 kg robot's accelerations overflow the integrator later.
    with pytest.raises(ParamsError, match=r"vehicle\.m .* at least 0\.1 kg|must be positive"):
        with_overrides(Params(), {"vehicle": vehicle})


def test_one_coercer_reads_params_env_and_train_configs_with_the_same_words():
    from controller.rl.env_config import env_config_from_dict
    from controller.rl.train_config import train_config_from_dict

    readers = ((lambda v: with_overrides(Params(), {"mpc": {"dt": v}}), "parameter 'mpc.dt'"),
               (lambda v: env_config_from_dict({"physics_dt": v}), "env config 'env.physics_dt'"),
               (lambda v: train_config_from_dict({"bc": {"lr": v}}), "train config 'bc.lr'"))
    for read, entry in readers:
        for bad, words in (("fast", "must be a number, got 'fast'"), (True, "must be a number, got True"),
                           (float("nan"), "must be finite, got nan"), ([0.1], "must be a number, got [0.1]")):
            with pytest.raises(ParamsError, match=re.escape(f"{entry} {words}")):
                read(bad)
    assert with_overrides(Params(), {"mpc": {"dt": 1}}).mpc.dt == 1.0  # an int where a float goes
    assert env_config_from_dict({"physics_dt": 1}).physics_dt == 1.0


def test_the_coercer_follows_the_fields_type_not_its_default():
    from controller.params.coerce import coerce

    assert coerce(tuple[float, float] | None, [1, 2.5], "r") == (1.0, 2.5)  # X | None takes an X
    assert coerce(tuple[int, ...], [64, 32], "w") == (64, 32)  # any length, not the default's
    for hint, value, words in ((tuple[float, float], [1.0], "parameter 'r' must be a list of 2 numbers, got [1.0]"),
                               (tuple[float, float], [1.0, "x"], "parameter 'r[1]' must be a number, got 'x'"),
                               (tuple[int, ...], [], "parameter 'r' must be a non-empty list, got []"),
                               (int, 2.5, "parameter 'r' must be an integer, got 2.5"),
                               (bool, 1, "parameter 'r' must be true or false, got 1"),
                               (str, 3, "parameter 'r' must be a string, got 3"),
                               (dict, {}, "parameter 'r' cannot be set")):
        with pytest.raises(ParamsError, match=re.escape(words)):
            coerce(hint, value, "r")
    # The paper's network: its widths may be another count of layers, as the train config's are.
    assert with_overrides(Params(), {"rl": {"network": {"hidden": [256, 128]}}}).rl.network.hidden == (256, 128)
