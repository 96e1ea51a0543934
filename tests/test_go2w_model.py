"""Our generated Go2-W MJCF against Unitree's model: names, limits, mass, stance, contacts."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controller.params import Go2WModelParams, load_params
from controller.robot import go2w_model as g
from controller.robot import mjcf, stance

ROOT = Path(__file__).resolve().parents[1]
UNITREE = ROOT.parent / "shared" / "models" / "unitree_go2w" / "scene_flat.xml"
NO_UNITREE = (f"missing {UNITREE}: the Unitree Go2-W reference model is the reference copy in ../shared "
              "(next to the repository, not shipped with it); a fresh clone without ../shared skips this")
needs_unitree = pytest.mark.skipif(not UNITREE.exists(), reason=NO_UNITREE)

ACT = mujoco.mjtObj.mjOBJ_ACTUATOR
JNT = mujoco.mjtObj.mjOBJ_JOINT


@pytest.fixture(scope="module")
def ours():
    return g.load_model()


@pytest.fixture(scope="module")
def unitree():
    if not UNITREE.exists():
        pytest.skip(NO_UNITREE)
    return g.load_model(UNITREE)


def _actuator_names(m):
    return [mujoco.mj_id2name(m, ACT, i) for i in range(m.nu)]


def _hinges(m):
    return {mujoco.mj_id2name(m, JNT, j): j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE}


# --------------------------------------------------------------------------- ours alone


def test_ours_is_primitives_only_with_sdk_layout(ours):
    assert ours.nmesh == 0
    allowed = {mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE,
               mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE}
    assert set(ours.geom_type.tolist()) <= allowed
    assert (ours.nq, ours.nv, ours.nu) == (23, 22, 16)
    assert tuple(_actuator_names(ours)) == g.ACTUATOR_NAMES
    # torque motors (gear 1, no bias: the PD is ours), each on the joint of the same name
    assert np.allclose(ours.actuator_gear[:, 0], 1) and np.allclose(ours.actuator_biasprm, 0)
    for a, name in enumerate(g.ACTUATOR_NAMES):
        assert mujoco.mj_id2name(ours, JNT, ours.actuator_trnid[a, 0]) == f"{name}_joint"
    # wheels are continuous, legs limited
    hinges = _hinges(ours)
    assert all(not ours.jnt_limited[hinges[f"{leg}_wheel_joint"]] for leg in g.LEGS)
    assert all(ours.jnt_limited[hinges[f"{leg}_{j}_joint"]] for leg in g.LEGS for j in g.LEG_JOINTS)


def test_ours_joint_axes_follow_the_leg_layout(ours):
    hinges = _hinges(ours)
    for leg in g.LEGS:
        assert np.allclose(ours.jnt_axis[hinges[f"{leg}_hip_joint"]], [1, 0, 0])
        for j in ("thigh", "calf", "wheel"):
            assert np.allclose(ours.jnt_axis[hinges[f"{leg}_{j}_joint"]], [0, 1, 0])
    # hips at the trunk's corners: front legs ahead, left legs at +y
    for leg in g.LEGS:
        body = ours.jnt_bodyid[hinges[f"{leg}_hip_joint"]]
        x, y, _ = ours.body_pos[body]
        assert np.sign(x) == (1 if leg[0] == "F" else -1) and np.sign(y) == (1 if leg[1] == "L" else -1)


def test_wheel_contact_is_a_tire_of_the_right_radius(ours):
    p = Go2WModelParams()
    for gs in g.wheel_geom_ids(ours):
        assert len(gs) == 1
        (gid,) = gs
        assert ours.geom_type[gid] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert ours.geom_size[gid, 0] == pytest.approx(p.wheel_radius_m)
        assert ours.geom_condim[gid] >= 3  # drive and lateral friction
        assert 0.5 <= ours.geom_friction[gid, 0] <= 1.2


def test_stance_keyframe(ours):
    key = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_KEY, "stance")
    assert key >= 0
    qpos = ours.key_qpos[key]
    qadr = g.joint_qpos_ids(ours)
    assert np.allclose(qpos[qadr[:12]], np.tile([0.0, 0.67, -1.3], 4))
    assert qpos[2] == pytest.approx(mjcf.stance_base_height(), abs=1e-9)
    # at the keyframe the tires' bottoms are on the floor (z = 0) to within a millimeter
    d = mujoco.MjData(ours)
    mujoco.mj_resetDataKeyframe(ours, d, key)
    mujoco.mj_kinematics(ours, d)
    bottoms = [d.geom_xpos[gs[0], 2] - ours.geom_size[gs[0], 0] for gs in g.wheel_geom_ids(ours)]
    assert np.allclose(bottoms, 0.0, atol=1e-3)


def test_holds_the_stance_upright_on_four_wheels_for_2s(ours):
    d = stance.settle_stance(ours, seconds=2.0)
    roll, pitch = stance.trunk_roll_pitch(ours, d)
    assert abs(roll) < 0.1 and abs(pitch) < 0.1
    assert 0.35 < stance.base_height(ours, d) < 0.47
    fn = g.wheel_normal_forces(ours, d)
    assert np.all(fn > 0), fn
    touching = [any(int(c.geom1) in gs or int(c.geom2) in gs for c in d.contact[:d.ncon]) for gs in g.wheel_geom_ids(ours)]
    assert all(touching), touching
    # only the tires touch the floor, and they carry the weight
    wheel_geoms = {gid for gs in g.wheel_geom_ids(ours) for gid in gs}
    floor = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for c in d.contact[:d.ncon]:
        assert {int(c.geom1), int(c.geom2)} - {floor} <= wheel_geoms
    assert fn.sum() == pytest.approx(g.total_mass(ours) * 9.81, rel=0.02)


def test_tires_transmit_drive_and_lateral_forces(ours):
    d = stance.settle_stance(ours, seconds=0.5)
    hold = stance.StanceHold(ours, kp=150.0, kd=3.0)
    act, vadr = g.actuator_ids(ours), g.joint_dof_ids(ours)
    x0 = d.qpos[0]
    for _ in range(int(1.5 / ours.opt.timestep)):  # wheel speed PD toward 0.5 m/s
        hold.apply(d)
        d.ctrl[act[12:]] = 2.0 * (0.5 / Go2WModelParams().wheel_radius_m - d.qvel[vadr[12:]])
        mujoco.mj_step(ours, d)
    assert d.qvel[0] == pytest.approx(0.5, abs=0.1) and d.qpos[0] - x0 > 0.4
    # wheels locked, a 40 N side push on the trunk (under mu m g): friction holds it in place
    d = stance.settle_stance(ours, seconds=0.5)
    hold = stance.StanceHold(ours)
    hold.lock_wheels_here(d)
    trunk = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_BODY, g.TRUNK_BODY)
    y0 = d.qpos[1]
    d.xfrc_applied[trunk, 1] = 40.0
    for _ in range(int(1.0 / ours.opt.timestep)):
        hold.apply(d)
        mujoco.mj_step(ours, d)
    assert abs(d.qpos[1] - y0) < 0.03 and abs(d.qvel[1]) < 0.02


def test_params_change_the_model():
    p = dataclasses.replace(Go2WModelParams(), wheel_radius_m=0.1, calf_torque_nm=30.0)
    m = g.load_model(None, p)
    assert m.geom_size[g.wheel_geom_ids(m)[0][0], 0] == pytest.approx(0.1)
    assert m.actuator_ctrlrange[g.actuator_ids(m)[2]].tolist() == [-30.0, 30.0]
    assert mjcf.stance_base_height(p) == pytest.approx(mjcf.stance_base_height() + 0.014)
    # params files reach the model through the [go2w] table
    assert load_params(overrides={"go2w": {"wheel_radius_m": 0.09}}).go2w.wheel_radius_m == 0.09


def test_default_model_path_is_cached_and_keyed_by_params(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    a = g.default_model_path()
    assert a.exists() and tmp_path in a.parents
    assert g.default_model_path() == a
    b = g.default_model_path(dataclasses.replace(Go2WModelParams(), wheel_radius_m=0.09))
    assert b != a and b.exists()
    m = g.load_model(a)
    assert m.nu == 16 and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0


def test_load_model_errors_are_one_line(tmp_path):
    with pytest.raises(g.ModelError, match="not found"):
        g.load_model(tmp_path / "missing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='nonsense'/></body></worldbody></mujoco>")
    with pytest.raises(g.ModelError) as exc:
        g.load_model(bad)
    assert "\n" not in str(exc.value)
    empty = tmp_path / "empty.xml"
    empty.write_text("<mujoco/>")
    with pytest.raises(g.ModelError, match="not a Go2-W model"):
        g.actuator_ids(g.load_model(empty))


# --------------------------------------------------------------------------- against Unitree's


@needs_unitree
def test_total_mass_within_5_percent(ours, unitree):
    assert g.total_mass(unitree) == pytest.approx(19.13, abs=0.01)  # the reference is what we think it is
    assert g.total_mass(ours) == pytest.approx(g.total_mass(unitree), rel=0.05)


@needs_unitree
def test_same_actuators_in_the_same_order(ours, unitree):
    assert _actuator_names(ours) == _actuator_names(unitree)


@needs_unitree
def test_same_joint_names_and_ranges(ours, unitree):
    a, b = _hinges(ours), _hinges(unitree)
    assert set(a) == set(b)
    for name in a:
        assert bool(ours.jnt_limited[a[name]]) == bool(unitree.jnt_limited[b[name]]), name
        assert np.allclose(ours.jnt_range[a[name]], unitree.jnt_range[b[name]], atol=1e-3), name
        assert np.allclose(ours.jnt_axis[a[name]], unitree.jnt_axis[b[name]]), name


@needs_unitree
def test_same_torque_limits(ours, unitree):
    for name in g.ACTUATOR_NAMES:
        i, j = (mujoco.mj_name2id(m, ACT, name) for m in (ours, unitree))
        assert bool(ours.actuator_ctrllimited[i]) == bool(unitree.actuator_ctrllimited[j]), name
        assert np.allclose(ours.actuator_ctrlrange[i], unitree.actuator_ctrlrange[j]), name
        assert np.allclose(ours.actuator_forcerange[i], unitree.actuator_forcerange[j]), name
        assert ours.actuator_gear[i, 0] == unitree.actuator_gear[j, 0], name


@needs_unitree
def test_name_helpers_agree_on_both_models(ours, unitree):
    for m in (ours, unitree):
        ids = g.actuator_ids(m)
        assert [mujoco.mj_id2name(m, ACT, i) for i in ids] == list(g.ACTUATOR_NAMES)
        hinges = _hinges(m)
        assert g.joint_qpos_ids(m).tolist() == [int(m.jnt_qposadr[hinges[n]]) for n in g.JOINT_NAMES]
        assert g.joint_dof_ids(m).tolist() == [int(m.jnt_dofadr[hinges[n]]) for n in g.JOINT_NAMES]
        for leg, gs in zip(g.LEGS, g.wheel_geom_ids(m)):
            assert gs and all(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[x]) == f"{leg}_wheel_link"
                              for x in gs)


@needs_unitree
def test_standing_height_matches_unitree_within_3cm(ours, unitree):
    d_ours, d_unitree = stance.settle_stance(ours, seconds=1.0), stance.settle_stance(unitree, seconds=1.0)
    h_ours, h_unitree = stance.base_height(ours, d_ours), stance.base_height(unitree, d_unitree)
    assert 0.38 < h_unitree < 0.45  # the reference stands where its README says
    assert h_ours == pytest.approx(h_unitree, abs=0.03)
    # Unitree's wheel geoms (found from its body tree) carry its weight too
    fn = g.wheel_normal_forces(unitree, d_unitree)
    assert np.all(fn > 0) and fn.sum() == pytest.approx(g.total_mass(unitree) * 9.81, rel=0.02)
    assert stance.standing_height(ours) == pytest.approx(h_ours, abs=1e-9)


# --------------------------------------------------------------------------- CLI


def _rollrace(*args):
    exe = Path(sys.executable).with_name("rollrace")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize("scene", [False, True])
@pytest.mark.slow
def test_cli_export_writes_a_model_mujoco_loads(tmp_path, scene):
    out = tmp_path / "go2w.xml"
    res = _rollrace("model", "export", "-o", str(out), "--scene" if scene else "--no-scene")
    assert res.returncode == 0, res.stderr
    m = mujoco.MjModel.from_xml_path(str(out))
    assert tuple(_actuator_names(m)) == g.ACTUATOR_NAMES
    assert (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0) == scene
    assert (m.nlight > 0) == scene


def test_cli_info_json_on_ours(tmp_path):
    import json

    res = _rollrace("model", "info", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert [a["name"] for a in doc["actuators"]] == list(g.ACTUATOR_NAMES)
    assert doc["actuators"][2]["ctrl_max"] == pytest.approx(45.43)
    assert doc["mass_kg"] == pytest.approx(19.13, rel=0.05)
    assert 0.38 < doc["standing_height_m"] < 0.45


@pytest.mark.parametrize("content, message", [
    (None, "not found"),
    ("<mujoco><worldbody><bogus/></worldbody></mujoco>", "not a valid MJCF"),
    ("garbage <<", "not a valid MJCF"),
    ("<mujoco/>", "not a Go2-W model"),
])
def test_cli_info_bad_file_is_one_line_and_exit_code_2(tmp_path, content, message):
    path = tmp_path / "model.xml"
    if content is not None:
        path.write_text(content)
    res = _rollrace("model", "info", str(path))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], res.stderr
