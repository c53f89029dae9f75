"""Environment interfaces over the Rust `VecEnv`.

- `Sb3VecEnv`: a stable-baselines3 `VecEnv` whose rows are the learned agents (2 per
  world in self-play: one shared policy drives both herders), with `action_masks` for
  sb3-contrib's MaskablePPO.
- `HerdingEnv`: a Gymnasium env, one learned herder beside a heuristic AA.
- `HerdingParallelEnv`: a PettingZoo parallel env, both herders learned (for RLlib and
  other multi-agent trainers).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _Sb3VecEnv

from ._corral import N_ACTIONS, OBS_DIM, VecEnv

OBSERVATION_SPACE = spaces.Box(low=-np.inf, high=np.inf, shape=(OBS_DIM,), dtype=np.float32)
ACTION_SPACE = spaces.Discrete(N_ACTIONS)


class Sb3VecEnv(_Sb3VecEnv):
    """The Rust vectorised environment as an SB3 `VecEnv` (auto-reset, terminal obs in infos)."""

    def __init__(self, mode: str, n_worlds: int, conditions=("C",), seed: int = 0, time_limit_s: float = 300.0, partner: str = "sca"):
        self.rust = VecEnv(mode, n_worlds, list(conditions), seed=seed, time_limit_s=time_limit_s, partner=partner)
        self.render_mode = None
        super().__init__(self.rust.n_agents, OBSERVATION_SPACE, ACTION_SPACE)
        self._actions = np.zeros(self.num_envs, dtype=np.int64)
        self._masks = np.ones((self.num_envs, N_ACTIONS), dtype=bool)
        self._t = np.zeros(self.num_envs)
        self.episodes: list[dict] = []

    def reset(self):
        seed = self._seeds[0]
        obs, self._masks = self.rust.reset(seed)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self):
        obs, self._masks, rewards, terminated, truncated, final_obs, episodes = self.rust.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        per = self.rust.agents_per_world
        for e in episodes:
            for i in range(e["world"] * per, (e["world"] + 1) * per):
                infos[i]["episode"] = {"r": e["return"], "l": e["steps"], "t": e["duration_s"]}
                infos[i]["is_success"] = e["contained"]
            self.episodes.append(e)
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = final_obs[i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards, dones, infos

    def action_masks(self) -> np.ndarray:
        return self._masks

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        idx = self._indices(indices)
        if method_name == "action_masks":
            return [self._masks[i] for i in idx]
        result = getattr(self, method_name)(*args, **kwargs)
        return [result] * len(idx)

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


class HerdingEnv(gym.Env):
    """One learned herder beside a heuristic AA (HS-DRL's set-up), as a Gymnasium env.

    `info["action_mask"]` holds the allowed actions (int8, Gymnasium's convention);
    `action_masks()` the current ones as booleans (sb3-contrib's).
    """

    metadata = {"render_modes": []}
    observation_space = OBSERVATION_SPACE
    action_space = ACTION_SPACE

    def __init__(self, conditions=("C",), partner: str = "sca", time_limit_s: float = 300.0, seed: int = 0):
        self._args = dict(conditions=list(conditions), time_limit_s=time_limit_s, partner=partner)
        self._rust = VecEnv("hs", 1, seed=seed, **self._args)
        self._mask = np.ones(N_ACTIONS, dtype=bool)

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        obs, masks = self._rust.reset(seed)
        self._mask = masks[0]
        return obs[0], {"action_mask": self._mask.astype(np.int8)}

    def step(self, action):
        obs, masks, rewards, term, trunc, final_obs, episodes = self._rust.step(np.array([int(action)], dtype=np.int64))
        info: dict[str, Any] = {}
        if term[0] or trunc[0]:
            info["episode"] = episodes[0]
            info["next_episode_obs"] = obs[0]
            obs = final_obs
        self._mask = masks[0]
        info["action_mask"] = self._mask.astype(np.int8)
        return obs[0], float(rewards[0]), bool(term[0]), bool(trunc[0] and not term[0]), info

    def action_masks(self) -> np.ndarray:
        return self._mask


class HerdingParallelEnv(ParallelEnv):
    """Both herders learned (SP-DRL's set-up), as a PettingZoo parallel env."""

    metadata = {"name": "corral_herding_v1", "render_modes": []}

    def __init__(self, conditions=("C",), time_limit_s: float = 300.0, seed: int = 0):
        self.possible_agents = ["herder_0", "herder_1"]
        self.agents = []
        self._rust = VecEnv("sp", 1, list(conditions), seed=seed, time_limit_s=time_limit_s)

    def observation_space(self, agent):
        return OBSERVATION_SPACE

    def action_space(self, agent):
        return ACTION_SPACE

    def _pack(self, obs, masks):
        return (
            {a: obs[i] for i, a in enumerate(self.possible_agents)},
            # PettingZoo's convention: an int8 mask under info["action_mask"].
            {a: {"action_mask": masks[i].astype(np.int8)} for i, a in enumerate(self.possible_agents)},
        )

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return self._pack(*self._rust.reset(seed))

    def step(self, actions):
        a = np.array([int(actions[x]) for x in self.possible_agents], dtype=np.int64)
        obs, masks, rewards, term, trunc, final_obs, episodes = self._rust.step(a)
        done = bool(term[0] or trunc[0])
        if done:
            obs = final_obs
        observations, infos = self._pack(obs, masks)
        rew = {x: float(rewards[i]) for i, x in enumerate(self.possible_agents)}
        terms = {x: bool(term[i]) for i, x in enumerate(self.possible_agents)}
        truncs = {x: bool(trunc[i] and not term[i]) for i, x in enumerate(self.possible_agents)}
        if done:
            for x in self.possible_agents:
                infos[x]["episode"] = episodes[0]
            self.agents = []
        return observations, rew, terms, truncs, infos
