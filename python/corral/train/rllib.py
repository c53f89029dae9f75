"""Training on Ray RLlib (the `[rllib]` extra, with `[train]`): the same environment, PPO
with the action mask, env runners on one machine or across a Ray cluster.

    python -m corral.train rllib --layout v2 --mode sp --num-env-runners 4 --steps 2000000 --out runs/sp-rllib
    python -m corral.train rllib --mode sp ...     # the v1 problem (a decision every 0.25 s)

- `HerdingMultiAgentEnv`: an RLlib `MultiAgentEnv` over the PettingZoo env (`sp`: both
  herders, one shared policy) or the Gymnasium env (`hs`: one learned herder beside SCA)
  of the chosen layout: v2 (`EventHerdingParallelEnv` / `EventHerdingEnv`: decisions at
  events; only the herder whose decision is due observes and acts in a step, its reward
  and `info["dt_s"]` those of its transition since its previous decision) or v1
  (`HerdingParallelEnv` / `HerdingEnv`). Each agent's observation is a dict,
  `observations` (the env's own observation, whatever its layout and size) and
  `action_mask` (float32 0/1, from `info["action_mask"]`), as RLlib's action-masking
  modules expect.
- `PerSecondGAE` / `PerSecondPPOTorchLearner` (v2): RLlib's GAE with the discount of each
  transition `gamma ** dt_s` (gamma per simulated second, dt_s from the episode's infos),
  as `dagger` does; lambda stays per decision.
- `MaskedPPOTorchRLModule`: RLlib's default PPO module (MLP actor and critic) on
  `observations`, with the masked actions' logits set to the float minimum, for sampling
  and in the loss; the value function ignores the mask.
- `export_onnx`: the actor (encoder + pi head) to ONNX exactly like `corral.export` does
  for SB3 (input `obs` float32 [batch, OBS_DIM], output unmasked `logits`, opset 18,
  dynamic batch, the card beside it), so the server loads it like any other model; checked
  torch = onnxruntime = tract (masked argmax outside the network).

Ray: with `RAY_ADDRESS` set, training joins that cluster and spreads its env runners over
its nodes (each node needs the corral package installed); otherwise it starts a local
instance with one CPU per env runner plus one for the learner (docs/training.md, "Scaling out with Ray RLlib").
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import ray
import torch
from gymnasium import spaces
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.connectors.common.numpy_to_tensor import NumpyToTensor
from ray.rllib.connectors.learner import GeneralAdvantageEstimation
from ray.rllib.core.columns import Columns
from ray.rllib.core.models.base import ACTOR, ENCODER_OUT
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_AGENT_STEPS_SAMPLED_LIFETIME, NUM_ENV_STEPS_SAMPLED_LIFETIME
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.postprocessing.zero_padding import unpad_data_if_necessary
from ray.rllib.utils.torch_utils import FLOAT_MIN
from tqdm import tqdm

from .. import export as onnx_export
from .._corral import DECISION_PERIOD_S, LAYOUT_VERSION_V2, OBS_DIM, OBS_DIM_V2, check_decision_period, layout
from ..envs import EventHerdingEnv, EventHerdingParallelEnv, HerdingEnv, HerdingParallelEnv
from .options import ppo_options
from .runs import chosen_weights, state_period

#: The one policy every learned herder of a world maps to (self-play shares it).
POLICY_ID = "herder"
MODES = ("hs", "sp")
#: v1: a decision every 0.25 s (corral-obs-v1); v2: decisions at events (corral-obs-v2).
LAYOUTS = ("v1", "v2")


class HerdingMultiAgentEnv(MultiAgentEnv):
    """Corral's environment as an RLlib `MultiAgentEnv`.

    `config`: `mode` ("sp": both herders learned, the PettingZoo env; "hs": one learned
    herder beside `partner`, the Gymnasium env), `layout` ("v1", the default, or "v2"),
    `conditions`, `time_limit_s`, `partner`, `seed`, and for v2 `decision_period_s` (the
    "keep or switch" check, 2 s unless told). Under RLlib `config` is an
    `EnvContext`: each env (env runner `worker_index`, sub-env `vector_index`) gets its
    own seed from `seed`, so no two draw the same starts.

    v2 in self-play: a step's observations (and rewards, infos) are those of the herder
    whose decision is due (one per step), so each herder's RLlib episode holds its own
    transitions, from one of its decisions to its next, reward and `info["dt_s"]` summed
    in between (the env does the sums). At the end both herders get their last
    observation and their remainder.
    """

    def __init__(self, config: dict | None = None):
        super().__init__()
        config = config or {}
        self.mode = config.get("mode", "sp")
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}: sp or hs")
        self.layout = config.get("layout", "v1")
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}: v1 or v2")
        v2 = self.layout == "v2"
        worker = int(getattr(config, "worker_index", 0))
        vector = int(getattr(config, "vector_index", 0))
        seed = int(config.get("seed", 0)) + 100_003 * worker + 1_009 * vector
        conditions = config.get("conditions", ("C",))
        time_limit_s = float(config.get("time_limit_s", 300.0))
        given = config.get("decision_period_s")
        if given is not None and not v2:
            raise ValueError("decision_period_s is the v2 layout's (decisions at events); v1 decides every 0.25 s")
        period = {} if given is None else {"decision_period_s": float(given)}
        if self.mode == "sp":
            self.env = (EventHerdingParallelEnv if v2 else HerdingParallelEnv)(conditions=conditions, time_limit_s=time_limit_s, seed=seed, **period)
            self.possible_agents = list(self.env.possible_agents)
            inner_obs = {a: self.env.observation_space(a) for a in self.possible_agents}
            inner_act = {a: self.env.action_space(a) for a in self.possible_agents}
        else:
            self.env = (EventHerdingEnv if v2 else HerdingEnv)(conditions=conditions, partner=config.get("partner", "sca"), time_limit_s=time_limit_s, seed=seed, **period)
            self.possible_agents = ["herder_0"]
            inner_obs = {"herder_0": self.env.observation_space}
            inner_act = {"herder_0": self.env.action_space}
        self.agents = []
        # v2 self-play: who has observed in this episode (only they get a last step).
        self._seen: set = set()
        self.observation_spaces = {
            a: spaces.Dict({"observations": inner_obs[a], "action_mask": spaces.Box(0.0, 1.0, shape=(inner_act[a].n,), dtype=np.float32)})
            for a in self.possible_agents
        }
        self.action_spaces = dict(inner_act)

    @staticmethod
    def _pack(obs, info) -> tuple[dict, dict]:
        info = dict(info)
        mask = np.asarray(info.pop("action_mask"), dtype=np.float32)
        return {"observations": obs, "action_mask": mask}, info

    def reset(self, *, seed=None, options=None):
        self.agents = list(self.possible_agents)
        if self.mode == "sp":
            obs, infos = self.env.reset(seed=seed, options=options)
            acting = [a for a in self.agents if self._acts(infos[a])]
            self._seen = set(acting)
            packed = {a: self._pack(obs[a], infos[a]) for a in acting}
        else:
            obs, info = self.env.reset(seed=seed, options=options)
            packed = {"herder_0": self._pack(obs, info)}
        return {a: p[0] for a, p in packed.items()}, {a: p[1] for a, p in packed.items()}

    def _acts(self, info) -> bool:
        # v1: every herder acts every step; v2: the one whose decision is due.
        return self.layout == "v1" or info["deciding"]

    def step(self, action_dict):
        if self.mode == "sp":
            obs, rew, terms, truncs, infos = self.env.step(action_dict)
            if self.layout == "v2":
                ended = not self.env.agents
                keep = [a for a in self.possible_agents if (a in self._seen if ended else infos[a]["deciding"])]
                # A herder's first observation starts its episode: nothing to reward yet.
                rew = {a: rew[a] for a in keep if a in self._seen}
                self._seen.update(keep)
                obs = {a: obs[a] for a in keep}
                terms = {a: terms[a] for a in keep}
                truncs = {a: truncs[a] for a in keep}
        else:
            o, r, te, tr, i = self.env.step(action_dict["herder_0"])
            obs, rew, terms, truncs, infos = {"herder_0": o}, {"herder_0": r}, {"herder_0": te}, {"herder_0": tr}, {"herder_0": i}
        packed = {a: self._pack(obs[a], infos[a]) for a in obs}
        terms["__all__"] = bool(terms) and all(terms.values())
        truncs["__all__"] = bool(truncs) and all(truncs[a] or terms[a] for a in truncs) and not terms["__all__"]
        if terms["__all__"] or truncs["__all__"]:
            self.agents = []
        return {a: p[0] for a, p in packed.items()}, rew, terms, truncs, {a: p[1] for a, p in packed.items()}


class MaskedPPOTorchRLModule(DefaultPPOTorchRLModule):
    """RLlib's default PPO torch module on `obs["observations"]`, the logits of actions
    that `obs["action_mask"]` forbids pushed to the float minimum (sampling, the PPO loss
    and inference alike). The networks see only the observation: the exported ONNX maps
    `obs` to unmasked logits, and the mask is applied outside, as for every model."""

    def __init__(self, *, observation_space=None, action_space=None, **kwargs):
        if not isinstance(observation_space, spaces.Dict) or set(observation_space.spaces) != {"observations", "action_mask"}:
            raise ValueError(f"MaskedPPOTorchRLModule needs a Dict(observations, action_mask) observation space, got {observation_space}")
        self.observation_space_with_mask = observation_space
        super().__init__(observation_space=observation_space["observations"], action_space=action_space, **kwargs)

    def setup(self):
        super().setup()
        # The networks are built for the bare observation; the module's space is the env's.
        self.observation_space = self.observation_space_with_mask

    @staticmethod
    def _split(batch: dict) -> tuple[Any, dict]:
        obs = batch[Columns.OBS]
        if isinstance(obs, dict):
            batch = dict(batch)
            batch[Columns.OBS] = obs["observations"]
            batch["action_mask"] = obs["action_mask"]
        return batch["action_mask"], batch

    @staticmethod
    def _mask(out: dict, mask) -> dict:
        out[Columns.ACTION_DIST_INPUTS] = out[Columns.ACTION_DIST_INPUTS] + torch.clamp(torch.log(mask), min=FLOAT_MIN)
        return out

    def _forward(self, batch, **kwargs):
        mask, batch = self._split(batch)
        return self._mask(super()._forward(batch, **kwargs), mask)

    def _forward_train(self, batch, **kwargs):
        mask, batch = self._split(batch)
        return self._mask(super()._forward_train(batch, **kwargs), mask)

    def compute_values(self, batch, embeddings=None):
        _, batch = self._split(batch)
        return super().compute_values(batch, embeddings)


class ActorLogits(torch.nn.Module):
    """The actor of a (Masked)PPO RLlib module: observation -> unmasked action logits."""

    def __init__(self, module):
        super().__init__()
        self.encoder = getattr(module.encoder, "actor_encoder", None) or module.encoder
        self.pi = module.pi

    def forward(self, obs):
        emb = self.encoder({Columns.OBS: obs})[ENCODER_OUT]
        if isinstance(emb, dict):  # a shared actor-critic encoder
            emb = emb[ACTOR]
        return self.pi(emb)


class HerdingMetrics(RLlibCallback):
    """Per finished episode: contained (0/1) and its simulated duration, into the env
    runners' metrics (`herding_success_rate`, `herding_duration_s`)."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs):
        infos = episode.get_infos(-1)
        summary = next((i["episode"] for i in infos.values() if isinstance(i, dict) and "episode" in i), None)
        if summary is not None and metrics_logger is not None:
            metrics_logger.log_value("herding_success_rate", float(summary["contained"]), reduce="mean", window=100)
            metrics_logger.log_value("herding_duration_s", float(summary["duration_s"]), reduce="mean", window=100)


def per_second_value_targets(values, rewards, terminateds, truncateds, discounts, lambda_: float) -> np.ndarray:
    """RLlib's `compute_value_targets` (GAE, the same conventions: a terminal step has no
    bootstrap, a terminal or truncated step stops the recursion) with a discount per
    timestep, `discounts[t] = gamma ** dt_s[t]`, instead of one gamma:
    delta_t = r_t + g_t V(s_t+1) - V(s_t), A_t = delta_t + g_t lambda A_t+1 (as
    `dagger.advantages`). Returns the value targets A + V."""
    non_terminal = 1.0 - terminateds
    propagate = non_terminal * (1.0 - truncateds)
    next_values = np.append(values[1:], 0.0)
    deltas = rewards + discounts * non_terminal * next_values - values
    advantages = np.zeros_like(rewards, dtype=np.float32)
    running = 0.0
    for t in reversed(range(deltas.shape[0])):
        running = deltas[t] + discounts[t] * lambda_ * propagate[t] * running
        advantages[t] = running
    return (advantages + values).astype(np.float32)


def episode_dt_s(episode) -> np.ndarray:
    """Simulated seconds of each timestep of a (single-agent, elongated by one artificial
    step) episode chunk: the `dt_s` in the info that came with the observation after the
    step's action; 0 for the artificial last step (masked out of the loss)."""
    infos = episode.get_infos()
    n = len(episode)
    dts = []
    for t in range(n - 1):
        info = infos[t + 1]
        if not isinstance(info, dict) or "dt_s" not in info:
            raise KeyError(f"timestep {t} of episode {episode.id_} has no info['dt_s']: PerSecondGAE needs the v2 env (corral.envs.EventHerding*)")
        dts.append(float(info["dt_s"]))
    return np.asarray(dts + [0.0], dtype=np.float32)


class PerSecondGAE(GeneralAdvantageEstimation):
    """RLlib's GAE learner connector with a discount per simulated second: transition t,
    which covered `dt_s[t]` seconds (from the episode's infos), is discounted by
    `gamma ** dt_s[t]`; lambda stays per decision. Otherwise as the parent (the value
    forward pass on the batch, advantages standardised per module, tensors back into
    the batch); recurrent modules are not supported."""

    def __call__(self, *, rl_module, episodes, batch, **kwargs):
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        vf_preds = rl_module.foreach_module(
            func=lambda mid, module: module.compute_values(batch[mid]) if mid in batch and isinstance(module, ValueFunctionAPI) else None,
            return_dict=True,
        )
        device = None
        for module_id, preds in vf_preds.items():
            if preds is None:
                continue
            module = rl_module[module_id]
            if module.is_stateful():
                raise NotImplementedError("PerSecondGAE: stateful (recurrent) modules are not supported")
            device = preds.device
            mine = [e for e in sa_episodes if e.module_id in (None, module_id)]
            lens = [len(e) for e in mine]
            values = unpad_data_if_necessary(lens, convert_to_numpy(preds))
            mb = batch[module_id]
            discounts = self.gamma ** np.concatenate([episode_dt_s(e) for e in mine])
            targets = per_second_value_targets(
                values,
                unpad_data_if_necessary(lens, convert_to_numpy(mb[Columns.REWARDS])),
                unpad_data_if_necessary(lens, convert_to_numpy(mb[Columns.TERMINATEDS])),
                unpad_data_if_necessary(lens, convert_to_numpy(mb[Columns.TRUNCATEDS])),
                discounts,
                self.lambda_,
            )
            assert targets.shape[0] == sum(lens) == discounts.shape[0]
            adv = targets - values
            mb[Postprocessing.ADVANTAGES] = (adv - adv.mean()) / max(1e-4, adv.std())
            mb[Postprocessing.VALUE_TARGETS] = targets
        if self._numpy_to_tensor_connector is None:
            self._numpy_to_tensor_connector = NumpyToTensor(as_learner_connector=True, device=device)
        tensors = self._numpy_to_tensor_connector(
            rl_module=rl_module,
            batch={
                mid: {k: mb[k] for k in (Postprocessing.ADVANTAGES, Postprocessing.VALUE_TARGETS)}
                for mid, mb in batch.items()
                if vf_preds.get(mid) is not None
            },
            episodes=episodes,
        )
        for mid, mb in tensors.items():
            batch[mid].update(mb)
        return batch


class PerSecondPPOTorchLearner(PPOTorchLearner):
    """RLlib's PPO torch learner with `PerSecondGAE` in place of its GAE connector
    (`config.gamma` is then per simulated second)."""

    def build(self) -> None:
        super().build()
        if self._learner_connector is not None and self.config.add_default_connectors_to_learner_pipeline:
            self._learner_connector.remove(GeneralAdvantageEstimation)
            self._learner_connector.append(PerSecondGAE(gamma=self.config.gamma, lambda_=self.config.lambda_))


def model_config(hidden=(128, 128)) -> dict:
    """The same network as the SB3 path: MLP 2x128 tanh, separate actor and critic."""
    return {"fcnet_hiddens": list(hidden), "fcnet_activation": "tanh", "vf_share_layers": False, "head_fcnet_hiddens": []}


def default_gamma(layout: str) -> float:
    """v1: 0.995 per 0.25 s step (the SB3 path's); v2: 0.99 per simulated second (dagger's)."""
    return 0.99 if layout == "v2" else 0.995


def ppo_config(
    mode: str,
    *,
    layout: str = "v1",
    num_env_runners: int = 2,
    envs_per_runner: int = 1,
    conditions=("random:50000:0",),
    time_limit_s: float = 300.0,
    seed: int = 0,
    train_batch: int = 4096,
    minibatch: int = 512,
    epochs: int = 5,
    lr: float = 3e-4,
    gamma: float | None = None,
    entropy: float = 0.01,
    clip: float = 0.2,
    hidden=(128, 128),
    decision_period_s: float | None = None,
) -> PPOConfig:
    """RLlib's PPO on the new API stack: every agent maps to the one policy `herder`.
    `layout` v2: the event env (its keep-or-switch check every `decision_period_s`, 2 s
    unless told) and `PerSecondPPOTorchLearner` (`gamma` per simulated second); v1: the
    0.25 s env and RLlib's own PPO learner (`gamma` per step)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: sp or hs")
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}: v1 or v2")
    if decision_period_s is not None and layout != "v2":
        raise ValueError("decision_period_s is the v2 layout's (decisions at events); v1 decides every 0.25 s")
    period = {} if decision_period_s is None else {"decision_period_s": check_decision_period(float(decision_period_s))}
    gamma = default_gamma(layout) if gamma is None else gamma
    learner = {"learner_class": PerSecondPPOTorchLearner} if layout == "v2" else {}
    return (
        PPOConfig()
        .environment(
            HerdingMultiAgentEnv,
            env_config={"mode": mode, "layout": layout, "conditions": list(conditions), "time_limit_s": time_limit_s, "seed": seed, "partner": "sca", **period},
        )
        .framework("torch")
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=envs_per_runner,
            num_cpus_per_env_runner=1,
            rollout_fragment_length="auto",
        )
        .learners(num_learners=0, **learner)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=lambda agent_id, episode, **kw: POLICY_ID)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={POLICY_ID: RLModuleSpec(module_class=MaskedPPOTorchRLModule, model_config=model_config(hidden))}
            )
        )
        .training(
            train_batch_size_per_learner=train_batch,
            minibatch_size=min(minibatch, train_batch),
            num_epochs=epochs,
            lr=lr,
            gamma=gamma,
            lambda_=0.95,
            entropy_coeff=entropy,
            clip_param=clip,
        )
        .callbacks(HerdingMetrics)
        .debugging(seed=seed)
    )


def init_ray(num_cpus: int | None = None, address: str | None = None, object_store_mb: int | None = None, temp_dir: str | None = None) -> bool:
    """Joins the cluster at `address` / `RAY_ADDRESS`, or starts a local instance of
    `num_cpus` CPUs (no dashboard, a 200 MB object store unless told). A no-op when Ray
    is already initialised; returns whether it connected (the caller then shuts it down)."""
    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS")
    # Env runners import corral: a local instance's workers inherit the driver's
    # environment (PYTHONPATH included); on a cluster every node needs the package installed.
    # One torch/BLAS thread per worker: each env runner is one CPU.
    runtime_env = {"env_vars": {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}}
    if address:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    else:
        kwargs = {"_temp_dir": temp_dir} if temp_dir else {}
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            object_store_memory=(object_store_mb or 200) * 1024 * 1024,
            runtime_env=runtime_env,
            log_to_driver=False,
            **kwargs,
        )
    return True


def module_of(algo):
    """The trained `herder` RLModule (on the driver's local learner)."""
    return algo.get_module(POLICY_ID)


def export_onnx(algo_or_module, path: Path, name: str, mode: str, training: dict, evaluation: dict | None = None, layout_version: str = "v1",
                decision_period_s: float = DECISION_PERIOD_S) -> dict:
    """The actor to ONNX in the server's format (`corral.export`: obs -> logits, opset 18,
    dynamic batch) with its card (the observation layout `layout_version`'s; v2: with the
    keep-or-switch period it was trained at, as dagger writes it); returns the card."""
    module = module_of(algo_or_module) if hasattr(algo_or_module, "get_module") else algo_or_module
    if layout_version == "v2":
        observation = {**layout(LAYOUT_VERSION_V2), "decision_period_s": float(decision_period_s)}
        return onnx_export.export(ActorLogits(module), Path(path), name, mode, training, evaluation,
                                  obs_dim=OBS_DIM_V2, observation=observation)
    return onnx_export.export(ActorLogits(module), Path(path), name, mode, training, evaluation, obs_dim=OBS_DIM)


def verify_onnx(path: Path, algo_or_module, obs: np.ndarray, masks: np.ndarray) -> dict:
    """torch (the RLlib module's own actor) = onnxruntime = tract, action for action."""
    module = module_of(algo_or_module) if hasattr(algo_or_module, "get_module") else algo_or_module
    return onnx_export.verify(Path(path), ActorLogits(module), obs, masks)


def probe_observations(mode: str, conditions, seed: int, n_steps: int = 200, layout_version: str = "v1",
                       decision_period_s: float = DECISION_PERIOD_S) -> tuple[np.ndarray, np.ndarray]:
    """Observations (and masks) the policy meets (SCA-driven rollouts of the env of
    `layout_version`; v2: the deciding rows only), plus random ones with every action
    allowed, for the export check."""
    from .._corral import EventVecEnv, VecEnv

    if layout_version == "v2":
        env = EventVecEnv(mode, 4, list(conditions), seed=seed, decision_period_s=decision_period_s)
        d = env.observe()
        xs, ms = [d["obs"][d["deciding"]]], [d["masks"][d["deciding"]]]
        for _ in range(n_steps):
            d = env.step(env.teacher_actions("sca"))
            xs.append(d["obs"][d["deciding"]])
            ms.append(d["masks"][d["deciding"]])
        obs, masks = d["obs"], d["masks"]
    else:
        env = VecEnv(mode, 4, list(conditions), seed=seed)
        obs, masks = env.observe()
        xs, ms = [obs], [masks]
        for _ in range(n_steps):
            obs, masks, *_ = env.step(env.reference_actions())
            xs.append(obs)
            ms.append(masks)
    rng = np.random.default_rng(seed)
    xs.append(rng.normal(0, 0.5, size=(256, obs.shape[1])).astype(np.float32))
    ms.append(np.ones((256, masks.shape[1]), dtype=bool))
    return np.concatenate(xs), np.concatenate(ms)


def dagger_layers(layers: int = 2) -> dict[str, str]:
    """RLlib's module names for a `nets.Net` of `layers` hidden layers: encoder
    layers 0, 2, ... and the heads (`Net`'s Linear layers sit at 0, 2, ..., 2 * layers)."""
    out = {}
    for side, enc, head in (("actor", "actor_encoder", "pi"), ("critic", "critic_encoder", "vf")):
        out.update({f"encoder.{enc}.net.mlp.{2 * i}": f"{side}.{2 * i}" for i in range(layers)})
        out[f"{head}.net.mlp.0"] = f"{side}.{2 * layers}"
    return out


def load_dagger_state(algo, path, state: dict | None = None) -> dict:
    """Starts the `herder` module from a `dagger` run's weights (`DIR/state.pt`:
    its actor and critic, the same layers x hidden tanh MLPs), on the learner and every env
    runner, so RLlib can scale out the PPO fine-tuning of a distilled policy: the checkpoint
    the run's selection chose (`runs.chosen_weights`, as `dagger --init`), or its last
    weights when it holds no candidates. `state`: the file's contents, where the caller has
    read it already (it holds the run's DAgger data: it can be large). Returns a summary for
    the card."""
    st = torch.load(path, weights_only=False, map_location="cpu") if state is None else state
    label, net = chosen_weights(st)
    names = dagger_layers(int(st.get("layers", 2)))
    weights = {f"{k}.{p}": net[f"{v}.{p}"].clone() for k, v in names.items() for p in ("weight", "bias")}

    def load(module):
        # An env runner's (inference-only) module has the actor alone: load what it has.
        own = module.state_dict()
        mine = {k: w for k, w in weights.items() if k in own}
        for k, w in mine.items():
            if own[k].shape != w.shape:
                raise ValueError(f"{path}: {k} is {tuple(w.shape)}, the module's {tuple(own[k].shape)}")
        if not any(k.startswith("pi.") for k in mine):
            raise ValueError(f"{path}: the module has none of the actor's layers")
        module.load_state_dict(mine, strict=False)
        return sorted(mine)

    loaded = [r.get() for r in algo.learner_group.foreach_learner(lambda learner: load(learner.module[POLICY_ID]))]
    if not all(set(weights) <= set(keys) for keys in loaded):
        raise ValueError(f"{path}: the learner's module did not take every layer")
    # Straight into every env runner's module (local and remote), synchronously: a weight
    # sync from the learner is skipped by runners that already hold its sequence number.
    algo.env_runner_group.foreach_env_runner(lambda runner: load(runner.module[POLICY_ID]), local_env_runner=True)
    return {"from": str(path), "candidate": label, "phase": st.get("phase"), "ppo_steps": st.get("ppo_steps"),
            "dagger_rounds": len(st.get("dagger") or []), "hidden": int(st.get("hidden", 128)), "layers": int(st.get("layers", 2))}


def _steps(result: dict, mode: str) -> int:
    """Agent decisions sampled so far (the SB3 path's `steps`: 2 per world step in self-play)."""
    r = result.get(ENV_RUNNER_RESULTS, {})
    agent = r.get(NUM_AGENT_STEPS_SAMPLED_LIFETIME)
    if isinstance(agent, dict):
        return int(sum(agent.values()))
    if agent is not None:
        return int(agent)
    return int(r.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)) * (2 if mode == "sp" else 1)


def _row(result: dict, mode: str, start: float) -> dict:
    r = result.get(ENV_RUNNER_RESULTS, {})

    def num(key):
        v = r.get(key)
        return None if v is None or (isinstance(v, float) and np.isnan(v)) else round(float(v), 4)

    return {
        "iteration": int(result.get("training_iteration", 0)),
        "steps": _steps(result, mode),
        "env_steps": int(r.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)),
        "wall_s": round(time.time() - start, 1),
        "success_rate": num("herding_success_rate"),
        "mean_return": num("episode_return_mean"),
        "mean_duration_s": num("herding_duration_s"),
    }


def train(args) -> dict:
    """`python -m corral.train rllib ...`: PPO on RLlib, then the ONNX export and its
    check; returns the card. `args` is `main`'s parsed command line."""
    mode = args.mode
    lay = getattr(args, "layout", "v1")
    v2 = lay == "v2"
    init = getattr(args, "init", None)
    if init is not None and not v2:
        raise SystemExit("--init (a dagger run's state.pt) needs --layout v2")
    torch.set_num_threads(getattr(args, "threads", 1))
    gamma = default_gamma(lay) if getattr(args, "gamma", None) is None else args.gamma
    entropy = (0.0 if v2 else 0.01) if getattr(args, "ent_coef", None) is None else args.ent_coef
    hidden, layers = 128, 2
    period = getattr(args, "decision_period", None)
    src = None
    if init is not None:
        src = torch.load(init, weights_only=False, map_location="cpu")
        if src.get("members"):
            raise SystemExit(f"--init {init}: its actor is an ensemble of {len(src['members'])} MLPs (dagger --init an ensemble); "
                             "RLlib's module is one MLP: name a plain-MLP run's state.pt")
        hidden, layers = int(src.get("hidden", 128)), int(src.get("layers", 2))
        # The start's own period unless told (a run before the setting: 2 s).
        period = state_period(src) if period is None else period
    if v2:
        period = DECISION_PERIOD_S if period is None else period
        try:
            period = check_decision_period(float(period))
        except ValueError as e:
            raise SystemExit(f"--decision-period: {e}") from None
    seed = args.seed
    conditions = args.conditions or [f"random:50000:{seed}"]
    name = args.name or f"{mode}-drl"
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    runners = args.num_env_runners
    envs_per_runner = max(1, -(-args.envs // max(1, runners)))
    train_batch = max(64, min(args.n_steps * args.envs, args.steps))
    started = init_ray(num_cpus=runners + 1)
    config = ppo_config(
        mode,
        layout=lay,
        num_env_runners=runners,
        envs_per_runner=envs_per_runner,
        conditions=conditions,
        time_limit_s=args.time_limit,
        seed=seed,
        train_batch=train_batch,
        minibatch=args.batch_size,
        epochs=args.epochs,
        lr=args.lr,
        gamma=gamma,
        entropy=entropy,
        clip=args.clip_range,
        hidden=(hidden,) * layers,
        decision_period_s=period,
    )
    algo = config.build_algo()
    warm_start = load_dagger_state(algo, init, src) if init is not None else None
    rows: list[dict] = []
    start = time.time()
    try:
        with tqdm(total=args.steps, unit="step", unit_scale=True, dynamic_ncols=True, desc=f"rllib ppo {mode} ({lay})") as bar:
            while True:
                result = algo.train()
                row = _row(result, mode, start)
                rows.append(row)
                bar.update(row["steps"] - bar.n)
                bar.set_postfix(it=row["iteration"], success=row["success_rate"], ret=row["mean_return"], dur=row["mean_duration_s"])
                if row["steps"] >= args.steps:
                    break
        wall = time.time() - start
        algo.save(str((out / "rllib-checkpoint").resolve()))
        steps = rows[-1]["steps"]
        with (out / "curve.csv").open("w") as f:
            f.write(",".join(rows[0]) + "\n")
            f.writelines(",".join("" if v is None else str(v) for v in r.values()) + "\n" for r in rows)
        per_s = "; GAE with gamma ** dt_s per transition (PerSecondGAE)" if v2 else ""
        training = {
            "algorithm": f"PPO (Ray RLlib {ray.__version__}, new API stack; action mask on the logits{per_s})",
            "policy": f"MLP {layers}x{hidden} tanh, separate actor and critic (RLlib DefaultPPOTorchRLModule)",
            "mode": {"sp": "self-play: one policy drives both herders", "hs": "beside the SCA heuristic AA"}[mode],
            "backend": "rllib",
            "layout": lay,
            "steps": steps,
            "env_runners": runners,
            "envs_per_env_runner": envs_per_runner,
            "seed": seed,
            "warm_start": warm_start,
            "conditions": list(conditions),
            "time_limit_s": args.time_limit,
            "hyperparameters": {
                "train_batch_size": train_batch,
                "minibatch_size": min(args.batch_size, train_batch),
                "num_epochs": args.epochs,
                "learning_rate": args.lr,
                "gamma": gamma,
                **({"gamma_per": "simulated second (gamma ** dt_s per transition)", "lambda_per": "decision"} if v2 else {}),
                "lambda": 0.95,
                "clip_param": args.clip_range,
                "entropy_coeff": entropy,
            },
            "reward": ({"per_second": -1 / 60, "contained": "0.1 / N_TA", "escaped": "-0.2 / N_TA"} if v2 else
                       {"step": -0.0001, "contained": "0.6 / N_TA", "escaped": "-1.2 / N_TA", "decision_period_s": 0.25}),
            "wall_time_s": round(wall, 1),
            "steps_per_s": round(steps / wall, 1),
            "machine": f"{platform.machine()}, Ray {ray.__version__}, torch {torch.__version__}",
            "curve": rows[:: max(1, -(-len(rows) // 200))],
            "selection": {"chosen": "final", "criterion": "the final policy (no checkpoint selection on the RLlib backend)"},
        }
        if v2:
            training["environment"] = f"sim::event_env: decisions at events (no target, escape, {period:g} s check), keep by default"
            training["decision_period_s"] = period
        onnx_path = out / f"{name}.onnx"
        card = export_onnx(algo, onnx_path, name, mode, training, layout_version=lay, **({"decision_period_s": period} if v2 else {}))
        obs, masks = probe_observations(mode, conditions, seed, layout_version=lay, **({"decision_period_s": period} if v2 else {}))
        diffs = verify_onnx(onnx_path, algo, obs, masks)
        card["training"]["export_check"] = diffs
        onnx_export.card_path(onnx_path).write_text(json.dumps(card, indent=2) + "\n")
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    print(json.dumps({"model": str(onnx_path), "sha256": card["sha256"], "steps": steps, "wall_time_s": training["wall_time_s"], "check": diffs}))
    return card


def measure_throughput(mode: str, num_env_runners: int, envs_per_runner: int, seconds: float, seed: int = 0, algo=None, layout: str = "v1") -> dict:
    """Env steps/s that RLlib's env runners sample (the PPO module choosing, masks applied):
    `num_env_runners` remote runners of `envs_per_runner` envs each, for about `seconds`,
    after one warm-up round. Ray must be initialised (`init_ray`). With `algo` (built from
    `ppo_config` with those settings), its runners are measured and it is left running."""
    own = algo is None
    if own:
        config = ppo_config(mode, layout=layout, num_env_runners=num_env_runners, envs_per_runner=envs_per_runner, conditions=("A", "B", "C"), seed=seed)
        algo = config.build_algo()
    try:
        group = algo.env_runner_group
        group.foreach_env_runner(lambda r: r.sample(num_timesteps=500, random_actions=False), local_env_runner=False)
        env_steps = agent_steps = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            counts = group.foreach_env_runner(
                lambda r: [(ep.env_steps(), ep.agent_steps()) for ep in r.sample(num_timesteps=500, random_actions=False)],
                local_env_runner=False,
            )
            for runner in counts:
                env_steps += sum(e for e, _ in runner)
                agent_steps += sum(a for _, a in runner)
        wall = time.perf_counter() - start
    finally:
        if own:
            algo.stop()
    return {
        "backend": "rllib",
        "mode": mode,
        "layout": layout,
        "env_runners": num_env_runners,
        "envs_per_env_runner": envs_per_runner,
        "env_steps": env_steps,
        "agent_steps": agent_steps,
        "env_steps_per_s": round(env_steps / wall),
        "agent_steps_per_s": round(agent_steps / wall),
        "seconds": round(wall, 1),
    }


def measure_rllib_training(mode: str, num_env_runners: int, envs_per_runner: int, seconds: float, seed: int = 0, train_batch: int = 4096,
                           layout: str = "v1", minibatch: int = 512, epochs: int = 5) -> dict:
    """Agent steps/s of RLlib PPO training (sampling on the env runners, the update on the
    driver's learner), over whole iterations for about `seconds` after one warm-up iteration."""
    config = ppo_config(mode, layout=layout, num_env_runners=num_env_runners, envs_per_runner=envs_per_runner, conditions=("A", "B", "C"), seed=seed,
                        train_batch=train_batch, minibatch=minibatch, epochs=epochs)
    algo = config.build_algo()
    try:
        first = _steps(algo.train(), mode)
        start = time.perf_counter()
        while True:
            last = _steps(algo.train(), mode)
            if time.perf_counter() - start >= seconds:
                break
        wall = time.perf_counter() - start
    finally:
        algo.stop()
    return {"backend": "rllib", "what": "PPO training", "mode": mode, "layout": layout, "env_runners": num_env_runners, "envs_per_env_runner": envs_per_runner,
            "train_batch_world_steps": train_batch, "minibatch": minibatch, "epochs": epochs,
            "agent_steps_per_s": round((last - first) / wall), "seconds": round(wall, 1)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train rllib", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", choices=["v1", "v2"], default="v1",
                    help="v1: a decision every 0.25 s (corral-obs-v1); v2: decisions at events (corral-obs-v2, the shipped models' problem)")
    ppo_options(ap, gamma_help="discount: per 0.25 s step for v1 (default 0.995), per simulated second for v2 (default 0.99)",
                ent_help="entropy bonus (default 0.01; v2: 0)")
    ap.add_argument("--num-env-runners", type=int, default=2, help="Ray env runners (processes, on any node of the cluster)")
    ap.add_argument("--init", type=Path, default=None,
                    help="--layout v2: start from a `corral.train dagger` run's weights (DIR/state.pt: DAgger/PPO actor and critic)")
    ap.add_argument("--decision-period", type=float, default=None,
                    help="--layout v2: the keep-or-switch check between events, s (0.25-30; default 2, "
                         "or the --init run's), written on the card as observation.decision_period_s")
    args = ap.parse_args(argv)
    if args.decision_period is not None and args.layout != "v2":
        ap.error("--decision-period is for --layout v2 (decisions at events); v1 decides every 0.25 s")
    return train(args)


if __name__ == "__main__":
    main()
