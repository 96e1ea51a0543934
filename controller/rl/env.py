"""Batched MuJoCo Go2-W training env for the RL low level (sec. Online RL Low-Level Control).

B robots, each in its own MjModel copy (its own masses, friction and PD gains), step together at
the paper's rates: the policy at 50 Hz over the firmware PD at 500 Hz (physics_dt 0.002 s,
decimation 10). Actions go through controller.policy.action.action_to_joint and observations come
from controller.policy.observation.build_observation, the functions the runner uses on the robot.

Speed. The firmware PD (eq. PD) is MuJoCo's own actuator: each motor becomes a general actuator
with force = Kp q_d - Kp q - Kd qd (legs, ctrl = q_d) or Kd qd_d - Kd qd (wheels, ctrl = qd_d),
clipped to the motor's torque limit (forcerange): the MujocoGo2WPlant's per-step PD with
torque_limits, evaluated by MuJoCo at every physics step. So the `decimation` physics steps of
all B robots run inside mujoco.rollout (C, threads, no Python per substep). Contacts are read
by contact sensors over the substeps (tires: net force; other bodies: touching or not), joint
torques by actuator-force sensors; everything else per policy step is vectorized NumPy.

Episode: reset draws the randomization (controller.rl.events), a heading, a start speed (wheels
spinning to match) and a command; terminations are roll or pitch past the limit, a non-tire
body on the floor, or a diverged simulation; episodes time out after episode_s. Done envs reset
inside `step` (the observation returned is the new episode's), as Isaac Lab's envs do.
"""

from __future__ import annotations

import copy
import math
import os

import mujoco
import numpy as np
from mujoco import rollout

from controller.lowlevel.command import LowLevelCommand, body_command
from controller.model import V, discrete_step
from controller.params import Params, ParamsError
from controller.rl import commands as cmds
from controller.policy.action import action_to_joint
from controller.sysid.delivered import delivered_step, heading_lateral_accel
from controller.rl.env_model import (
    STATE_CONTROL, STATE_FULL, Measurement, build_robot_model, initial_state, measure, set_pd_gains,
)
from controller.rl.env_config import EnvConfig, command_ranges, speed_range, tilt_limit
from controller.rl.events import ModelDefaults, apply_reset_sample, nominal_events, observation_noise, sample_events
from controller.policy.observation import build_observation
from controller.rl.rewards import RewardState, reward_terms, total_reward
from controller.policy.spec import ACTION_DIM, OBS_DIM, PolicySpec, default_spec
from controller.robot.legs import N_JOINT, N_LEG, JointTargets

_MAX_QVEL = 1e3  # a |qvel| beyond this [rad/s, m/s] is a diverged simulation


# --------------------------------------------------------------------------- the env


class PlantView:
    """Env i as a plant for a low level (ModelBasedLowLevel.update, PolicyLowLevel.update)."""

    def __init__(self, env: "Go2WTrainEnv", i: int):
        self.env, self.i = env, int(i)

    @property
    def state(self) -> np.ndarray:
        return self.env.meas.z[self.i].copy()

    @property
    def t(self) -> float:
        return float(self.env.episode_step[self.i]) * self.env.dt

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.env.meas.q[self.i].copy(), self.env.meas.qd[self.i].copy()

    def body_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) trunk velocity in the trunk frame, exact (as the MuJoCo plant's)."""
        return self.env.meas.lin_vel_b[self.i].copy(), self.env.meas.ang_vel_b[self.i].copy()


class Go2WTrainEnv:
    """B Go2-W robots at the policy rate: reset(ids), step(actions (B, 16)) -> obs, reward, done, info.

    obs: {"policy": (B, 53) with the table's observation noise, "critic": (B, 53) clean}.
    info: "rewards" {term: (B,) weighted, dt-scaled}, "time_outs", "terminated" (B,) bool,
    "command", "delivered" (B, 3), "non_foot_contacts" (B,).
    """

    def __init__(self, config: EnvConfig = EnvConfig(), params: Params = Params(), spec: PolicySpec | None = None):
        self.config, self.params = config, params
        self.spec = spec if spec is not None else default_spec(params)
        if (self.spec.obs_dim, self.spec.action_dim) != (OBS_DIM, ACTION_DIM):
            raise ParamsError(f"the env makes {OBS_DIM} observations and takes {ACTION_DIM} actions")
        self.rng = np.random.default_rng(config.seed)
        self.robot = r = build_robot_model(params, config)
        self.dt = config.policy_dt
        self.num_envs = n = config.num_envs
        self.max_episode_steps = config.max_episode_steps
        self.defaults = ModelDefaults.of(r.model, r.trunk, r.tire_geoms)
        self.models = [copy.copy(r.model) for _ in range(n)]
        threads = config.threads or os.cpu_count() or 1
        self._datas = [mujoco.MjData(r.model) for _ in range(threads)]
        self._scratch = mujoco.MjData(r.model)
        self._pool = rollout.Rollout(nthread=threads if threads > 1 else 0)
        nstate = mujoco.mj_stateSize(r.model, STATE_FULL)
        self._control = np.zeros((n, config.decimation, mujoco.mj_stateSize(r.model, STATE_CONTROL)))
        self._xfrc = r.model.nu + 6 * r.trunk  # the trunk's wrench within a control vector
        self._out_state = np.zeros((n, config.decimation, nstate))
        self._out_sens = np.zeros((n, config.decimation, r.model.nsensordata))
        self._warmstart = np.zeros((n, r.model.nv))
        q_pol = np.zeros(N_JOINT)
        q_pol[self.spec.leg_slots] = self.spec.default_angles_array
        self.q_default = q_pol[self.spec.policy_of_sdk][:N_LEG]  # SDK order
        _, _, self.kp0, self.kd0 = action_to_joint(np.zeros(ACTION_DIM), self.spec)
        self.kp, self.kd = np.tile(self.kp0, (n, 1)), np.tile(self.kd0, (n, 1))
        self.terms = reward_terms(params.rl.rewards, config.sigma, config.foot_force_threshold_n)
        self.ranges = command_ranges(config, params)
        self.traces = self._traces()
        self._tilt = tilt_limit(config, params)
        # per-env state
        self.state = np.zeros((n, nstate))
        self.episode_step = np.zeros(n, dtype=int)
        self.action = np.zeros((n, ACTION_DIM))  # the last action (policy order, clipped)
        self.command = np.zeros((n, 3))
        self.delivered = np.zeros((n, 3))
        self.impulse = np.zeros((n, 6))
        self.impulse_steps = np.zeros(n, dtype=int)
        self.push_left_s = np.zeros(n)
        self._src_trace = np.zeros(n, dtype=bool)
        self._uniform = np.zeros((n, 3))
        self._hold = np.zeros(n, dtype=int)
        self._win = np.zeros((n, 2), dtype=int)  # trace window (start, length)
        self._k = np.zeros(n)  # position in it [trace samples]
        self.meas = measure(self.state, r, np.zeros(n))
        self.obs: dict[str, np.ndarray] = {}
        self.reset()

    def _traces(self) -> cmds.Traces | None:
        c = self.config
        if not c.trace_dir or c.trace_share <= 0:
            return None
        found = cmds.find_traces(c.trace_dir)
        return cmds.load_traces(found if found is not None else cmds.record_mpc_traces(c.trace_dir, self.params))

    # ------------------------------------------------------------------ reset

    def reset(self, ids=None) -> dict[str, np.ndarray]:
        """Start new episodes in envs `ids` (all when None); returns every env's observation."""
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids, dtype=int).reshape(-1)
        if len(ids):
            self._reset(ids)
        self.obs = self._observe()
        return self.obs

    def _reset(self, ids: np.ndarray) -> None:
        c, r, table, k = self.config, self.robot, self.params.rl.randomization, len(ids)
        nb = len(self.defaults.others)
        sample = sample_events(self.rng, k, table, "reset", nb) if c.randomize else nominal_events(k, nb)
        lo, hi = speed_range(c, self.params)
        v0 = self.rng.uniform(lo, hi, k)
        yaw = self.rng.uniform(-math.pi, math.pi, k)
        for j, i in enumerate(ids):
            m = self.models[i]
            apply_reset_sample(m, self.defaults, sample, j)
            mujoco.mj_setConst(m, self._scratch)  # masses enter MuJoCo's derived constants
            self.kp[i] = self.kp0 * sample["stiffness_scale"][j]
            self.kd[i] = self.kd0 * sample["damping_scale"][j]
            set_pd_gains(m, r, self.kp[i], self.kd[i])
            self.state[i] = initial_state(m, self._scratch, r, self.q_default, float(yaw[j]), float(v0[j]),
                                          self.params.mujoco.initial_penetration_m)
        self.impulse[ids] = np.concatenate([sample["impulse_force_n"], sample["impulse_torque_nm"]], 1)
        self.impulse_steps[ids] = int(round(c.impulse_s / self.dt))
        push = sample_events(self.rng, k, table, "interval", nb)
        self.push_left_s[ids] = push["push_interval_s"] if c.randomize else np.inf
        self.episode_step[ids] = 0
        self._warmstart[ids] = 0.0
        self.action[ids] = 0.0
        self.delivered[ids] = 0.0
        self._refresh(ids, np.zeros(k))  # a new episode's heading starts in (-pi, pi]
        self._new_commands(ids)

    def _refresh(self, ids: np.ndarray, psi_prev: np.ndarray) -> None:
        """Re-measure envs `ids` after their state was set from outside the physics."""
        m = measure(self.state[ids], self.robot, psi_prev)
        for name in Measurement.__dataclass_fields__:
            getattr(self.meas, name)[ids] = getattr(m, name)

    # ------------------------------------------------------------------ commands

    def _new_commands(self, ids: np.ndarray) -> None:
        k, rng = len(ids), self.rng
        self._hold[ids] = cmds.sample_hold_steps(rng, k, self.config.resample_s, self.dt)
        self._uniform[ids] = cmds.sample_uniform(rng, k, self.ranges)
        if self.traces is not None:
            self._src_trace[ids] = rng.uniform(size=k) < self.config.trace_share
            start, length, offset = cmds.sample_windows(rng, k, self.traces)
            self._win[ids] = np.stack([start, length], 1)
            self._k[ids] = offset
        self._set_command(ids)

    def _set_command(self, ids: np.ndarray) -> None:
        u = self._uniform[ids]
        if self.traces is not None:
            tr = cmds.trace_commands(self.traces, self._win[ids, 0], self._win[ids, 1], self._k[ids])
            u = np.where(self._src_trace[ids, None], tr, u)
        b = self.params.mpc.bounds
        self.command[ids] = cmds.guard_a_x(u, self.meas.z[ids, V], b.v_min, b.v_max)

    def _advance_commands(self) -> None:
        self._hold -= 1
        if self.traces is not None:
            self._k += self.dt / self.traces.dt
        due = np.flatnonzero(self._hold <= 0)
        if len(due):
            self._new_commands(due)
        self._set_command(np.arange(self.num_envs))

    # ------------------------------------------------------------------ stepping

    def step(self, actions):
        """One policy step of every env; returns (obs, reward (B,), done (B,), info)."""
        c, r, n = self.config, self.robot, self.num_envs
        a = np.asarray(actions, dtype=float)
        if a.shape != (n, ACTION_DIM):
            raise ValueError(f"step: actions must have shape ({n}, {ACTION_DIM}), got {a.shape}")
        a = np.clip(a, -self.spec.action.clip, self.spec.action.clip)
        q_des, qd_des, _, _ = action_to_joint(a, self.spec)
        ctl = self._control
        ctl[:, :, r.act[:N_LEG]] = q_des[:, None, :]
        ctl[:, :, r.act[N_LEG:]] = qd_des[:, None, N_LEG:]
        ctl[:, :, self._xfrc:self._xfrc + 6] = (self.impulse * (self.impulse_steps > 0)[:, None])[:, None, :]
        self._pool.rollout(self.models, self._datas, self.state, ctl, control_spec=STATE_CONTROL, skip_checks=True,
                           nstep=c.decimation, initial_warmstart=self._warmstart, state=self._out_state,
                           sensordata=self._out_sens)
        prev, t_prev = self.meas, self.state[:, 0].copy()
        self.state = np.ascontiguousarray(self._out_state[:, -1])
        self._warm_from_rollout()
        qvel = self.state[:, 1 + r.model.nq:1 + r.model.nq + r.model.nv]
        finite = np.all(np.isfinite(self.state), axis=1) & np.all(np.abs(qvel) < _MAX_QVEL, axis=1)
        # MuJoCo resets a diverging simulation (bad qacc: time back to 0) or stops it on a
        # warning (time stands still): either way the clock did not advance by the step
        finite &= np.abs(self.state[:, 0] - t_prev - c.decimation * c.physics_dt) < 0.5 * c.physics_dt
        self.state[~finite] = 0.0  # measured as zeros, reset below
        self.meas = m = measure(self.state, r, prev.z[:, 2])
        a_y = heading_lateral_accel(prev.v_world, m.v_world, prev.z[:, 2], m.z[:, 2], self.dt)
        raw = delivered_step(prev.z, m.z, a_y, self.dt, self.params.vehicle)
        alpha = min(1.0, self.dt / c.delivered_filter_s) if c.delivered_filter_s > 0 else 1.0
        self.delivered += alpha * (raw - self.delivered)
        sens = self._out_sens
        non_foot = np.sum(np.any(sens[:, :, r.body_sensor] > 0, axis=1), axis=1)
        force = sens[:, :, r.wheel_sensor[:, None] + np.arange(1, 4)]  # (B, substeps, 4, 3)
        tau = sens[:, -1, r.tau_sensor] * r.gear
        rs = RewardState(command=self.command, delivered=self.delivered, gravity_b=m.gravity_b,
                         lin_vel_b=m.lin_vel_b, ang_vel_b=m.ang_vel_b, leg_q=m.q[:, :N_LEG], leg_qd=m.qd[:, :N_LEG],
                         leg_tau=tau[:, :N_LEG], action=a, last_action=self.action, non_foot_contacts=non_foot,
                         foot_force=np.max(np.linalg.norm(force, axis=-1), axis=1))
        reward, per = total_reward(self.terms, rs, self.dt)
        reward = np.where(finite, reward, 0.0)
        per = {k: np.where(finite, v, 0.0) for k, v in per.items()}
        terminated = ~finite | (np.abs(m.roll) > self._tilt) | (np.abs(m.pitch) > self._tilt)
        if c.terminate_on_contact:
            terminated |= non_foot > 0
        self.episode_step += 1
        time_outs = (self.episode_step >= self.max_episode_steps) & ~terminated
        done = terminated | time_outs
        info = {"rewards": per, "time_outs": time_outs, "terminated": terminated, "command": self.command.copy(),
                "delivered": self.delivered.copy(), "non_foot_contacts": non_foot}
        self.action = a
        self.impulse_steps -= 1
        self._push()
        self._advance_commands()
        done_ids = np.flatnonzero(done)
        if len(done_ids):
            self._reset(done_ids)
        self.obs = self._observe()
        return self.obs, reward, done, info

    def _warm_from_rollout(self) -> None:
        """The constraint solver's warm start for the next rollout: the last substep's
        acceleration (qvel difference / dt). Without it every policy step's first substep
        starts the solver cold and takes ~4x the time of a warm one."""
        nq, nv, h = self.robot.model.nq, self.robot.model.nv, self.config.physics_dt
        if self.config.decimation < 2:
            return
        v = self._out_state[:, -2:, 1 + nq:1 + nq + nv]
        self._warmstart[:] = (v[:, 1] - v[:, 0]) / h

    def _push(self) -> None:
        """Velocity kicks (table: push velocity every push interval); the kicked envs are
        re-measured so the kick is not taken for a delivered acceleration."""
        self.push_left_s -= self.dt
        due = np.flatnonzero(self.push_left_s <= 0)
        if not len(due):
            return
        table = self.params.rl.randomization
        ev = sample_events(self.rng, len(due), table, "interval", len(self.defaults.others))
        dv = 1 + self.robot.model.nq + self.robot.base_v
        self.state[due, dv:dv + 2] += ev["push_velocity_mps"]
        self.push_left_s[due] = ev["push_interval_s"]
        self._refresh(due, self.meas.z[due, 2])

    def _observe(self) -> dict[str, np.ndarray]:
        m, spec = self.meas, self.spec
        clean = build_observation(m.lin_vel_b, m.ang_vel_b, self.command, m.q, m.qd, self.action, spec)
        if not self.config.obs_noise:
            return {"policy": clean, "critic": clean}
        e = observation_noise(self.rng, self.num_envs, self.params.rl.obs_noise)
        noisy = build_observation(m.lin_vel_b + e["lin_vel"], m.ang_vel_b + e["ang_vel"], self.command,
                                  m.q + e["joint_pos"], m.qd + e["joint_vel"], self.action, spec)
        return {"policy": noisy, "critic": clean}

    # ------------------------------------------------------------------ teacher support

    def plant_view(self, i: int) -> PlantView:
        return PlantView(self, i)

    def teacher_command(self, i: int) -> LowLevelCommand:
        """Env i's command u with the targets the MPC would send along: the paper's model
        (controller.model.discrete_step) stepped from env i's measured z by the low level's lead
        (params.plant.target_lead_s with interpolated targets, one MPC step with step targets)."""
        p = self.params
        lead = p.plant.target_lead_s if p.plant.targets == "interpolated" and p.plant.target_lead_s > 0 else p.mpc.dt
        u = self.command[i].copy()
        z_next = np.asarray(discrete_step(self.meas.z[i].copy(), u, p.vehicle, lead, p.mpc.scheme), dtype=float)
        return body_command(u, z_next, roll=True, lean_source=p.plant.lean_source, g=p.vehicle.g)

    def actions_from_targets(self, targets) -> np.ndarray:
        """(B, 16) actions whose action_to_joint gives each env's JointTargets (the inverse map:
        a_leg = (q_d - default) / leg_scale, a_wheel = qd_d / wheel_scale, clipped to the action
        clip). The targets' own gains are not used: the env runs the spec's (randomized) gains,
        which for default_spec are the model-based low level's."""
        if len(targets) != self.num_envs:
            raise ValueError(f"actions_from_targets: {len(targets)} targets for {self.num_envs} envs")
        s = self.spec
        q = np.stack([t.q_des for t in targets])
        qd = np.stack([t.qd_des for t in targets])
        a = np.zeros((self.num_envs, ACTION_DIM))
        q_full = np.concatenate([q, np.zeros((len(q), N_JOINT - N_LEG))], 1)
        a[:, s.leg_slots] = (q_full[:, s.sdk_of_leg] - s.default_angles_array) / s.action.leg_scale
        a[:, s.wheel_slots] = qd[:, s.sdk_of_joint[s.wheel_slots]] / s.action.wheel_scale
        return np.clip(a, -s.action.clip, s.action.clip)

    def step_targets(self, targets: list[JointTargets]):
        """step() with one JointTargets per env (e.g. the model-based teacher's)."""
        return self.step(self.actions_from_targets(targets))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
