"""Environment steps per second of the vectorised environment, from Python.

    python -m corral.throughput [--worlds 20] [--seconds 5] [--mode hs]
    python -m corral.throughput --backend rllib [--num-env-runners 2] [--worlds 16] [--seconds 20]
    python -m corral.throughput --layout v2 [--backend rllib ...]     # the event env (decisions at events)

One environment step = one agent's 0.25 s decision. The thesis trained on 20 parallel
environments at 40x real time: 20 x 40 x 4 = 3,200 steps/s. Actions are random allowed
ones, drawn in numpy (so the figure includes the Python side of a training loop, not the
network).

`--backend rllib` (the `[train]` and `[rllib]` extras) measures, in one run: the bare env
as above, the SB3 path's MaskablePPO training, RLlib's env runners sampling with the PPO
module choosing (masks applied), and RLlib PPO training with the same batch; then the
ratios (`corral.rllib.compare_throughput`).

`--layout v2`: the same on the v2 problem, counted in agent decisions (at events, ~2 s
of simulated time apart): the bare `EventVecEnv` (random allowed actions for the
deciding rows), and with `--backend rllib` `corral.train_v2`'s own PPO against RLlib's
env runners and RLlib PPO on the v2 envs (the per-second GAE), with train_v2's batch.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ._corral import EventVecEnv, VecEnv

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


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.throughput", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--mode", choices=["sp", "hs"], default="hs")
    ap.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                    help="sb3: the bare vectorised env the SB3 path steps; rllib: it, SB3 training, RLlib sampling and RLlib training, in one run")
    ap.add_argument("--num-env-runners", type=int, default=2, help="--backend rllib: Ray env runners")
    ap.add_argument("--layout", choices=["v1", "v2"], default="v1", help="v1: a decision every 0.25 s; v2: the event env (decisions at events)")
    args = ap.parse_args(argv)
    if args.backend == "rllib":
        from .rllib import compare_throughput

        per_runner = max(1, -(-args.worlds // args.num_env_runners))
        r = compare_throughput(args.mode, args.num_env_runners, per_runner, args.seconds, args.worlds, layout=args.layout)
        print(json.dumps(r))
        return r
    r = measure_v2(args.mode, args.worlds, args.seconds) if args.layout == "v2" else measure(args.mode, args.worlds, args.seconds)
    print(json.dumps(r))
    return r


if __name__ == "__main__":
    main()
