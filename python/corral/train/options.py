"""The command-line options `ppo_v1` and `rllib` share: the same PPO run, on SB3 in this
process or on Ray RLlib (no imports: each module adds its own options beside these)."""

from __future__ import annotations

import argparse
from pathlib import Path


def ppo_options(ap: argparse.ArgumentParser, gamma_help: str, ent_help: str) -> argparse.ArgumentParser:
    """Adds the mode, run, start and PPO options to `ap`; `--gamma` and `--ent-coef`
    default to None (each backend has its own defaults, named in `gamma_help`, `ent_help`)."""
    ap.add_argument("--mode", choices=["sp", "hs"], required=True)
    ap.add_argument("--steps", type=int, default=1_000_000, help="environment steps (agent decisions) to train for")
    ap.add_argument("--envs", type=int, default=16, help="worlds stepped together (self-play has 2 agents per world)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--name", default=None, help="model name (default: sp-drl / hs-drl)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conditions", nargs="+", default=None,
                    help="where episodes start: random:N[:SEED] (default random:50000:SEED, fresh two-herder starts), C, or paths")
    ap.add_argument("--time-limit", type=float, default=300.0, help="episode length, s")
    ap.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per agent")
    ap.add_argument("--batch-size", type=int, default=512)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=None, help=gamma_help)
    ap.add_argument("--ent-coef", type=float, default=None, help=ent_help)
    ap.add_argument("--clip-range", type=float, default=0.2)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    return ap
