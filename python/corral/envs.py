"""Environment interfaces over the Rust `VecEnv` (the base install: Gymnasium, PettingZoo, numpy).

- `HerdingEnv`: a Gymnasium env, one learned herder beside a heuristic AA; registered as
  `gymnasium.make("corral/Herding-v0", ...)` when `corral` is imported.
- `HerdingParallelEnv` (or `parallel_env(...)`): a PettingZoo parallel env, both herders
  learned (for RLlib and other multi-agent trainers).
- The stable-baselines3 `VecEnv` (2 rows per world in self-play) is training's:
  `corral.train.sb3.Sb3VecEnv` (the `[train]` extra). This module imports nothing of
  `corral.train` (python/.importlinter).

The v2 problem (`corral-obs-v2`, decisions at events, reward in time; the Rust
`EventVecEnv` with one world underneath):

- `EventHerdingEnv`: one learned herder beside a heuristic AA, as a Gymnasium env;
  `gymnasium.make("corral/HerdingEvents-v0", ...)`.
- `EventHerdingParallelEnv` (or `parallel_env_v2(...)`): self-play, as a PettingZoo
  parallel env where one herder decides per step (`info["deciding"]`).

Every step's `info` carries `action_mask` and `dt_s`, and a deciding agent's reward and
`dt_s` are those of its own transition: everything since its previous decision.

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

from ._corral import LAYOUT_VERSION_V2, N_ACTIONS, OBS_DIM, OBS_DIM_V2, EventVecEnv, VecEnv, layout

ENV_ID = "corral/Herding-v0"
#: The v2 problem's Gymnasium id (`EventHerdingEnv`); kept in step with `corral/__init__.py`.
ENV_ID_V2 = "corral/HerdingEvents-v0"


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


# ---------------------------------------------------------------- v2: decisions at events


def observation_space_v2() -> spaces.Box:
    """A new observation space (`corral-obs-v2`: OBS_DIM_V2 float32); never shared between envs."""
    return spaces.Box(low=-np.inf, high=np.inf, shape=(OBS_DIM_V2,), dtype=np.float32)


def _slot_columns() -> tuple[np.ndarray, np.ndarray]:
    # Where each TA slot's `present` and `done` features sit in a v2 observation.
    f = layout(LAYOUT_VERSION_V2)["features"]
    slots = range(1, N_ACTIONS)
    return np.array([f.index(f"slot{k}.present") for k in slots]), np.array([f.index(f"slot{k}.done") for k in slots])


_PRESENT, _DONE = _slot_columns()


def mask_v2(obs: np.ndarray) -> np.ndarray:
    """The v2 action mask of an observation (the env's rule): every slot holding a TA
    still to herd; "none" (0) only when no TA is left. For the last observation of an
    episode, which the Rust env reports without a mask."""
    open_ = (obs[..., _PRESENT] > 0.5) & (obs[..., _DONE] < 0.5)
    return np.concatenate([~open_.any(axis=-1, keepdims=True), open_], axis=-1)


class EventHerdingEnv(gym.Env):
    """The v2 problem with one learned herder beside a heuristic AA (HS-DRL v2), as a
    Gymnasium env over `EventVecEnv` (one world).

    One step = from one decision of the learned herder to its next (an event: no target,
    an escape, the periodic "keep or switch" check, every `decision_period_s`: 2 s unless
    told) or to the episode's end; the reward is
    everything the team earned meanwhile (-1/60 per simulated second and the shaping),
    `info["dt_s"]` the simulated seconds it covered (discount with `gamma ** dt_s`),
    `info["action_mask"]` the allowed actions (int8). The step that ends an episode
    returns its last observation and `info["episode"]`; the next `step` raises
    `ResetNeeded` until `reset()`.
    """

    metadata = {"render_modes": []}

    def __init__(self, conditions=("C",), partner: str = "sca", time_limit_s: float = 300.0, seed: int = 0, render_mode=None,
                 decision_period_s: float = 2.0):
        _check_render_mode(self, render_mode)
        self.render_mode = None
        self.observation_space = observation_space_v2()
        self.action_space = action_space()
        self._args = dict(conditions=_condition_list(conditions), time_limit_s=time_limit_s, partner=partner, decision_period_s=decision_period_s)
        self._rust = EventVecEnv("hs", 1, seed=seed, **self._args)
        self._mask = np.ones(N_ACTIONS, dtype=bool)
        self._needs_reset = True
        self._ended = False

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        d = self._rust.reset(seed)
        # One learned herder: it decides at every step of the Rust env.
        assert d["deciding"][0], "the learned herder decides at the start"
        self._mask = d["masks"][0]
        self._needs_reset = self._ended = False
        return d["obs"][0], {"action_mask": self._mask.astype(np.int8), "dt_s": 0.0}

    def step(self, action):
        if self._needs_reset:
            if self._ended:
                raise ResetNeeded("EventHerdingEnv.step() after the episode ended (terminated or truncated): call reset() to start the next one")
            raise ResetNeeded("EventHerdingEnv.step() before reset(): call reset() first")
        d = self._rust.step(np.array([int(action)], dtype=np.int64))
        term, trunc = bool(d["terminated"][0]), bool(d["truncated"][0])
        info: dict[str, Any] = {"dt_s": float(d["dt_s"][0])}
        if term or trunc:
            # The Rust world has already started the next episode; it stays unseen until reset().
            info["episode"] = d["episodes"][0]
            obs = d["final_obs"][0]
            self._mask = mask_v2(obs)
            self._needs_reset = self._ended = True
        else:
            obs = d["obs"][0]
            self._mask = d["masks"][0]
        info["action_mask"] = self._mask.astype(np.int8)
        return obs, float(d["rewards"][0]), term, trunc and not term, info

    def action_masks(self) -> np.ndarray:
        return self._mask

    def teacher_action(self, teacher: str = "sca") -> int:
        """The teacher's ("sca" or "plan") choice on the scene the herder decides on now."""
        return int(self._rust.teacher_actions(teacher)[0])


class EventHerdingParallelEnv(ParallelEnv):
    """The v2 problem in self-play (SP-DRL v2), as a PettingZoo parallel env over
    `EventVecEnv` (one world): `herder_0` and `herder_1`, one policy each or one shared.

    The herders decide at their own events (no target, an escape, the "keep or switch"
    check every `decision_period_s`: 2 s unless told), so a step asks one of them: the one with
    `info["deciding"]` True (the Rust env plays a tick herder by herder in slot order, so
    never both at once; two in one tick are asked in two steps, the second of 0 s). Both
    agents stay in `agents`, `observations` and `infos` until the episode ends (PettingZoo's
    parallel API: every live agent observed every step); a waiting herder's observation is
    the one of its last decision and its action is ignored (it may be left out). Its
    reward is 0 until its own next decision: a deciding agent's `reward` and
    `info["dt_s"]` sum everything since its previous decision (that transition's
    reward and simulated seconds, discount `gamma ** dt_s`), and at the end every agent
    gets its remainder. Both agents end together; after that `agents` is empty and `step`
    raises `ResetNeeded` until `reset()`.
    """

    metadata = {"name": "corral_herding_events_v0", "render_modes": []}

    def __init__(self, conditions=("C",), time_limit_s: float = 300.0, seed: int = 0, render_mode=None,
                 decision_period_s: float = 2.0):
        _check_render_mode(self, render_mode)
        self.render_mode = None
        self.possible_agents = ["herder_0", "herder_1"]
        self.agents = []
        self.observation_spaces = {a: observation_space_v2() for a in self.possible_agents}
        self.action_spaces = {a: action_space() for a in self.possible_agents}
        self._rust = EventVecEnv("sp", 1, _condition_list(conditions), seed=seed, time_limit_s=time_limit_s,
                                 decision_period_s=decision_period_s)
        self._deciding = np.zeros(2, dtype=bool)
        # Per agent: reward and simulated seconds since its previous decision.
        self._reward = np.zeros(2)
        self._dt = np.zeros(2)
        self._ended = False

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def reset(self, seed=None, options=None):
        d = self._rust.reset(seed)
        self.agents = list(self.possible_agents)
        self._ended = False
        self._deciding = d["deciding"].copy()
        self._reward[:] = 0.0
        self._dt[:] = 0.0
        obs = {a: d["obs"][i] for i, a in enumerate(self.possible_agents)}
        infos = {a: {"action_mask": d["masks"][i].astype(np.int8), "deciding": bool(self._deciding[i]), "dt_s": 0.0}
                 for i, a in enumerate(self.possible_agents)}
        return obs, infos

    def step(self, actions):
        if not self.agents:
            if self._ended:
                raise ResetNeeded("EventHerdingParallelEnv.step() after the episode ended (every agent terminated or truncated): call reset() to start the next one")
            raise ResetNeeded("EventHerdingParallelEnv.step() before reset(): call reset() first")
        a = np.zeros(2, dtype=np.int64)
        for i, x in enumerate(self.possible_agents):
            if self._deciding[i]:
                if x not in actions:
                    raise ValueError(f"no action for {x}: it decides this step")
                a[i] = int(actions[x])
        d = self._rust.step(a)
        self._reward += d["rewards"]
        self._dt += d["dt_s"]
        done = bool(d["terminated"][0] or d["truncated"][0])
        if done:
            obs_rows = d["final_obs"]
            masks = mask_v2(obs_rows)
            closes = np.ones(2, dtype=bool)
            self._deciding = np.zeros(2, dtype=bool)
        else:
            obs_rows, masks = d["obs"], d["masks"]
            closes = self._deciding = d["deciding"].copy()
        obs, rew, infos = {}, {}, {}
        for i, x in enumerate(self.possible_agents):
            obs[x] = obs_rows[i]
            rew[x] = float(self._reward[i]) if closes[i] else 0.0
            infos[x] = {"action_mask": masks[i].astype(np.int8), "deciding": bool(self._deciding[i]),
                        "dt_s": float(self._dt[i]) if closes[i] else 0.0}
            if closes[i]:
                self._reward[i] = self._dt[i] = 0.0
        terms = {x: bool(d["terminated"][i]) for i, x in enumerate(self.possible_agents)}
        truncs = {x: bool(d["truncated"][i] and not d["terminated"][i]) for i, x in enumerate(self.possible_agents)}
        if done:
            for x in self.possible_agents:
                infos[x]["episode"] = d["episodes"][0]
            self.agents = []
            self._ended = True
        return obs, rew, terms, truncs, infos

    def teacher_actions(self, teacher: str = "sca") -> dict:
        """The teacher's ("sca" or "plan") choice for the deciding herder, on its scene."""
        t = self._rust.teacher_actions(teacher)
        return {x: int(t[i]) for i, x in enumerate(self.possible_agents) if self._deciding[i]}


def parallel_env_v2(**kwargs) -> EventHerdingParallelEnv:
    """`parallel_env` for the v2 problem (`EventHerdingParallelEnv`)."""
    return EventHerdingParallelEnv(**kwargs)

