"""Environment interfaces over the Rust `VecEnv` (the base install: Gymnasium, PettingZoo, numpy).

- `HerdingEnv`: a Gymnasium env, one learned herder beside a heuristic AA; registered as
  `gymnasium.make("corral/Herding-v0", ...)` when `corral` is imported.
- `HerdingParallelEnv` (or `parallel_env(...)`): a PettingZoo parallel env, both herders
  learned (for RLlib and other multi-agent trainers).
- `Sb3VecEnv`: the stable-baselines3 `VecEnv` (2 rows per world in self-play), in
  `corral.sb3` and importable from here; it needs the `[train]` extra, so it is only
  imported when asked for.

Every env instance has its own spaces (seeding one never moves another's sampler). The
two user-facing envs end an episode for good: `step` after termination or truncation
raises `gymnasium.error.ResetNeeded` until `reset()` (the Rust `VecEnv` underneath resets
a finished world itself; `Sb3VecEnv` keeps that, as SB3 expects).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from pettingzoo import ParallelEnv

from ._corral import N_ACTIONS, OBS_DIM, VecEnv

ENV_ID = "corral/Herding-v0"


def observation_space() -> spaces.Box:
    """A new observation space (`corral-obs-v1`: OBS_DIM float32); never shared between envs."""
    return spaces.Box(low=-np.inf, high=np.inf, shape=(OBS_DIM,), dtype=np.float32)


def action_space() -> spaces.Discrete:
    """A new action space (0 = no target, k = TA k); never shared between envs."""
    return spaces.Discrete(N_ACTIONS)


def _condition_list(conditions) -> list[str]:
    # One source given as a string ("C", "random:100:5") is a list of one, not of characters.
    return [conditions] if isinstance(conditions, str) else list(conditions)


def _check_render_mode(env, render_mode) -> None:
    if render_mode is not None:
        raise ValueError(f"{type(env).__name__} does not render (render_mode={render_mode!r}); the web client shows trials")


class HerdingEnv(gym.Env):
    """One learned herder beside a heuristic AA (HS-DRL's set-up), as a Gymnasium env.

    `info["action_mask"]` holds the allowed actions (int8, Gymnasium's convention);
    `action_masks()` the current ones as booleans (sb3-contrib's). The step that ends an
    episode puts the episode's summary under `info["episode"]`; the next `step` raises
    `ResetNeeded` until `reset()` starts a new episode.
    """

    metadata = {"render_modes": []}

    def __init__(self, conditions=("C",), partner: str = "sca", time_limit_s: float = 300.0, seed: int = 0, render_mode=None):
        _check_render_mode(self, render_mode)
        self.render_mode = None
        self.observation_space = observation_space()
        self.action_space = action_space()
        self._args = dict(conditions=_condition_list(conditions), time_limit_s=time_limit_s, partner=partner)
        self._rust = VecEnv("hs", 1, seed=seed, **self._args)
        self._mask = np.ones(N_ACTIONS, dtype=bool)
        self._needs_reset = True
        self._ended = False

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        obs, masks = self._rust.reset(seed)
        self._mask = masks[0]
        self._needs_reset = self._ended = False
        return obs[0], {"action_mask": self._mask.astype(np.int8)}

    def step(self, action):
        if self._needs_reset:
            if self._ended:
                raise ResetNeeded("HerdingEnv.step() after the episode ended (terminated or truncated): call reset() to start the next one")
            raise ResetNeeded("HerdingEnv.step() before reset(): call reset() first")
        obs, masks, rewards, term, trunc, final_obs, episodes = self._rust.step(np.array([int(action)], dtype=np.int64))
        info: dict[str, Any] = {}
        if term[0] or trunc[0]:
            # The Rust world has already started the next episode; it stays unseen until reset().
            info["episode"] = episodes[0]
            obs = final_obs
            self._needs_reset = self._ended = True
        self._mask = masks[0]
        info["action_mask"] = self._mask.astype(np.int8)
        return obs[0], float(rewards[0]), bool(term[0]), bool(trunc[0] and not term[0]), info

    def action_masks(self) -> np.ndarray:
        return self._mask


class HerdingParallelEnv(ParallelEnv):
    """Both herders learned (SP-DRL's set-up), as a PettingZoo parallel env.

    Both agents end together (they share the world); after that `agents` is empty and
    `step` raises `ResetNeeded` until `reset()`.
    """

    metadata = {"name": "corral_herding_v1", "render_modes": []}

    def __init__(self, conditions=("C",), time_limit_s: float = 300.0, seed: int = 0, render_mode=None):
        _check_render_mode(self, render_mode)
        self.render_mode = None
        self.possible_agents = ["herder_0", "herder_1"]
        self.agents = []
        # One space per agent and per env, the same object on every call (PettingZoo's seeding contract).
        self.observation_spaces = {a: observation_space() for a in self.possible_agents}
        self.action_spaces = {a: action_space() for a in self.possible_agents}
        self._rust = VecEnv("sp", 1, _condition_list(conditions), seed=seed, time_limit_s=time_limit_s)
        self._ended = False

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def _pack(self, obs, masks):
        return (
            {a: obs[i] for i, a in enumerate(self.possible_agents)},
            # PettingZoo's convention: an int8 mask under info["action_mask"].
            {a: {"action_mask": masks[i].astype(np.int8)} for i, a in enumerate(self.possible_agents)},
        )

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        self._ended = False
        return self._pack(*self._rust.reset(seed))

    def step(self, actions):
        if not self.agents:
            if self._ended:
                raise ResetNeeded("HerdingParallelEnv.step() after the episode ended (every agent terminated or truncated): call reset() to start the next one")
            raise ResetNeeded("HerdingParallelEnv.step() before reset(): call reset() first")
        missing = [x for x in self.possible_agents if x not in actions]
        if missing:
            raise ValueError(f"no action for {', '.join(missing)}: both herders act every step")
        a = np.array([int(actions[x]) for x in self.possible_agents], dtype=np.int64)
        obs, masks, rewards, term, trunc, final_obs, episodes = self._rust.step(a)
        done = bool(term[0] or trunc[0])
        if done:
            # The Rust world has already started the next episode; it stays unseen until reset().
            obs = final_obs
        observations, infos = self._pack(obs, masks)
        rew = {x: float(rewards[i]) for i, x in enumerate(self.possible_agents)}
        terms = {x: bool(term[i]) for i, x in enumerate(self.possible_agents)}
        truncs = {x: bool(trunc[i] and not term[i]) for i, x in enumerate(self.possible_agents)}
        if done:
            for x in self.possible_agents:
                infos[x]["episode"] = episodes[0]
            self.agents = []
            self._ended = True
        return observations, rew, terms, truncs, infos


def parallel_env(**kwargs) -> HerdingParallelEnv:
    """PettingZoo's constructor convention (`module.parallel_env(...)`)."""
    return HerdingParallelEnv(**kwargs)


def __getattr__(name: str):
    # `from corral.envs import Sb3VecEnv` keeps working without importing SB3 (and torch)
    # for everyone who only wants the Gymnasium/PettingZoo envs.
    if name == "Sb3VecEnv":
        from .sb3 import Sb3VecEnv

        return Sb3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
