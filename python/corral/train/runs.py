"""A v2 training run's selection and its record, without torch: the candidate a run's
`state.pt` chooses, the keep-or-switch period it trained with, and a model played as the
server plays it (`validate`, `score`). Used by `dagger`, `ensemble`, `selection` and `rllib`.
"""

from __future__ import annotations

import statistics
from pathlib import Path

from .._corral import DECISION_PERIOD_S, run_trials


def best_candidate(candidates: list[dict]) -> dict:
    """The selection rule: the lowest mean completion time on the validation starts, ties
    to the later checkpoint."""
    return min(candidates, key=lambda c: (c["mean_completion_s"], -c["ppo_steps"]))


def chosen_weights(state: dict) -> tuple[str, dict]:
    """A run's `state.pt` (loaded): the candidate its selection chooses and its weights, or
    ("last", the last weights) for a state without candidates."""
    cands = state.get("candidates") or []
    if not cands:
        return "last", state["net"]
    best = best_candidate(cands)
    return best["label"], best["state"]


def state_period(state: dict) -> float:
    """The "keep or switch" period a run's `state.pt` trained with (2 s for a run from
    before the setting)."""
    return float(state.get("decision_period_s", DECISION_PERIOD_S))


def validate(path: Path, mode: str, conditions: str, time_limit_s: float, profile: str = "improved",
             partner: str = "sca") -> dict:
    """Plays an exported model as the server would (tract) on `conditions`: beside `partner`
    (SCA, or "humanlike": the human-like herder) in each slot (hs) or beside itself (sp)."""
    m = f"onnx:{path}"
    runs = [[m, partner], [partner, m]] if mode == "hs" else [[m, m]]
    return score([t for p in runs for t in run_trials(p, conditions=conditions, time_limit_s=time_limit_s, profile=profile)], time_limit_s)


def score(trials: list[dict], time_limit_s: float) -> dict:
    """Trials as `validate` counts them: the share contained, median and mean completion
    time with timeouts counted as the limit."""
    d = [t["duration_s"] if t["contained"] else time_limit_s for t in trials]
    return {
        "trials": len(trials),
        "success_rate": round(sum(t["contained"] for t in trials) / len(trials), 4),
        "median_completion_s": round(statistics.median(d), 2),
        "mean_completion_s": round(statistics.fmean(d), 2),
    }


