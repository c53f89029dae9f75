"""The 36 offline target-selection policies (SPEC §5.2, thesis ch. 5.1.1), scored by exact
sequence match against the recorded engagement orders (table 5.1's layout).

The policies live in Rust (`corral_sim::offline`, bound as `_corral.score_offline`); this
module turns trials into their inputs and the result into a table.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from .data import Trial

COLLINEAR_DEG = 18.9
ENGAGEMENT_RADIUS = 10.0


def _ext():
    from .. import _corral

    return _corral


def policies() -> list[dict]:
    """The 36 policies: name, label, timing, extremum, measure, collinear."""
    return _ext().offline_policies()


def scored_trials(trials: list[Trial], herders: str = "human", min_targets: int = 2) -> list[tuple]:
    """`(trial, herder)` pairs to score: every herder of kind `herders` (`human`,
    `artificial` or `all`) in trials with at least `min_targets` TAs."""
    out = []
    for t in trials:
        if t.n_targets < min_targets:
            continue
        for h, k in enumerate(t.kinds):
            if herders == "all" or k == herders:
                out.append((t, h))
    return out


def score(trials: list[Trial], herders: str = "human", min_targets: int = 2, collinear_deg: float = COLLINEAR_DEG,
          engagement_radius: float = ENGAGEMENT_RADIUS) -> dict:
    """Scores the 36 policies on every selected herder's engagement order. Returns the
    binding's dict plus `table` (a DataFrame in table 5.1's layout), `pairs` (trial key,
    herder) and `seconds` (time spent in the Rust scoring)."""
    pairs = scored_trials(trials, herders, min_targets)
    inputs = [
        (np.ascontiguousarray(t.herders), np.ascontiguousarray(t.targets), np.ascontiguousarray(t.contained), h, None)
        for t, h in pairs
    ]
    t0 = time.perf_counter()
    res = _ext().score_offline(inputs, engagement_radius=engagement_radius, collinear_deg=collinear_deg)
    res["seconds"] = time.perf_counter() - t0
    res["pairs"] = [(t.key, h) for t, h in pairs]
    res["table"] = table(res)
    return res


def table(res: dict) -> pd.DataFrame:
    """Table 5.1: policy, exclusive N and P, non-exclusive N and P; 'Other' in rank order by exclusive count."""
    n = max(res["trials"], 1)
    rows = [
        {"policy": p["label"], "name": p["name"], "excl_n": p["exclusive"], "excl_p": p["exclusive"] / n,
         "non_excl_n": p["non_exclusive"], "non_excl_p": p["non_exclusive"] / n}
        for p in res["policies"]
    ]
    rows.append({"policy": "Other", "name": "other", "excl_n": res["other"], "excl_p": res["other"] / n, "non_excl_n": 0, "non_excl_p": 0.0})
    df = pd.DataFrame(rows)
    # Table 5.1 lists by exclusive count, then non-exclusive.
    return df.sort_values(["excl_n", "non_excl_n"], ascending=False, kind="stable").reset_index(drop=True)


def predict(trial: Trial, herder: int = 0, collinear_deg: float = COLLINEAR_DEG) -> dict[str, list[int]]:
    """Every policy's predicted order for one herder of one trial."""
    return _ext().predict_orders(np.ascontiguousarray(trial.herders), np.ascontiguousarray(trial.targets),
                                 np.ascontiguousarray(trial.contained), herder=herder, collinear_deg=collinear_deg)


def engagement_order(trial: Trial, herder: int = 0, radius: float = ENGAGEMENT_RADIUS) -> list[int]:
    return _ext().engagement_order(np.ascontiguousarray(trial.herders), np.ascontiguousarray(trial.targets), herder=herder,
                                   engagement_radius=radius)
