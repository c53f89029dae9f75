"""`python -m corral.train COMMAND [options]`: the one entry point of the training package.

Each command is a module's `main(argv)`, imported only when named (so `--help` imports
no training library, and a command needs only its own extras).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NamedTuple


class Command(NamedTuple):
    module: str
    summary: str


#: Every command: its module (under `corral`) and the line `--help` shows.
COMMANDS: dict[str, Command] = {
    "dagger": Command("train.dagger", "v2 model: DAgger distillation of the planner `plan`, then PPO per simulated second (how HS-DRL and SP-DRL start)"),
    "ensemble": Command("train.ensemble", "several dagger candidates (or models) as one model, their logits averaged"),
    "distill-ensemble": Command("train.distill_ensemble", "an ensemble model distilled back into one 2x256 network (the HS-DRL shipped before the ensemble of six)"),
    "select": Command("train.selection", "play every candidate of several runs on one fresh set of starts, rank them, --ship the best"),
    "retime": Command("train.retime", "set a v2 model's keep-or-switch period on its card (the network unchanged)"),
    "ppo-v1": Command("train.ppo_v1", "v1 model (a decision every 0.25 s): SB3 MaskablePPO, optional behaviour-cloning warm start"),
    "rllib": Command("train.rllib", "PPO on Ray RLlib with env runners (--layout v1 or v2; --init from a dagger run)"),
    "teacher-noise": Command("train.teacher_noise", "how much the planner's choices depend on seeing the exact future"),
    "throughput": Command("train.throughput", "environment (and, with --backend rllib, training) steps per second"),
    "evaluate": Command("evaluate", "a model on a condition file as the server plays it; --write-card (also python -m corral.evaluate)"),
    "export": Command("export", "re-export an SB3 checkpoint to ONNX with its card (also python -m corral.export)"),
}


def parser() -> argparse.ArgumentParser:
    """The overview parser: one subcommand per `COMMANDS` entry (its options are its module's)."""
    ap = argparse.ArgumentParser(
        prog="python -m corral.train",
        description="Train, combine, select and check Corral's target-selection policies. "
                    "`python -m corral.train COMMAND --help` gives a command's options; docs/training.md is the guide.",
        epilog="`python -m corral.train.MODULE` runs a command's module directly (e.g. corral.train.dagger).",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, c in COMMANDS.items():
        sub.add_parser(name, help=c.summary, add_help=False)
    return ap


def main(argv: list[str] | None = None):
    """Runs `argv`'s command with the rest of `argv`; returns what its `main` returns."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        # `python -m corral.train --mode hs ...` was the v1 PPO before the commands.
        parser().error(f"name a command before {argv[0]} (the v1 PPO is `python -m corral.train ppo-v1 ...`; "
                       "`--layout v2` is `dagger`, `--backend rllib` is `rllib`)")
    if not argv or argv[0] not in COMMANDS:
        parser().parse_args(argv[:1])  # --help, or an error naming the commands
    command = COMMANDS[argv[0]]
    return importlib.import_module(f"corral.{command.module}").main(argv[1:])


if __name__ == "__main__":
    main()
