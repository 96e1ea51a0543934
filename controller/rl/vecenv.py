"""Go2WTrainEnv as rsl-rl-lib 6.1.0's VecEnv (rsl_rl/env/vec_env.py), on the CPU.

Observations are a TensorDict of groups: "policy" and its alias "actor" (the actor's, with the
table's noise), "critic" (clean: the critic sees the true state, an asymmetric actor-critic as
in Isaac Lab). extras: "time_outs" (episodes cut by episode_s, so PPO bootstraps them) and "log",
the per-step means of each reward term ("Reward/<term>") and of the env's events.
"""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from controller.rl.env import Go2WTrainEnv
from controller.rl.env_config import env_config_to_dict

OBS_GROUPS = ("policy", "actor", "critic")


class RslVecEnv(VecEnv):
    def __init__(self, env: Go2WTrainEnv):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.spec.action_dim
        self.max_episode_length = env.max_episode_steps
        self.device = "cpu"
        self.cfg = env_config_to_dict(env.config)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.as_tensor(self.env.episode_step.copy(), dtype=torch.long)

    @episode_length_buf.setter
    def episode_length_buf(self, value) -> None:
        # OnPolicyRunner.learn(init_at_random_ep_len=True) spreads the episodes' ends this way
        self.env.episode_step[:] = np.asarray(torch.as_tensor(value).cpu(), dtype=int)

    def _obs(self, obs: dict[str, np.ndarray]) -> TensorDict:
        actor = torch.as_tensor(obs["policy"], dtype=torch.float32)
        critic = torch.as_tensor(obs["critic"], dtype=torch.float32)
        return TensorDict({"policy": actor, "actor": actor, "critic": critic}, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        return self._obs(self.env.obs)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        a = actions.detach().cpu().numpy().astype(float)
        obs, reward, done, info = self.env.step(a)
        log = {f"Reward/{k}": float(np.mean(v)) for k, v in info["rewards"].items()}
        log["Env/terminated"] = float(np.mean(info["terminated"]))
        log["Env/time_outs"] = float(np.mean(info["time_outs"]))
        log["Env/non_foot_contacts"] = float(np.mean(info["non_foot_contacts"]))
        extras = {"time_outs": torch.as_tensor(info["time_outs"], dtype=torch.bool), "log": log}
        return (self._obs(obs), torch.as_tensor(reward, dtype=torch.float32),
                torch.as_tensor(done, dtype=torch.long), extras)

    def close(self) -> None:
        self.env.close()
