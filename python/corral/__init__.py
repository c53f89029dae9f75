"""Corral's herding simulator for Python.

The Rust simulator (`corral-sim`) through PyO3: the same worlds, observation layout and
ONNX runtime (tract) as the game server.

- `VecEnv`: many worlds stepped in one call; one step = one 0.25 s decision.
- `envs`: the SB3 vectorised adapter, a Gymnasium env and a PettingZoo parallel env.
- `OnnxPolicy`: a shipped policy run by tract, exactly as the server runs it.
- `run_trials`: headless trials on a condition file with any policy per slot.
- `python -m corral.train`, `python -m corral.evaluate`: PPO training and evaluation.
"""

from ._corral import (
    CARD_FORMAT,
    LAYOUT_VERSION,
    N_ACTIONS,
    OBS_DIM,
    OnnxPolicy,
    VecEnv,
    layout,
    run_trials,
)

__all__ = ["CARD_FORMAT", "LAYOUT_VERSION", "N_ACTIONS", "OBS_DIM", "OnnxPolicy", "VecEnv", "layout", "run_trials"]
