"""The shipped RL low level (controller/policy/shipped/go2w_rl): it loads as any policy does and
drives the MuJoCo Go2-W around the L-track with the MPC, roll ON and OFF."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.params import Params, with_overrides
from controller.policy.files import DEFAULT_POLICY, POLICY_DIR, available_policies, check_policy_file, resolve_policy
from controller.policy.spec import default_spec


def test_the_shipped_policy_is_there_with_its_record():
    assert DEFAULT_POLICY in available_policies()
    folder = POLICY_DIR / DEFAULT_POLICY
    spec = check_policy_file(resolve_policy(DEFAULT_POLICY))
    assert spec == default_spec(Params())  # trained on our own observation layout and gains
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["wall_s"] > 0 and meta["samples"] > 0
    for name in ("curve.png", "eval.md", "dagger.toml", "policy.toml"):
        assert (folder / name).stat().st_size > 0, name


def test_the_ppo_fine_tuned_policy_is_there_with_its_config_and_laps(l_track, l_raceline):
    """go2w_rl_ppo: made by `rollrace policy train finetune`, its train.toml is that config, and
    it drives a lap with the MPC."""
    from controller.loop import run_laps
    from controller.registry import make_plant
    from controller.rl.train_config import load_train_config, resolve_train_config

    folder = POLICY_DIR / "go2w_rl_ppo"
    assert "go2w_rl_ppo" in available_policies()
    assert check_policy_file(resolve_policy("go2w_rl_ppo")) == default_spec(Params())
    assert load_train_config(folder / "train.toml") == resolve_train_config("finetune")
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["env_steps"] > 1_000_000 and meta["ppo"]["iterations"] > 0
    for name in ("curve.png", "eval.md", "metrics.csv"):
        assert (folder / name).stat().st_size > 0, name
    params = with_overrides(Params(), {"lowlevel": {"kind": "policy", "policy": "go2w_rl_ppo"}})
    result = run_laps(l_track, l_raceline, make_plant("mujoco", params), params, roll=True, laps=1)
    assert result.status == "completed" and len(result.laps) == 1, (result.status, result.events[:3])


UNITREE = Path(__file__).resolve().parents[2] / "shared" / "models" / "unitree_go2w" / "scene_flat.xml"
NO_UNITREE = (f"missing {UNITREE}: the Unitree Go2-W reference model is the reference copy in ../shared "
              "(next to the repository, not shipped with it); a fresh clone without ../shared skips this")


@pytest.mark.parametrize("start", ["flying", "standing"])
@pytest.mark.parametrize("roll", [True, False])
def test_two_laps_on_mujoco_with_the_shipped_policy(l_track, l_raceline, roll, start):
    from controller.loop import run_laps
    from controller.lowlevel.policy import PolicyLowLevel
    from controller.registry import make_plant

    params = with_overrides(Params(), {"lowlevel": {"kind": "policy"}})
    plant = make_plant("mujoco", params)
    assert isinstance(plant.make_lowlevel(params), PolicyLowLevel)
    result = run_laps(l_track, l_raceline, plant, params, roll=roll, laps=2, start=start)
    assert result.status == "completed" and len(result.laps) == 2, (result.status, result.events[:3])
    assert not any(e["kind"] == "rollover" for e in result.events)
    if start == "standing":
        assert result.samples["v"][0] == 0.0


@pytest.mark.skipif(not UNITREE.is_file(), reason=NO_UNITREE)
def test_the_shipped_policy_laps_unitrees_model_from_a_standing_start(l_track, l_raceline):
    from controller.loop import run_laps
    from controller.registry import make_plant

    params = with_overrides(Params(), {"lowlevel": {"kind": "policy"}})
    plant = make_plant("mujoco", params, robot_model=str(UNITREE))
    result = run_laps(l_track, l_raceline, plant, params, roll=True, laps=1, start="standing")
    assert result.status == "completed" and len(result.laps) == 1, (result.status, result.events[:3])

