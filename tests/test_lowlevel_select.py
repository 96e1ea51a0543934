"""Choosing the low level of a run (params.lowlevel): one rule and one message at every entry,
the CLI, the API, the live view's panel, and the run records the choice."""

import re
import time

import pytest
from support import api_client
from typer.testing import CliRunner

from controller.params import LowLevelParams, Params, ParamsError, with_overrides
from controller.registry import check_lowlevel, lowlevel_choices
from controller.run_inputs import lowlevel_override, with_lowlevel
from rollrace.cli import app

TOKEN = "test-operator-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
NOT_ON_BICYCLE = "lowlevel.kind 'policy' applies to the mujoco and go2w plants (joint level), not to 'bicycle'"


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    """A small random actor exported as ONNX with our spec beside it (it will not drive a lap)."""
    from controller.policy.export import export_onnx, mlp_actor
    from controller.policy.spec import default_spec

    return export_onnx(mlp_actor(hidden=(32,), seed=1), default_spec(), tmp_path_factory.mktemp("policy") / "p.onnx")


# --- the parameters --------------------------------------------------------------------------

def test_params_default_to_the_model_based_low_level_and_refuse_a_bad_kind():
    assert Params().lowlevel == LowLevelParams(kind="model", policy="")
    with pytest.raises(ParamsError, match=r"^parameter 'lowlevel.kind' must be one of model, policy, got 'rl'$"):
        with_overrides(Params(), {"lowlevel": {"kind": "rl"}})
    with pytest.raises(ParamsError, match="'kind' must be one of model, policy, got ''"):
        LowLevelParams(kind="")  # built directly it does not know its place (lowlevel.)
    # a policy the model-based low level would never run is refused, not ignored
    with pytest.raises(ParamsError, match=r"^lowlevel.policy \('x.onnx'\) applies to kind 'policy', not 'model'$"):
        with_overrides(Params(), {"lowlevel": {"policy": "x.onnx"}})
    p = with_overrides(Params(), {"lowlevel": {"kind": "policy", "policy": "x.onnx"}})
    assert (p.lowlevel.kind, p.lowlevel.policy) == ("policy", "x.onnx")


def test_a_policy_alone_means_the_policy_low_level_and_model_clears_it():
    assert lowlevel_override(None, None) is None
    assert lowlevel_override(None, "go2w_rl") == {"kind": "policy", "policy": "go2w_rl"}
    assert lowlevel_override("policy", None) == {"kind": "policy"}
    assert lowlevel_override("model", None) == {"kind": "model", "policy": ""}
    # the request's choice wins over a lowlevel table in its params, the rest of them stays
    merged = with_lowlevel({"mpc": {"n": 20}, "lowlevel": {"kind": "policy", "policy": "a.onnx"}}, "model", None)
    assert merged == {"mpc": {"n": 20}, "lowlevel": {"kind": "model", "policy": ""}}
    assert with_lowlevel({"lowlevel": {"policy": "a.onnx"}}, "policy", None) == {
        "lowlevel": {"policy": "a.onnx", "kind": "policy"}}
    assert with_lowlevel(None, None, None) is None


def test_only_joint_level_plants_take_a_policy(policy_file):
    p = with_overrides(Params(), {"lowlevel": {"kind": "policy", "policy": str(policy_file)}})
    for plant in ("bicycle", "fourwheel"):
        with pytest.raises(ParamsError, match="applies to the mujoco and go2w plants"):
            check_lowlevel(plant, p)
    assert check_lowlevel("mujoco", p) == str(policy_file)
    assert check_lowlevel("bicycle", Params()) is None  # the model-based low level: nothing to check


def test_a_policy_file_that_does_not_load_is_one_line(tmp_path, policy_file):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a network")
    bad.with_suffix(".toml").write_text(policy_file.with_suffix(".toml").read_text())
    for policy, needle in ((str(bad), "not a loadable ONNX model"), ("no_such_policy", "neither a shipped policy"),
                           (str(tmp_path / "p.txt"), "neither a shipped policy")):
        with pytest.raises(ParamsError, match=needle) as err:
            check_lowlevel("mujoco", with_overrides(Params(), {"lowlevel": {"kind": "policy", "policy": policy}}))
        assert "\n" not in str(err.value)


# --- the CLI ---------------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["run", "--plant", "bicycle", "--lowlevel", "policy"], NOT_ON_BICYCLE),
    (["run", "--plant", "bicycle", "--policy", "go2w_rl"], NOT_ON_BICYCLE),  # --policy alone implies policy
    (["run", "--plant", "mujoco", "--lowlevel", "rl"], "parameter 'lowlevel.kind' must be one of model, policy"),
    (["run", "--plant", "mujoco", "--lowlevel", "model", "--policy", "x.onnx"], "applies to kind 'policy'"),
    (["run", "--plant", "mujoco", "--policy", "no_such_policy"], "neither a shipped policy"),
    (["experiment", "paper-table", "--plant", "fourwheel", "--policy", "go2w_rl"],
     NOT_ON_BICYCLE.replace("'bicycle'", "'fourwheel'")),
    (["experiment", "sweep", "--plant", "bicycle", "--lowlevel", "policy"], NOT_ON_BICYCLE),
])
def test_the_cli_refuses_a_low_level_with_one_line(args, message):
    res = CliRunner().invoke(app, [*args, "--laps", "1"])
    assert res.exit_code == 2, res.output
    errors = [ln for ln in res.output.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and message in errors[0], res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


# --- the API ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=1)


def _l_track(client) -> int:
    return next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")


def test_the_limits_route_serves_the_low_level_choices(client):
    from controller.policy.files import DEFAULT_POLICY, available_policies

    body = client.get("/api/limits").json()
    assert body["lowlevel"] == {"choices": ["model", "policy"], "default": "model", "plants": ["mujoco", "go2w"],
                                "default_policy": DEFAULT_POLICY}
    assert body["policies"] == available_policies()
    assert lowlevel_choices()["lowlevel"]["choices"] == body["lowlevel"]["choices"]  # the live view's panel


@pytest.mark.parametrize("fields, message", [
    ({"plant": "bicycle", "lowlevel": "policy"}, NOT_ON_BICYCLE),
    ({"plant": "bicycle", "policy": "go2w_rl"}, NOT_ON_BICYCLE),
    ({"plant": "mujoco", "lowlevel": "rl"}, "parameter 'lowlevel.kind' must be one of model, policy, got 'rl'"),
    ({"plant": "mujoco", "lowlevel": "model", "policy": "x.onnx"},
     "lowlevel.policy ('x.onnx') applies to kind 'policy', not 'model'"),
    ({"plant": "mujoco", "params": {"lowlevel": {"kind": "policy", "policy": "no_such_policy"}}},
     "lowlevel.policy 'no_such_policy': neither a shipped policy"),
])
def test_the_api_refuses_a_low_level_with_a_422(client, fields, message):
    n = len(client.get("/api/runs").json())
    r = client.post("/api/runs", json={"track_id": _l_track(client), "laps": 1, **fields}, headers=AUTH)
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith(message)
    assert len(client.get("/api/runs").json()) == n  # nothing stored


@pytest.mark.slow
def test_a_policy_run_on_mujoco_records_its_low_level(client, policy_file):
    r = client.post("/api/runs", json={"track_id": _l_track(client), "plant": "mujoco", "laps": 1,
                                       "lowlevel": "policy", "policy": str(policy_file)}, headers=AUTH)
    assert r.status_code == 202, r.text
    rid = r.json()["id"]
    t0 = time.monotonic()
    while (run := client.get(f"/api/runs/{rid}").json())["status"] in ("queued", "running"):
        assert time.monotonic() - t0 < 120, run
        time.sleep(0.2)
    # A random actor does not finish a lap: the run ends aborted (it tips over or times out;
    # "failed" would be a crash, "completed" the model-based low level driving instead), with
    # the choice in its parameters.
    assert run["status"] == "aborted" and run["laps_completed"] == 0, run
    assert run["params"]["lowlevel"] == {"kind": "policy", "policy": str(policy_file)}
    # the same request on the model-based low level records that
    r = client.post("/api/runs", json={"track_id": _l_track(client), "plant": "bicycle", "laps": 1,
                                       "lowlevel": "model"}, headers=AUTH)
    assert r.status_code == 202, r.text
    assert client.get(f"/api/runs/{r.json()['id']}").json()["params"]["lowlevel"] == {"kind": "model", "policy": ""}
    client.post(f"/api/runs/{r.json()['id']}/stop", headers=AUTH)


# --- the live view's panel -------------------------------------------------------------------

def test_the_live_views_panel_refuses_a_policy_on_the_bicycle(store, tmp_path):
    """The run manager's refusal (the one check), in the panel's words; nothing is queued."""
    import json
    from pathlib import Path

    from server.services.run_manager import RunManager
    from server.settings import Settings
    from webui.run_control import ControlError, RunControl

    data = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
    tid = store.create_track("L-track", data)["id"]
    manager = RunManager(store, Settings(max_concurrent_runs=1, data_dir=str(tmp_path)))
    started = []
    try:
        rc = RunControl(manager, TOKEN, 3.0, shown_track=lambda: tid, followed_run=lambda: None,
                        on_started=started.append)
        with pytest.raises(ControlError, match=re.escape(NOT_ON_BICYCLE)):
            rc.start_run(TOKEN, "bicycle", True, 1, lowlevel="policy")
    finally:
        manager.shutdown()
    assert started == [] and store.list_runs() == []


def test_delivery_gains_scale_what_each_low_level_reads():
    """mujoco.delivery_gains: the moments a policy reads and the model-based low level's
    targets (speed change, yaw rate, lean) at params.delivery's gains; off: the plant's own."""
    from controller.lowlevel.command import LowLevelCommand
    from controller.lowlevel.delivery import DeliveredLowLevel
    from controller.lowlevel.model_based import ModelBasedLowLevel
    from controller.params import DeliveryGains, with_overrides
    from controller.plants.mujoco_go2w import MujocoGo2WPlant

    wrapped = DeliveredLowLevel(object(), DeliveryGains(a_x=0.5, m_psi=0.8, m_theta=1.2))
    cmd = LowLevelCommand(a_x=2.0, m_psi=10.0, m_theta=-5.0, lean_target=0.2, v_target=3.0, psi_dot_target=1.0)
    got = wrapped.scaled(cmd, v=2.0)
    assert (got.a_x, got.m_psi, got.m_theta) == pytest.approx((1.0, 8.0, -6.0))
    assert (got.v_target, got.psi_dot_target, got.lean_target) == pytest.approx((2.5, 0.8, 0.24))
    on = with_overrides(Params(), {"mujoco": {"delivery_gains": True}})
    plant = MujocoGo2WPlant(on)
    ll = plant.make_lowlevel(on)
    assert isinstance(ll, DeliveredLowLevel) and isinstance(ll.inner, ModelBasedLowLevel)
    assert ll.kp is ll.inner.kp  # the rest is the wrapped low level's
    assert isinstance(plant.make_lowlevel(Params()), ModelBasedLowLevel)
