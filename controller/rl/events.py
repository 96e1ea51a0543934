"""Domain randomization (table tab:rl_params, 'Domain Randomization') as named event terms, and
the actor's observation noise ('Observation Noise'): seeded sampling, pure over NumPy, plus the
one function that writes a sample into an env's own MjModel.

Every row of the table is one `EventTerm` named like its `Params().rl.randomization` field, with
its mode: "reset" rows are drawn once per episode, "interval" rows (the pushes) every
push_interval_s. The ranges are the table's, read from the params, never re-typed.

Friction: MuJoCo has one sliding coefficient per contact for sticking and slipping alike (its
friction cone). The table's two are mapped to it as mu = min(dynamic, static): the dynamic
coefficient, kept at or below the static one (PhysX's and Isaac Lab's consistency rule), since
skid steering scrubs the tires sideways in every turn, i.e. they slide. The tire geoms carry
the coefficient (they have contact priority over the floor, see MujocoGo2WPlant).
Masses: the trunk gets the additive offset, every other robot body its own scale; inertias
scale with their body's mass (a denser body of the same shape). The CoM offset moves the
trunk's. Stiffness and damping scale each joint's PD gains (the env writes those into its PD
actuators). The reset impulse is a trunk wrench applied for EnvConfig.impulse_s after reset;
pushes set a random horizontal velocity kick on the trunk (Isaac Lab's push_by_setting_velocity).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import mujoco
import numpy as np

from controller.params import ObservationNoise, Randomization


@dataclass(frozen=True)
class EventTerm:
    name: str  # the Randomization field (table row)
    mode: str  # "reset" | "interval"
    per: str  # what one draw covers: "env" (a scalar), "body" (each other body), "axis" (x y z),
    #           "joint" (16, SDK order), "plane" (x y)


EVENT_TERMS = (
    EventTerm("static_friction", "reset", "env"),
    EventTerm("dynamic_friction", "reset", "env"),
    EventTerm("base_mass_offset_kg", "reset", "env"),
    EventTerm("other_mass_scale", "reset", "body"),
    EventTerm("com_offset_m", "reset", "axis"),
    EventTerm("stiffness_scale", "reset", "joint"),
    EventTerm("damping_scale", "reset", "joint"),
    EventTerm("impulse_force_n", "reset", "axis"),
    EventTerm("impulse_torque_nm", "reset", "axis"),
    EventTerm("push_velocity_mps", "interval", "plane"),
    EventTerm("push_interval_s", "interval", "env"),
)


def _shape(per: str, n_bodies: int) -> tuple[int, ...]:
    return {"env": (), "body": (n_bodies,), "axis": (3,), "joint": (16,), "plane": (2,)}[per]


def sample_events(rng: np.random.Generator, n: int, table: Randomization, mode: str, n_bodies: int,
                  terms=EVENT_TERMS) -> dict[str, np.ndarray]:
    """{row name: (n, ...) uniform draws within the row's range} for the rows of `mode`."""
    out = {}
    for t in terms:
        if t.mode == mode:
            lo, hi = getattr(table, t.name)
            out[t.name] = rng.uniform(lo, hi, size=(n, *_shape(t.per, n_bodies)))
    return out


def nominal_events(n: int, n_bodies: int) -> dict[str, np.ndarray]:
    """The reset sample that changes nothing (randomization off): friction from the model."""
    return {"static_friction": np.full(n, np.nan), "dynamic_friction": np.full(n, np.nan),
            "base_mass_offset_kg": np.zeros(n), "other_mass_scale": np.ones((n, n_bodies)),
            "com_offset_m": np.zeros((n, 3)), "stiffness_scale": np.ones((n, 16)), "damping_scale": np.ones((n, 16)),
            "impulse_force_n": np.zeros((n, 3)), "impulse_torque_nm": np.zeros((n, 3))}


def friction_coefficient(static, dynamic) -> np.ndarray:
    """MuJoCo's one sliding coefficient from the table's static and dynamic ones (see module doc)."""
    return np.minimum(np.asarray(dynamic, dtype=float), np.asarray(static, dtype=float))


@dataclass(frozen=True)
class ModelDefaults:
    """The unrandomized values a reset sample starts from (read once off the base model)."""

    trunk: int  # body id
    others: np.ndarray  # ids of the other robot bodies
    tire_geoms: np.ndarray  # geom ids of the tires
    body_mass: np.ndarray
    body_inertia: np.ndarray
    body_ipos: np.ndarray
    tire_friction: np.ndarray  # (n_tire_geoms, 3)

    @classmethod
    def of(cls, model: mujoco.MjModel, trunk: int, tire_geoms) -> "ModelDefaults":
        root = model.body_rootid[trunk]
        others = np.array([b for b in range(1, model.nbody) if model.body_rootid[b] == root and b != trunk], dtype=int)
        tires = np.asarray(tire_geoms, dtype=int)
        return cls(trunk=int(trunk), others=others, tire_geoms=tires, body_mass=model.body_mass.copy(),
                   body_inertia=model.body_inertia.copy(), body_ipos=model.body_ipos.copy(),
                   tire_friction=model.geom_friction[tires].copy())


def apply_reset_sample(model: mujoco.MjModel, base: ModelDefaults, sample: dict[str, np.ndarray], i: int) -> None:
    """Write env i's draw of `sample` (from sample_events or nominal_events) into its model:
    friction, masses (with inertias), CoM. Gains and impulses are applied by the env. The caller
    runs mj_setConst afterwards (masses enter MuJoCo's derived constants)."""
    model.body_mass[:] = base.body_mass
    model.body_inertia[:] = base.body_inertia
    model.body_ipos[:] = base.body_ipos
    model.geom_friction[base.tire_geoms] = base.tire_friction
    mu = friction_coefficient(sample["static_friction"][i], sample["dynamic_friction"][i])
    if np.isfinite(mu):
        model.geom_friction[base.tire_geoms, 0] = mu
    t = base.trunk
    mass = max(base.body_mass[t] + float(sample["base_mass_offset_kg"][i]), 0.1 * base.body_mass[t])
    model.body_mass[t] = mass
    model.body_inertia[t] = base.body_inertia[t] * (mass / base.body_mass[t])
    scale = np.asarray(sample["other_mass_scale"][i], dtype=float)
    model.body_mass[base.others] = base.body_mass[base.others] * scale
    model.body_inertia[base.others] = base.body_inertia[base.others] * scale[:, None]
    model.body_ipos[t] = base.body_ipos[t] + sample["com_offset_m"][i]


def observation_noise(rng: np.random.Generator, n: int, noise: ObservationNoise) -> dict[str, np.ndarray]:
    """Uniform +- noise per measured quantity (table 'Observation Noise'), in the quantities'
    units: lin_vel (n, 3), ang_vel (n, 3), joint_pos (n, 16), joint_vel (n, 16)."""
    return {"lin_vel": rng.uniform(-noise.lin_vel, noise.lin_vel, (n, 3)),
            "ang_vel": rng.uniform(-noise.ang_vel, noise.ang_vel, (n, 3)),
            "joint_pos": rng.uniform(-noise.joint_pos, noise.joint_pos, (n, 16)),
            "joint_vel": rng.uniform(-noise.joint_vel, noise.joint_vel, (n, 16))}


def table_rows() -> tuple[str, ...]:
    """The randomization table's rows (for checks that every row has a term)."""
    return tuple(f.name for f in fields(Randomization))
