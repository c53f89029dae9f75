"""The Rust `VecEnv` as a stable-baselines3 `VecEnv` (needs the `[train]` extra).

Training's, not `corral.envs`': the Gymnasium and PettingZoo environments import without
stable-baselines3 or torch, and `corral.envs` imports nothing of `corral.train`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _Sb3VecEnv

from .._corral import N_ACTIONS, VecEnv
from ..envs import action_space, observation_space


class Sb3VecEnv(_Sb3VecEnv):
    """The Rust vectorised environment as an SB3 `VecEnv` whose rows are the learned agents
    (2 per world in self-play: one shared policy drives both herders), with `action_masks`
    for sb3-contrib's MaskablePPO.

    Unlike `HerdingEnv` and `HerdingParallelEnv` it resets a world itself when its episode
    ends (SB3's convention; training depends on it): the step that ends an episode returns
    the next episode's first observation, the last one under `infos[i]["terminal_observation"]`.
    """

    def __init__(self, mode: str, n_worlds: int, conditions=("C",), seed: int = 0, time_limit_s: float = 300.0, partner: str = "sca"):
        self.rust = VecEnv(mode, n_worlds, list(conditions), seed=seed, time_limit_s=time_limit_s, partner=partner)
        self.render_mode = None
        super().__init__(self.rust.n_agents, observation_space(), action_space())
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
