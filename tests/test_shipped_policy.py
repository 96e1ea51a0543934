"""The shipped RL low level (controller/policy/shipped/go2w_rl): it loads as any policy does and
drives the MuJoCo Go2-W around the L-track with the MPC, roll ON and OFF."""

from __future__ import annotations

import json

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


@pytest.mark.parametrize("roll", [True, False])
def test_two_laps_on_mujoco_with_the_shipped_policy(l_track, l_raceline, roll):
    from controller.loop import run_laps
    from controller.lowlevel.policy import PolicyLowLevel
    from controller.registry import make_plant

    params = with_overrides(Params(), {"lowlevel": {"kind": "policy"}})
    plant = make_plant("mujoco", params)
    assert isinstance(plant.make_lowlevel(params), PolicyLowLevel)
    result = run_laps(l_track, l_raceline, plant, params, roll=roll, laps=2)
    assert result.status == "completed" and len(result.laps) == 2, (result.status, result.events[:3])
    assert not any(e["kind"] == "rollover" for e in result.events)

