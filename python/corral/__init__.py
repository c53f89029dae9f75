"""Corral's herding simulator for Python.

The Rust simulator (`corral-sim`) through PyO3: the same worlds, observation layout and
ONNX runtime (tract) as the game server.

- `VecEnv`: many worlds stepped in one call; one step = one 0.25 s decision.
- `envs`: a Gymnasium env (also `gymnasium.make("corral/Herding-v0")`, registered here) and
  a PettingZoo parallel env, and their v2 counterparts (decisions at events,
  `gymnasium.make("corral/HerdingEvents-v0")`).
- `OnnxPolicy`: a shipped policy run by tract, exactly as the server runs it (in a build
  with ONNX, `HAS_ONNX`: `pip install ./python` builds without it, since tract is most of
  a cold build; `MATURIN_PEP517_ARGS="--features onnx" pip install ./python` with it; the
  workspace build, which scripts/test uses, always has it).
- `run_trials`: headless trials on a condition file with any policy per slot.
- `python -m corral.train COMMAND`: the training package (`corral.train`: PPO, DAgger,
  RLlib, ensembles, selection; `--help` lists the commands); `python -m corral.evaluate`:
  a model on a condition file; `corral.export`: ONNX export and cards (`pip install
  './python[train]'`); `corral.analysis`: the thesis' measures (`[analysis]`).

Importing `corral` (or `corral.envs`) needs only the base install (numpy, Gymnasium,
PettingZoo): torch, stable-baselines3, pandas and matplotlib are imported by the
submodules that use them, when those are imported.
"""

import importlib as _importlib

import gymnasium as _gymnasium

from ._corral import (
    CARD_FORMAT,
    DECISION_PERIOD_S,
    HAS_ONNX,
    LAYOUT_VERSION,
    LAYOUT_VERSION_V2,
    N_ACTIONS,
    OBS_DIM,
    OBS_DIM_V2,
    EventVecEnv,
    OnnxPolicy,
    VecEnv,
    layout,
    run_trials,
)

__all__ = [
    "CARD_FORMAT",
    "DECISION_PERIOD_S",
    "HAS_ONNX",
    "LAYOUT_VERSION",
    "LAYOUT_VERSION_V2",
    "N_ACTIONS",
    "OBS_DIM",
    "OBS_DIM_V2",
    "EventVecEnv",
    "OnnxPolicy",
    "VecEnv",
    "layout",
    "run_trials",
]

# `gymnasium.make("corral/Herding-v0", partner="sca", conditions="C", ...)`; without importing
# corral first: `gymnasium.make("corral:corral/Herding-v0")`. The entry point is a string,
# so registering imports nothing. (Kept in step with `corral.envs.ENV_ID`.)
if "corral/Herding-v0" not in _gymnasium.registry:
    _gymnasium.register(id="corral/Herding-v0", entry_point="corral.envs:HerdingEnv")
# The v2 problem (decisions at events, corral-obs-v2): `corral.envs.EventHerdingEnv`.
if "corral/HerdingEvents-v0" not in _gymnasium.registry:
    _gymnasium.register(id="corral/HerdingEvents-v0", entry_point="corral.envs:EventHerdingEnv")

# Submodules on first use (`corral.envs.HerdingEnv` after a bare `import corral`); each
# imports its own dependencies then, never here.
_SUBMODULES = {"analysis", "envs", "evaluate", "export", "train"}


def __getattr__(name: str):
    if name in _SUBMODULES:
        return _importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
