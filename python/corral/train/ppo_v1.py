"""Train a `corral-obs-v1` target-selection policy with PPO (SPEC §6) and export it to ONNX.

    python -m corral.train ppo-v1 --mode hs --steps 2000000 --envs 16 --out runs/hs

`--mode sp`: self-play, one policy drives both herders of every world (SP-DRL).
`--mode hs`: one learned herder beside the SCA heuristic AA (HS-DRL).

PPO is sb3-contrib's MaskablePPO (stable-baselines3's PPO with the action mask applied
to the logits), MLP 2x128 for actor and critic. The reward is the simulator's (SPEC §6):
-0.0001 per 0.25 s decision, +0.6/N_TA per containment, -1.2/N_TA per escape. Writes
TensorBoard logs (`DIR/tb`), checkpoints (`DIR/checkpoints`), the learning curve
(`DIR/curve.csv`, plotted to `DIR/curve.svg`), the final SB3 model (`DIR/final.zip`) and `DIR/NAME.onnx` with its
card, checked against onnxruntime and tract before the command returns.

The v1 problem (a decision every 0.25 s); the shipped models are v2 (`corral.train dagger`).
The same PPO on Ray RLlib, either layout: `corral.train rllib`.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from tqdm import tqdm

from .. import export as onnx_export
from .curves import learning_curve
from .options import ppo_options
from .sb3 import Sb3VecEnv


class Progress(BaseCallback):
    """A tqdm bar over environment steps, with the recent success rate and return, and
    the learning curve (one row per rollout)."""

    def __init__(self, total: int, curve: Path):
        super().__init__()
        self.total = total
        self.curve_path = curve
        self.rows: list[dict] = []
        self.start = time.time()
        self.seen = 0

    def _on_training_start(self) -> None:
        # learn() may run in phases (critic warm-up, then PPO): one bar across them.
        if not hasattr(self, "bar"):
            self.bar = tqdm(total=self.total, unit="step", unit_scale=True, dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_rollout_end(self) -> None:
        env: Sb3VecEnv = self.training_env
        recent = env.episodes[self.seen:]
        self.seen = len(env.episodes)
        if not recent:
            return
        row = {
            "steps": self.model.num_timesteps,
            "wall_s": round(time.time() - self.start, 1),
            "episodes": len(recent),
            "success_rate": float(np.mean([e["contained"] for e in recent])),
            "mean_return": float(np.mean([e["return"] for e in recent])),
            "median_duration_s": float(np.median([e["duration_s"] for e in recent])),
        }
        self.rows.append(row)
        self.logger.record("herding/success_rate", row["success_rate"])
        self.logger.record("herding/median_duration_s", row["median_duration_s"])
        self.bar.set_postfix(success=f"{row['success_rate']:.2f}", ret=f"{row['mean_return']:.3f}", dur=f"{row['median_duration_s']:.0f}s")

    def _on_training_end(self) -> None:
        self.bar.update(self.model.num_timesteps - self.bar.n)

    def close(self) -> None:
        self.bar.close()
        with self.curve_path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["steps", "wall_s", "episodes", "success_rate", "mean_return", "median_duration_s"])
            w.writeheader()
            w.writerows(self.rows)


def behaviour_cloning(model: MaskablePPO, env: Sb3VecEnv, samples: int, epochs: int, seed: int) -> dict:
    """Warm start: fit the actor to SCA's decisions on states from the same simulator.

    States come from rollouts acting like SCA with 10 % random allowed actions (so the
    data covers recoveries from mistakes too). Returns a summary for the card."""
    rng = np.random.default_rng(seed)
    obs, masks = env.rust.observe()
    xs, ms, ys = [], [], []
    with tqdm(total=samples, desc="behaviour cloning: collect", unit="step", unit_scale=True) as bar:
        while sum(len(x) for x in xs) < samples:
            target = env.rust.reference_actions()
            xs.append(obs)
            ms.append(masks)
            ys.append(target)
            act = target.copy()
            explore = rng.random(len(act)) < 0.1
            for i in np.flatnonzero(explore):
                act[i] = rng.choice(np.flatnonzero(masks[i]))
            obs, masks, *_ = env.rust.step(act)
            bar.update(len(target))
    x = torch.as_tensor(np.concatenate(xs))
    m = torch.as_tensor(np.concatenate(ms))
    y = torch.as_tensor(np.concatenate(ys))
    policy = model.policy
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    n = len(x)
    for _ in tqdm(range(epochs), desc="behaviour cloning: fit", unit="epoch"):
        perm = torch.randperm(n)
        for i in range(0, n, 1024):
            idx = perm[i : i + 1024]
            dist = policy.get_distribution(x[idx], action_masks=m[idx].numpy())
            loss = -dist.log_prob(y[idx]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        logits = policy.get_distribution(x, action_masks=m.numpy()).distribution.logits
        accuracy = float((logits.argmax(1) == y).float().mean())
    env.reset()
    return {"teacher": "sca", "samples": n, "epochs": epochs, "exploration": 0.1, "train_accuracy": round(accuracy, 4)}


def select_checkpoint(model: MaskablePPO, out: Path, name: str, args) -> dict:
    """Keeps the best of the checkpoints and the final policy (the thesis kept its best
    runs): each is exported and played deterministically on the validation starts with
    the training partner; the lowest mean completion time (timeouts count as the limit)
    wins."""
    from ..evaluate import evaluate

    key = {"hs": "partner_sca", "sp": "partner_self"}[args.mode]
    found = sorted(((int(p.stem.split("_")[-2]), p) for p in (out / "checkpoints").glob(f"{name}_*_steps.zip")), key=lambda c: c[0])
    rows = []
    candidates = [(steps, str(p), None) for steps, p in found] + [(int(model.num_timesteps), "final", model)]
    for steps, label, m in tqdm(candidates, desc="select checkpoint", unit="model"):
        policy = (m or MaskablePPO.load(label, device="cpu")).policy
        path = out / "candidates" / f"{name}-{steps}.onnx"
        onnx_export.export(policy, path, name, args.mode, {"candidate": label})
        r = evaluate(str(path), conditions=args.validation, time_limit_s=args.time_limit, progress=False)[key]
        rows.append({"steps": steps, "checkpoint": label, **r})
    best = min(rows, key=lambda r: (r["mean_completion_s"], -r["steps"]))
    return {
        "validation": args.validation,
        "pairing": key,
        "criterion": "lowest mean completion time on the validation starts (timeouts count as the time limit)",
        "candidates": rows,
        "chosen": best["checkpoint"],
        "chosen_steps": best["steps"],
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train ppo-v1", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ppo_options(ap, gamma_help="discount per 0.25 s step (default 0.995)", ent_help="entropy bonus (default 0.01)")
    ap.add_argument("--validation", default=None,
                    help="conditions the checkpoints are compared on to pick the shipped one (default random:48:SEED+1000; never the evaluation file)")
    ap.add_argument("--checkpoint-every", type=int, default=250_000, help="environment steps between checkpoints")
    ap.add_argument("--bc-samples", type=int, default=0, help="warm start: behaviour-clone SCA's decisions on this many states before PPO (0 = none)")
    ap.add_argument("--bc-epochs", type=int, default=10)
    ap.add_argument("--critic-warmup", type=int, default=500_000, help="after a warm start: steps that train only the critic")
    args = ap.parse_args(argv)
    args.gamma = 0.995 if args.gamma is None else args.gamma
    args.ent_coef = 0.01 if args.ent_coef is None else args.ent_coef

    torch.set_num_threads(args.threads)
    args.conditions = args.conditions or [f"random:50000:{args.seed}"]
    args.validation = args.validation or f"random:48:{args.seed + 1000}"
    name = args.name or f"{args.mode}-drl"
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    env = Sb3VecEnv(args.mode, args.envs, args.conditions, seed=args.seed, time_limit_s=args.time_limit)
    env.seed(args.seed)
    n_steps = max(8, min(args.n_steps, args.steps // env.num_envs))
    batch = min(args.batch_size, n_steps * env.num_envs)
    model = MaskablePPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=batch,
        n_epochs=args.epochs,
        learning_rate=args.lr,
        gamma=args.gamma,
        ent_coef=args.ent_coef,
        clip_range=args.clip_range,
        policy_kwargs=dict(net_arch=dict(pi=[128, 128], vf=[128, 128])),
        tensorboard_log=str(out / "tb"),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    warm_start = behaviour_cloning(model, env, args.bc_samples, args.bc_epochs, args.seed) if args.bc_samples else None
    # The starting point is a candidate too (with a warm start, the cloned policy).
    (out / "checkpoints").mkdir(exist_ok=True)
    model.save(out / "checkpoints" / f"{name}_0_steps.zip")
    progress = Progress(args.steps, out / "curve.csv")
    checkpoints = CheckpointCallback(max(1, args.checkpoint_every // env.num_envs), str(out / "checkpoints"), name_prefix=name)
    started = time.time()
    callbacks = CallbackList([progress, checkpoints])
    warmup = min(args.critic_warmup, args.steps) if warm_start else 0
    if warmup:
        # After a warm start the critic knows nothing: fit it first with the actor frozen,
        # so the first policy updates do not follow noise away from the cloned policy.
        actor = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]
        for p in actor:
            p.requires_grad_(False)
        model.learn(total_timesteps=warmup, callback=callbacks, tb_log_name=name)
        for p in actor:
            p.requires_grad_(True)
    model.learn(total_timesteps=args.steps - warmup, callback=callbacks, tb_log_name=name, reset_num_timesteps=not warmup)
    progress.close()
    wall = time.time() - started
    model.save(out / "final.zip")

    training = {
        "algorithm": "MaskablePPO (sb3-contrib, stable-baselines3 PPO with action masking)",
        "policy": "MLP 2x128 tanh, separate actor and critic",
        "mode": {"sp": "self-play: one policy drives both herders", "hs": "beside the SCA heuristic AA"}[args.mode],
        "steps": int(model.num_timesteps),
        "worlds": args.envs,
        "agents": env.num_envs,
        "seed": args.seed,
        "warm_start": warm_start,
        "conditions": args.conditions,
        "time_limit_s": args.time_limit,
        "hyperparameters": {
            "n_steps": n_steps,
            "batch_size": batch,
            "n_epochs": args.epochs,
            "learning_rate": args.lr,
            "gamma": args.gamma,
            "gae_lambda": model.gae_lambda,
            "clip_range": args.clip_range,
            "critic_warmup_steps": warmup,
            "ent_coef": args.ent_coef,
        },
        "reward": {"step": -0.0001, "contained": "0.6 / N_TA", "escaped": "-1.2 / N_TA", "decision_period_s": 0.25},
        "wall_time_s": round(wall, 1),
        "steps_per_s": round(model.num_timesteps / wall, 1),
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch thread(s), torch {torch.__version__}",
        # At most ~200 points in the card; the full curve is DIR/curve.csv.
        "curve": progress.rows[:: max(1, -(-len(progress.rows) // 200))],
    }
    if progress.rows:
        learning_curve(out / "curve.csv", out / "curve.svg", f"{name}: {training['mode']}, {training['steps']:,} steps")
    selection = select_checkpoint(model, out, name, args)
    best = model if selection["chosen"] == "final" else MaskablePPO.load(selection["chosen"], device="cpu")
    training["selection"] = selection
    onnx_path = out / f"{name}.onnx"
    card = onnx_export.export(best.policy, onnx_path, name, args.mode, training)
    model = best
    # Check the exported file on observations the policy meets: torch = onnxruntime = tract.
    obs, masks = env.rust.observe()
    rng = np.random.default_rng(args.seed)
    probe = np.concatenate([obs, rng.normal(0, 0.5, size=(256, obs.shape[1])).astype(np.float32)])
    probe_masks = np.concatenate([masks, np.ones((256, masks.shape[1]), dtype=bool)])
    diffs = onnx_export.verify(onnx_path, model.policy, probe, probe_masks)
    print(json.dumps({"model": str(onnx_path), "sha256": card["sha256"], "steps": training["steps"], "wall_time_s": training["wall_time_s"], "check": diffs}))
    return card


if __name__ == "__main__":
    main()
