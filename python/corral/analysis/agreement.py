"""Are two learned AAs measurably different? Their agreement with SCA at decision events,
paired start by start.

    python -m corral.analysis.agreement models/hs-drl.onnx models/sp-drl.onnx --conditions random:1000:12001 [--out DIR]

Each model plays every row of `--conditions` beside SCA, once in each herder slot, under
the `improved` rules (`run_trials`, the server's path: tract, each model at its card's
keep-or-switch period). For the model's herder, `sca_agreement_events` is the share of
its decision events (no target, an escape, the periodic check) at which it chose what SCA
would have chosen on the same scene. The two models are compared on the same starts
(row x slot): the mean paired difference A - B with its standard error, a paired t-test
and a Wilcoxon signed-rank test (two-sided), and each model's pooled share (every event
counted once). Writes `agreement.csv` (one row per start) and `summary.json` into
`--out` when given.

iniExperimentC has 24 rows (48 starts), too few to resolve a difference of a point or
two; `random:N:SEED` draws N fresh rows (docs/analysis.md, "HS and SP: agreement with SCA
at decision events").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from tqdm import tqdm

from .._corral import run_trials


def per_start(model: str, conditions: str, time_limit_s: float = 300.0, seed: int = 0, profile: str = "improved") -> pd.DataFrame:
    """One row per start (trial_id, slot) of `model` beside SCA: its agreement with SCA at
    decision events, its events, and the trial's outcome."""
    m = f"onnx:{model}"
    rows = []
    for policies, slot in (([m, "sca"], 0), (["sca", m], 1)):
        for t in run_trials(policies, conditions=conditions, time_limit_s=time_limit_s, seed=seed, profile=profile):
            rows.append({"trial_id": t["trial_id"], "slot": slot, "agreement_events": t["sca_agreement_events"][slot],
                         "events": t["decision_events"][slot], "contained": t["contained"], "duration_s": t["duration_s"]})
    return pd.DataFrame(rows)


def compare(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """A - B paired on the starts both have events at (a start without an event has no
    share). Raises if fewer than two starts pair."""
    both = a.merge(b, on=["trial_id", "slot"], suffixes=("_a", "_b"))
    both = both[np.isfinite(both.agreement_events_a) & np.isfinite(both.agreement_events_b)]
    if len(both) < 2:
        raise ValueError(f"{len(both)} paired starts: at least two are needed")
    d = both.agreement_events_a - both.agreement_events_b

    def pooled(x: pd.DataFrame) -> float:
        return float((x.agreement_events * x.events).sum() / x.events.sum())

    return {
        "starts": int(len(both)),
        "mean_a": float(both.agreement_events_a.mean()),
        "mean_b": float(both.agreement_events_b.mean()),
        "pooled_a": pooled(a[np.isfinite(a.agreement_events)]),
        "pooled_b": pooled(b[np.isfinite(b.agreement_events)]),
        "diff": float(d.mean()),
        "diff_se": float(d.std(ddof=1) / np.sqrt(len(d))),
        "t_p": float(stats.ttest_rel(both.agreement_events_a, both.agreement_events_b).pvalue) if d.any() else 1.0,
        "wilcoxon_p": float(stats.wilcoxon(both.agreement_events_a, both.agreement_events_b).pvalue) if d.any() else 1.0,
        "events_a": int(a.events.sum()),
        "events_b": int(b.events.sum()),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.analysis.agreement", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", type=Path, help="a .onnx model with its card (A of A - B)")
    ap.add_argument("b", type=Path, help="another (B)")
    ap.add_argument("--conditions", default="C", help="C (shipped), a path, or random:N:SEED")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", default="improved")
    ap.add_argument("--out", type=Path, default=None, help="write agreement.csv and summary.json here")
    args = ap.parse_args(argv)
    for p in (args.a, args.b):
        if not p.is_file():
            raise SystemExit(f"{p}: no such model file")
    tables = {}
    for label, p in tqdm((("a", args.a), ("b", args.b)), desc="beside SCA", unit="model"):
        try:
            tables[label] = per_start(str(p), args.conditions, args.time_limit, args.seed, args.profile)
        except ValueError as e:
            raise SystemExit(f"{p}: {e}") from None
    r = {"a": str(args.a), "b": str(args.b), "conditions": args.conditions, "time_limit_s": args.time_limit, "profile": args.profile,
         **compare(tables["a"], tables["b"])}
    print(f"{r['starts']} starts beside SCA ({args.conditions}): agreement with SCA at decision events "
          f"{args.a.stem} {r['mean_a']:.1%}, {args.b.stem} {r['mean_b']:.1%} (pooled {r['pooled_a']:.1%} / {r['pooled_b']:.1%}); "
          f"A - B {r['diff']:+.4f} ± {r['diff_se']:.4f} (paired t p = {r['t_p']:.2g}, Wilcoxon p = {r['wilcoxon_p']:.2g})")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        both = tables["a"].merge(tables["b"], on=["trial_id", "slot"], suffixes=("_a", "_b"))
        both.to_csv(args.out / "agreement.csv", index=False)
        (args.out / "summary.json").write_text(json.dumps(r, indent=2) + "\n")
    return r


if __name__ == "__main__":
    main()
