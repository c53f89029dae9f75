"""Environment steps per second of the vectorised environment, from Python.

    python -m corral.train throughput [--worlds 20] [--seconds 5] [--mode hs]
    python -m corral.train throughput --backend rllib [--num-env-runners 2] [--worlds 16] [--seconds 20]
    python -m corral.train throughput --layout v2 [--backend rllib ...]     # the event env (decisions at events)

One environment step = one agent's 0.25 s decision. The thesis trained on 20 parallel
environments at 40x real time: 20 x 40 x 4 = 3,200 steps/s. Actions are random allowed
ones, drawn in numpy (so the figure includes the Python side of a training loop, not the
network).

`--backend rllib` (the `[train]` and `[rllib]` extras) measures, in one run: the bare env
as above, the SB3 path's MaskablePPO training, RLlib's env runners sampling with the PPO
module choosing (masks applied), and RLlib PPO training with the same batch; then the
ratios (`compare_throughput`).

`--layout v2`: the same on the v2 problem, counted in agent decisions (at events, ~2 s
of simulated time apart): the bare `EventVecEnv` (random allowed actions for the
deciding rows), and with `--backend rllib` `dagger`'s own PPO against RLlib's env
runners and RLlib PPO on the v2 envs (the per-second GAE), with dagger's batch.

Imports only the base install (numpy and the extension) until `--backend rllib`.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from .._corral import EventVecEnv, VecEnv

THESIS_STEPS_PER_S = 20 * 40 * 4


def measure(mode: str, worlds: int, seconds: float, seed: int = 0) -> dict:
    env = VecEnv(mode, worlds, ["A", "B", "C"], seed=seed)
    rng = np.random.default_rng(seed)
    obs, masks = env.observe()
    steps, sim_s = 0, 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        # A random allowed action per row, vectorised.
        scores = np.where(masks, rng.random(masks.shape), -1.0)
        actions = scores.argmax(axis=1).astype(np.int64)
        obs, masks, *_ = env.step(actions)
        steps += env.n_agents
        sim_s += 0.25 * env.n_worlds
    wall = time.perf_counter() - start
    return {
        "mode": mode,
        "worlds": worlds,
        "agents": env.n_agents,
        "steps_per_s": round(steps / wall),
        "simulated_s_per_wall_s": round(sim_s / wall, 1),
        "vs_thesis": round(steps / wall / THESIS_STEPS_PER_S, 1),
    }


def measure_v2(mode: str, worlds: int, seconds: float, seed: int = 0) -> dict:
    """Decisions/s of the v2 event env: every step, random allowed actions; a decision is
    a row that was deciding (the others' actions are ignored)."""
    env = EventVecEnv(mode, worlds, ["A", "B", "C"], seed=seed)
    rng = np.random.default_rng(seed)
    d = env.observe()
    decisions, steps, sim_s = 0, 0, 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        masks = d["masks"]
        decisions += int(d["deciding"].sum())
        actions = np.where(masks, rng.random(masks.shape), -1.0).argmax(axis=1).astype(np.int64)
        d = env.step(actions)
        steps += 1
        # dt_s is per row, the same for a world's rows: one per world.
        sim_s += float(d["dt_s"][:: env.agents_per_world].sum())
    wall = time.perf_counter() - start
    return {
        "mode": mode,
        "layout": "v2",
        "worlds": worlds,
        "agents": env.n_agents,
        "decisions_per_s": round(decisions / wall),
        "env_steps_per_s": round(steps / wall),
        "simulated_s_per_wall_s": round(sim_s / wall, 1),
    }


def measure_sb3_training(mode: str, worlds: int, seconds: float, seed: int = 0, n_steps: int = 256) -> dict:
    """Agent steps/s of the SB3 path's training (`ppo_v1`'s MaskablePPO, the same
    network and batch: n_steps x worlds per rollout, minibatches of 512, 5 epochs), one
    process, one torch thread, over whole rollouts for about `seconds` after a warm-up one."""
    import torch
    from sb3_contrib import MaskablePPO

    from .sb3 import Sb3VecEnv

    torch.set_num_threads(1)
    env = Sb3VecEnv(mode, worlds, ["A", "B", "C"], seed=seed)
    model = MaskablePPO("MlpPolicy", env, n_steps=n_steps, batch_size=512, n_epochs=5, gamma=0.995, ent_coef=0.01, seed=seed, device="cpu",
                        policy_kwargs=dict(net_arch=dict(pi=[128, 128], vf=[128, 128])), verbose=0)
    rollout = n_steps * env.num_envs
    model.learn(total_timesteps=rollout)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        model.learn(total_timesteps=rollout, reset_num_timesteps=False)
        steps += rollout
    wall = time.perf_counter() - start
    return {"backend": "sb3", "what": "PPO training", "mode": mode, "worlds": worlds, "train_batch_world_steps": n_steps * worlds, "agent_steps_per_s": round(steps / wall), "seconds": round(wall, 1)}


def measure_dagger_training(mode: str, worlds: int, seconds: float, seed: int = 0, rollout: int = 8192, minibatch: int = 2048, epochs: int = 4) -> dict:
    """Agent decisions/s of `dagger`'s own PPO (its `rollout`, `advantages` with
    `gamma ** dt_s` and `ppo_update`, the 2x128 tanh actor and critic, one process, one
    torch thread) on `worlds` worlds of the event env, over whole updates for about
    `seconds` after a warm-up one."""
    from argparse import Namespace

    import torch

    from . import dagger

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    env = EventVecEnv(mode, worlds, ["A", "B", "C"], seed=seed)
    net = dagger.Net(128)
    opt_actor = torch.optim.Adam(net.actor.parameters(), lr=3e-4)
    opt_critic = torch.optim.Adam(net.critic.parameters(), lr=3e-4)
    args = Namespace(ppo_epochs=epochs, minibatch=minibatch, clip=0.2)
    rng = np.random.default_rng(seed)
    state: dict = {}

    def update() -> int:
        b = dagger.rollout(env, net, rollout, rng, state)
        adv, ret = dagger.advantages(b, 0.99, 0.95)
        dagger.ppo_update(net, opt_actor, opt_critic, b, adv, ret, args, actor_on=True, seed=seed)
        return len(b["obs"])

    update()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        steps += update()
    wall = time.perf_counter() - start
    return {"backend": "dagger", "what": "PPO training", "mode": mode, "layout": "v2", "worlds": worlds, "rollout_decisions": rollout,
            "minibatch": minibatch, "epochs": epochs, "agent_steps_per_s": round(steps / wall), "seconds": round(wall, 1)}


def compare_throughput(mode: str, num_env_runners: int, envs_per_runner: int, seconds: float, worlds: int, seed: int = 0, layout: str = "v1") -> dict:
    """`python -m corral.train throughput --backend rllib`: in one run, on one machine, the SB3
    path (the bare vectorised env with random allowed actions, and MaskablePPO training)
    against RLlib with `num_env_runners` env runners (their sampling with the PPO module
    choosing, and PPO training); ratios RLlib / SB3. `layout` v2: the event env
    (`measure_v2`) and `dagger`'s own PPO in place of SB3's, against RLlib PPO on the v2
    envs with the per-second GAE, with dagger's batch (8,192 decisions, minibatches of 2,048, 4 epochs); counted in agent decisions."""
    import ray
    from tqdm import tqdm

    from .rllib import init_ray, measure_rllib_training, measure_throughput

    v2 = layout == "v2"
    bar = tqdm(total=4, desc="throughput (v2)" if v2 else "throughput", unit="measurement")
    env = measure_v2(mode, worlds, seconds, seed) if v2 else measure(mode, worlds, seconds, seed)
    bar.update()
    own = measure_dagger_training(mode, worlds, seconds, seed) if v2 else measure_sb3_training(mode, worlds, seconds, seed)
    bar.update()
    # The same batch: dagger's rollout, minibatch and epochs (v2); SB3's rollout of n_steps
    # per agent row, n_steps world steps of every world (v1).
    batch = dict(train_batch=own["rollout_decisions"], layout="v2", minibatch=own["minibatch"], epochs=own["epochs"]) if v2 \
        else dict(train_batch=own["train_batch_world_steps"])
    started = init_ray(num_cpus=num_env_runners + 1)
    try:
        sample = measure_throughput(mode, num_env_runners, envs_per_runner, seconds, seed, **({"layout": "v2"} if v2 else {}))
        bar.update()
        ppo = measure_rllib_training(mode, num_env_runners, envs_per_runner, seconds, seed, **batch)
        bar.update()
    finally:
        bar.close()
        if started:
            ray.shutdown()
    return {
        "mode": mode,
        **({"layout": "v2"} if v2 else {}),
        "cpus": os.cpu_count(),
        ("event_env" if v2 else "sb3_env"): env,
        ("dagger_training" if v2 else "sb3_training"): own,
        "rllib_sampling": sample,
        "rllib_training": ppo,
        "ratio_sampling_vs_env": round(sample["agent_steps_per_s"] / env["decisions_per_s" if v2 else "steps_per_s"], 4),
        "ratio_training": round(ppo["agent_steps_per_s"] / own["agent_steps_per_s"], 3),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train throughput", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--mode", choices=["sp", "hs"], default="hs")
    ap.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                    help="sb3: the bare vectorised env the SB3 path steps; rllib: it, SB3 training, RLlib sampling and RLlib training, in one run")
    ap.add_argument("--num-env-runners", type=int, default=2, help="--backend rllib: Ray env runners")
    ap.add_argument("--layout", choices=["v1", "v2"], default="v1", help="v1: a decision every 0.25 s; v2: the event env (decisions at events)")
    args = ap.parse_args(argv)
    if args.backend == "rllib":
        per_runner = max(1, -(-args.worlds // args.num_env_runners))
        r = compare_throughput(args.mode, args.num_env_runners, per_runner, args.seconds, args.worlds, layout=args.layout)
        print(json.dumps(r))
        return r
    r = measure_v2(args.mode, args.worlds, args.seconds) if args.layout == "v2" else measure(args.mode, args.worlds, args.seconds)
    print(json.dumps(r))
    return r


if __name__ == "__main__":
    main()
