"""The RL low level's runner: observation, joint-order handling, export, bad files, and the
policy on the real MuJoCo plant (controller/rl/*, controller/lowlevel/policy.py)."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import tomli_w
import torch

from controller.lowlevel.command import LowLevelCommand
from controller.lowlevel.factory import make_lowlevel
from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.lowlevel.policy import PolicyLowLevel
from controller.model import V
from controller.params import Params, ParamsError, with_overrides
from controller.plants.mujoco_go2w import MujocoGo2WPlant
from controller.policy.action import action_to_joint, targets_from_action
from controller.policy.export import export_onnx, export_torchscript, mlp_actor
from controller.policy.observation import OBS_SLICES, build_observation
from controller.policy.files import (
    DEFAULT_POLICY, available_policies, check_policy_file, load_policy, resolve_policy,
)
from controller.policy.sensing import body_twist, rotate_into_body, twist_from_state
from controller.policy.spec import (
    ActionSpec, ObservationSpec, PDSpec, PolicySpec, default_spec, dump_spec, load_spec, permuted_spec, spec_to_dict,
)
from controller.robot.go2w_model import ACTUATOR_NAMES

SMALL = (32, 16)  # a small actor: these tests check plumbing, not the paper's width
# A URDF-tree order (per leg, wheel last), legs in another order than the SDK's: wheels
# interleave with the legs, so leg and wheel slots both move.
OTHER_ORDER = tuple(f"{leg}_{j}" for leg in ("FL", "FR", "RL", "RR") for j in ("hip", "thigh", "calf", "wheel"))


def distinct_spec() -> PolicySpec:
    """Our spec with a different number per joint (default angles, gains) and non-unit scales."""
    s = default_spec(Params())
    return replace(
        s,
        default_angles=tuple(a + 0.01 * (k + 1) for k, a in enumerate(s.default_angles)),
        pd=PDSpec(kp=tuple(k + 0.5 * i for i, k in enumerate(s.pd.kp)), kd=tuple(k + 0.1 * i for i, k in enumerate(s.pd.kd))),
        observation=ObservationSpec(lin_vel=2.0, ang_vel=0.25, command=(0.5, 0.1, 1 / 15), joint_pos=1.5,
                                    joint_vel=0.05, last_action=0.7, clip=100.0),
        action=ActionSpec(clip=5.0, leg_scale=0.3, wheel_scale=12.0),
    )


def state_arrays():
    q = np.array([0.1 * (i + 1) for i in range(16)])
    qd = np.array([-0.3 * (i + 1) + 0.07 for i in range(16)])
    last = np.array([0.05 * (i + 1) - 0.4 for i in range(16)])
    return np.array([1.2, -0.1, 0.03]), np.array([0.4, -0.2, 0.9]), np.array([1.5, -4.0, 6.0]), q, qd, last


# --------------------------------------------------------------------------- (a) observation


def test_observation_term_by_term_against_a_hand_built_vector():
    spec = distinct_spec()
    lin, ang, cmd, q, qd, last = state_arrays()
    expected = []
    expected += [2.0 * lin[0], 2.0 * lin[1], 2.0 * lin[2]]
    expected += [0.25 * ang[0], 0.25 * ang[1], 0.25 * ang[2]]
    expected += [1.5 * 0.5, -4.0 * 0.1, 6.0 / 15]
    expected += [1.5 * (q[i] - spec.default_angles[i]) for i in range(12)]  # SDK order, wheel q dropped
    expected += [0.05 * qd[i] for i in range(16)]
    expected += [0.7 * last[i] for i in range(16)]
    obs = build_observation(lin, ang, cmd, q, qd, last, spec)
    assert obs.shape == (53,)
    np.testing.assert_allclose(obs, expected, rtol=0, atol=1e-12)
    for name, value in (("lin_vel", expected[0:3]), ("joint_vel", expected[21:37]), ("last_action", expected[37:53])):
        np.testing.assert_allclose(obs[OBS_SLICES[name]], value, atol=1e-12)


def test_observation_follows_the_policy_joint_order_and_batches():
    spec = permuted_spec(distinct_spec(), OTHER_ORDER)
    lin, ang, cmd, q, qd, last = state_arrays()
    obs = build_observation(lin, ang, cmd, q, qd, last, spec)
    sdk = {n: i for i, n in enumerate(ACTUATOR_NAMES)}
    legs = [n for n in OTHER_ORDER if not n.endswith("wheel")]
    want_pos = [1.5 * (q[sdk[n]] - spec.default_angles[k]) for k, n in enumerate(legs)]
    # the FL hip's default in the permuted spec is the SDK spec's FL hip default (SDK slot 3)
    assert spec.default_angles[0] == pytest.approx(distinct_spec().default_angles[3])
    np.testing.assert_allclose(obs[OBS_SLICES["joint_pos"]], want_pos, atol=1e-12)
    np.testing.assert_allclose(obs[OBS_SLICES["joint_vel"]], [0.05 * qd[sdk[n]] for n in OTHER_ORDER], atol=1e-12)
    # batched over a leading axis = stacked single calls; a big value is clipped
    qb = np.stack([q, q + 1.0, q * 0])
    ob = build_observation(lin, ang, cmd, qb, qd, last, spec)
    assert ob.shape == (3, 53)
    np.testing.assert_allclose(ob[1], build_observation(lin, ang, cmd, q + 1.0, qd, last, spec))
    huge = build_observation(lin * 1e6, ang, cmd, q, qd, last, spec)
    assert huge[0] == spec.observation.clip


def test_action_maps_legs_and_wheels_to_sdk_targets():
    spec = permuted_spec(distinct_spec(), OTHER_ORDER)
    a = np.linspace(-7.0, 7.0, 16)  # the ends beyond the clip (5)
    q_des, qd_des, kp, kd = action_to_joint(a, spec)
    ac = np.clip(a, -5.0, 5.0)
    base = distinct_spec()
    for i, name in enumerate(OTHER_ORDER):
        j = ACTUATOR_NAMES.index(name)
        assert kp[j] == base.pd.kp[j] and kd[j] == base.pd.kd[j]
        if name.endswith("wheel"):
            assert qd_des[j] == pytest.approx(12.0 * ac[i])
        else:
            assert q_des[j] == pytest.approx(base.default_angles[j] + 0.3 * ac[i])
            assert qd_des[j] == 0.0
    t = targets_from_action(a, spec)
    np.testing.assert_array_equal(t.q_des, q_des)
    qb, qdb, _, _ = action_to_joint(np.stack([a, -a]), spec)
    assert qb.shape == (2, 12) and qdb.shape == (2, 16)
    np.testing.assert_allclose(qb[1], action_to_joint(-a, spec)[0])


def test_spec_round_trips_through_toml_and_accepts_the_joint_suffix(tmp_path):
    spec = permuted_spec(distinct_spec(), OTHER_ORDER)
    path = dump_spec(spec, tmp_path / "p.toml")
    assert load_spec(path) == spec
    d = spec_to_dict(spec)
    d["joint_order"] = [f"{n}_joint" for n in d["joint_order"]]
    (tmp_path / "q.toml").write_text(tomli_w.dumps(d))
    assert load_spec(tmp_path / "q.toml").joint_order == OTHER_ORDER


# --------------------------------------------------------------------------- (b) joint order


def permuted_actor(actor: torch.nn.Sequential, spec: PolicySpec, other: PolicySpec) -> torch.nn.Sequential:
    """A' with A'(obs in other's order) = A(obs in spec's order), reordered to other's order."""
    pos = {n: i for i, n in enumerate(spec.joint_order)}
    perm_act = np.array([pos[n] for n in other.joint_order])  # a_other = a_ours[perm_act]
    ours_legs = [spec.joint_order[i] for i in spec.leg_slots]
    other_legs = [other.joint_order[i] for i in other.leg_slots]
    perm_leg = np.array([ours_legs.index(n) for n in other_legs])
    perm_obs = np.concatenate([np.arange(9), 9 + perm_leg, 21 + perm_act, 37 + perm_act])
    out = mlp_actor(SMALL, seed=99)
    out.load_state_dict(actor.state_dict())
    with torch.no_grad():
        out[0].weight.copy_(actor[0].weight[:, perm_obs])
        out[-1].weight.copy_(actor[-1].weight[perm_act, :])
        out[-1].bias.copy_(actor[-1].bias[perm_act])
    return out


def test_a_policy_in_another_joint_order_gives_the_same_targets(tmp_path):
    ours = distinct_spec()
    other = permuted_spec(ours, OTHER_ORDER)
    actor = mlp_actor(SMALL, seed=1)
    path_a = export_onnx(actor, ours, tmp_path / "a" / "policy.onnx")
    path_b = export_onnx(permuted_actor(actor, ours, other), other, tmp_path / "b" / "policy.onnx")
    params = Params()
    plant = MujocoGo2WPlant(params)
    plant.reset(np.array([0, 0, 0.3, 0.5, -0.05, 0, 1.0, 0.02]))
    lla = PolicyLowLevel(params, plant.geometry, plant.tau_max, path_a)
    llb = PolicyLowLevel(params, plant.geometry, plant.tau_max, path_b)
    assert llb.spec.joint_order == OTHER_ORDER
    np.testing.assert_array_equal(lla.kp, llb.kp)
    np.testing.assert_array_equal(lla.kd, llb.kd)
    cmd = LowLevelCommand(a_x=0.8, m_psi=-3.0, m_theta=4.0)
    for _ in range(4):  # later steps feed each one's own previous action back
        ta, tb = lla.update(cmd, plant), llb.update(cmd, plant)
        np.testing.assert_allclose(ta.q_des, tb.q_des, atol=1e-5)
        np.testing.assert_allclose(ta.qd_des, tb.qd_des, atol=1e-4)
        assert not np.allclose(lla.last["obs"], llb.last["obs"])  # the two really saw different vectors
        plant.step(ta, 0.02)
    assert np.abs(lla.last_action).max() > 1e-3  # the feedback carried something


# --------------------------------------------------------------------------- (c) export


def test_onnx_and_torchscript_exports_give_the_same_actions(tmp_path):
    spec = default_spec()
    actor = mlp_actor(seed=3)  # the paper's [512, 256, 128] ELU
    onnx_p = export_onnx(actor, spec, tmp_path / "policy.onnx")
    ts_p = export_torchscript(actor, spec, tmp_path / "policy.pt")
    assert (tmp_path / "policy.toml").is_file()
    po, pt = load_policy(onnx_p), load_policy(ts_p)
    assert po.spec == pt.spec == spec
    obs = np.random.default_rng(0).normal(size=(8, 53)).astype(np.float32)
    with torch.no_grad():
        ref = actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(po.act(obs), pt.act(obs), atol=1e-5)
    np.testing.assert_allclose(po.act(obs), ref, atol=1e-5)
    np.testing.assert_allclose(po.act(obs[2]), ref[2], atol=1e-5)
    assert po.act(obs[2]).shape == (16,)
    assert np.abs(ref).max() > 1e-3


def test_mlp_actor_is_seeded_and_leaves_torch_global_rng_alone():
    torch.manual_seed(5)
    before = torch.rand(1)
    torch.manual_seed(5)
    a, b = mlp_actor(SMALL, seed=7), mlp_actor(SMALL, seed=7)
    assert torch.rand(1) == before
    assert torch.equal(a[0].weight, b[0].weight)
    assert not torch.equal(a[0].weight, mlp_actor(SMALL, seed=8)[0].weight)


# --------------------------------------------------------------------------- (d) bad files


def _one_line_error(path, match: str) -> str:
    with pytest.raises(ParamsError) as err:
        check_policy_file(path)
    msg = str(err.value)
    assert "\n" not in msg and match in msg, msg
    return msg


def test_bad_policy_files_are_refused_with_one_line(tmp_path):
    spec = default_spec()
    _one_line_error(tmp_path / "nothing.onnx", "no such policy file")
    (tmp_path / "net.h5").write_bytes(b"x")
    _one_line_error(tmp_path / "net.h5", "unknown policy file type")
    lonely = tmp_path / "lonely.onnx"
    export_onnx(mlp_actor(SMALL), spec, lonely)
    (tmp_path / "lonely.toml").unlink()
    assert "lonely.onnx" in _one_line_error(lonely, "no spec beside it")

    good = export_onnx(mlp_actor(SMALL), spec, tmp_path / "good.onnx")
    assert check_policy_file(good) == spec
    d = spec_to_dict(spec)
    for name, change, match in (
        ("fifteen", lambda d: d.update(joint_order=d["joint_order"][:15]), "15 joints"),
        ("dup", lambda d: d.update(joint_order=d["joint_order"][:15] + ["FR_hip"]), "FR_hip twice"),
        ("typo", lambda d: d["observation"].update(lin_vell=1.0), "lin_vell"),
        ("kp", lambda d: d["pd"].update(kp=d["pd"]["kp"][:12]), "pd.kp has 12 entries"),
    ):
        bad = {k: (dict(v) if isinstance(v, dict) else v) for k, v in d.items()}
        change(bad)
        p = tmp_path / f"{name}.onnx"
        p.write_bytes(good.read_bytes())
        p.with_suffix(".toml").write_text(tomli_w.dumps(bad))
        assert f"{name}.toml" in _one_line_error(p, match)

    with pytest.raises(ParamsError, match="does not take"):  # export refuses it up front
        export_onnx(mlp_actor(SMALL, obs_dim=52), spec, tmp_path / "in52.onnx")
    for name, net in (("in52", mlp_actor(SMALL, obs_dim=52)), ("out12", mlp_actor(SMALL, action_dim=12))):
        # written as a plain torch export, so the runner's own check is what refuses it
        p = tmp_path / f"{name}.onnx"
        with warnings.catch_warnings():  # torch's legacy exporter (as export_onnx) warns it is deprecated
            warnings.simplefilter("ignore")
            torch.onnx.export(net.eval(), (torch.zeros(1, 52 if name == "in52" else 53),), str(p), input_names=["obs"],
                              output_names=["actions"], dynamic_axes={"obs": {0: "b"}, "actions": {0: "b"}}, dynamo=False)
        dump_spec(spec, p.with_suffix(".toml"))
        assert f"{name}.onnx" in _one_line_error(p, "52 entries" if name == "in52" else "12 entries")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(bytes(range(256)) * 8)
    dump_spec(spec, garbage.with_suffix(".toml"))
    assert "garbage.onnx" in _one_line_error(garbage, "not a loadable ONNX model")
    garbage_pt = tmp_path / "garbage.pt"
    garbage_pt.write_bytes(b"not a zip archive")
    dump_spec(spec, garbage_pt.with_suffix(".toml"))
    _one_line_error(garbage_pt, "not a loadable TorchScript model")
    # 2 GB (sparse) networks and specs are refused by their size, before anything reads them
    huge = tmp_path / "huge.onnx"
    with open(huge, "wb") as f:
        f.truncate(2 * 2**30)
    dump_spec(spec, huge.with_suffix(".toml"))
    assert "huge.onnx: 2048 MiB is too large" in _one_line_error(huge, "too large for a policy network")
    big_spec = tmp_path / "bigspec.onnx"
    big_spec.write_bytes(good.read_bytes())
    with open(big_spec.with_suffix(".toml"), "wb") as f:
        f.truncate(2 * 2**30)
    assert "bigspec.toml: 2048 MiB" in _one_line_error(big_spec, "too large for a TOML policy spec")


def test_resolve_policy_by_name_path_or_refusal(tmp_path):
    shipped = tmp_path / "shipped"
    export_onnx(mlp_actor(SMALL), default_spec(), shipped / "mine" / "policy.onnx")
    (shipped / "empty").mkdir()
    assert available_policies(shipped) == ["mine"]
    assert resolve_policy("mine", shipped) == shipped / "mine" / "policy.onnx"
    assert resolve_policy(str(shipped / "mine" / "policy.onnx"), shipped) == shipped / "mine" / "policy.onnx"
    with pytest.raises(ParamsError, match="neither a shipped policy .*available: mine") as err:
        resolve_policy("nope", shipped)
    assert "\n" not in str(err.value)
    with pytest.raises(ParamsError, match=repr(DEFAULT_POLICY)):
        resolve_policy("", shipped)  # "" means the default, which this folder does not ship


# --------------------------------------------------------------------------- (e) on the plant


def test_policy_low_level_runs_the_mujoco_plant(tmp_path):
    spec = default_spec()
    path = export_onnx(mlp_actor(SMALL, seed=4), spec, tmp_path / "policy.onnx")
    params = with_overrides(Params(), {"lowlevel": {"kind": "policy", "policy": str(path)}})
    plant = MujocoGo2WPlant(params)
    plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.0, 0]))
    ll = plant.make_lowlevel(params)
    assert isinstance(ll, PolicyLowLevel)
    assert isinstance(make_lowlevel(Params(), plant.geometry, plant.tau_max), ModelBasedLowLevel)
    cmd = LowLevelCommand(a_x=0.5, m_psi=1.0, m_theta=-2.0)
    prev = np.zeros(16)
    for k in range(25):
        lin, ang = plant.body_velocity()
        q, qd = plant.joint_state()
        want = build_observation(lin, ang, [0.5, 1.0, -2.0], q, qd, prev, spec)
        t = ll.update(cmd, plant)
        assert t.q_des.shape == (12,) and t.qd_des.shape == (16,) and t.kp.shape == (16,) and t.kd.shape == (16,)
        np.testing.assert_allclose(ll.last["obs"], want, atol=1e-12)
        np.testing.assert_allclose(ll.last["obs"][OBS_SLICES["last_action"]], prev * spec.observation.last_action)
        a = ll.last["action"]
        np.testing.assert_allclose(a, np.clip(ll.policy.act(want), -10, 10), atol=1e-6)
        assert ll.last["inference_s"] > 0
        np.testing.assert_allclose(t.q_des, action_to_joint(a, spec)[0])
        prev = a
        plant.step(t, 0.02)
    assert np.abs(prev).max() > 1e-3
    ll.reset()
    assert not ll.last_action.any()


# --------------------------------------------------------------------------- (f) body velocity


def test_mujoco_body_velocity_matches_the_state_after_a_reset():
    plant = MujocoGo2WPlant(Params())
    plant.reset(np.array([1.0, 2.0, 0.8, 0.0, 0.0, 0.0, 1.0, 0.0]))  # heading 0.8 rad: the rotation matters
    z = plant.state
    lin, ang = plant.body_velocity()
    assert z[V] == pytest.approx(1.0, abs=1e-6)
    assert lin[0] == pytest.approx(z[V], abs=1e-3)
    assert abs(lin[1]) < 1e-3 and abs(lin[2]) < 2e-2
    plant.reset(np.array([0.0, 0.0, -2.0, 0.6, 0.0, 0.0, 1.5, 0.1]))  # sideslip and yaw rate
    z = plant.state
    lin, ang = plant.body_velocity()
    want_lin, want_ang = twist_from_state(z)
    np.testing.assert_allclose(lin[:2], want_lin[:2], atol=2e-3)
    assert lin[1] == pytest.approx(1.5 * math.tan(0.1), abs=2e-3)
    np.testing.assert_allclose(ang, want_ang, atol=1e-3)
    lin2, ang2 = body_twist(plant)  # the runner's entry point uses the plant's own measurement
    np.testing.assert_array_equal(lin2, lin)


def test_rotate_into_body_agrees_with_mujoco():
    rng = np.random.default_rng(2)
    for _ in range(5):
        qt = rng.normal(size=4)
        qt /= np.linalg.norm(qt)
        v = rng.normal(size=3)
        conj = np.zeros(4)
        mujoco.mju_negQuat(conj, qt)
        want = np.zeros(3)
        mujoco.mju_rotVecQuat(want, v, conj)
        np.testing.assert_allclose(rotate_into_body(qt, v), want, atol=1e-12)
