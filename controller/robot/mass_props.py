"""A Go2-W MJCF's own numbers for the MPC's vehicle table: mass, CG height, wheel track, CG to
axles, roll and yaw inertia about the CG, at the stance pose. The paper's table (15 kg, h 0.40,
w 0.55, ...) is the paper's; these are the model's, to set beside it and beside an identified
model (rollrace identify --model)."""

from __future__ import annotations

import numpy as np

from controller.robot import go2w_model as gm
from controller.robot.stance import reset_to_stance


def model_prior(values: dict[str, float]) -> dict[str, float]:
    """The MJCF's numbers as the MPC's vehicle table: the roll equation pivots on the floor line,
    so its I_x is i_x_floor; the tires' cornering stiffnesses are not in an MJCF (left out)."""
    out = {k: values[k] for k in ("m", "h", "w", "l_f", "l_r", "i_z")}
    out["i_x"] = values["i_x_floor"]
    return out


def vehicle_of_model(model, stance=None) -> dict[str, float]:
    """{"m", "h", "w", "l_f", "l_r", "i_x", "i_z", "i_x_floor"} of the robot standing level at
    the origin, heading +x. i_x, i_z are about the whole robot's CG; i_x_floor about the line
    where the tires meet the floor (i_x + m h^2: the pivot of the paper's roll equation)."""
    import mujoco

    from controller.params import Params
    from controller.robot.legs import LegGeometry

    stance = tuple(stance) if stance is not None else tuple(Params().go2w.stance)
    geom = LegGeometry.from_model(model, stance)
    data = mujoco.MjData(model)
    reset_to_stance(model, data, stance, clearance_m=0.0)
    bodies = np.arange(1, model.nbody)  # 0 is the world
    mass = model.body_mass[bodies]
    com = data.xipos[bodies]
    cg = (mass[:, None] * com).sum(axis=0) / mass.sum()
    inertia = np.zeros((3, 3))
    for b, mb, r in zip(bodies, mass, com - cg):
        rot = data.ximat[b].reshape(3, 3)
        inertia += rot @ np.diag(model.body_inertia[b]) @ rot.T + mb * (r @ r * np.eye(3) - np.outer(r, r))
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in gm.JOINT_NAMES[-4:]]
    axle_x = data.xanchor[jid, 0]  # wheel joints, FR FL RR RL
    m, h = float(mass.sum()), geom.cg_height
    return {"m": m, "h": h, "w": geom.feet_width, "l_f": float(np.mean(axle_x[:2]) - cg[0]),
            "l_r": float(cg[0] - np.mean(axle_x[2:])), "i_x": float(inertia[0, 0]), "i_z": float(inertia[2, 2]),
            "i_x_floor": float(inertia[0, 0] + m * h * h)}
