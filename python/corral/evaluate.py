"""Evaluate a target-selection policy on a condition file, as the server would run it.

    python -m corral.evaluate models/hs-drl.onnx [--conditions C] [--write-card]

Every row of the condition file is run once per pairing, with the model in each herder
slot in turn: beside the SCA heuristic AA (partner = SCA), beside itself (partner =
self), and SCA beside SCA for reference. Reports, per pairing, the success rate (every
TA contained within the time limit), the median completion time (timeouts count as the
limit) and how often the model's decisions equal what SCA would have chosen on the same
scene: at every 0.25 s decision tick (`sca_agreement`, mostly "keep the current target")
and at decision events only (`sca_agreement_events`: no target, an escape, the 2 s
check, the moments a `corral-obs-v2` model decides). Runs in the Rust simulator with the
model run by tract (the server's path); v1 and v2 models alike.

`--ci N` adds a 95 % interval of each median (`median_ci95_s`): N bootstrap resamples of
the file's rows, each row's trials (the model in either slot) drawn together, so the
interval says how far a file of that many starts resolves a median.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ._corral import LAYOUT_VERSION_V2, run_trials
from .export import card_path, decision_period


def summarise(trials: list[dict], model_slots: list[list[int]], time_limit_s: float) -> dict:
    durations = [t["duration_s"] if t["contained"] else time_limit_s for t in trials]
    agreement = [t["sca_agreement"][s] for t, slots in zip(trials, model_slots) for s in slots]
    # Pooled over the trials' events (each event counts once).
    ev = [(t["sca_agreement_events"][s], t["decision_events"][s]) for t, slots in zip(trials, model_slots) for s in slots]
    n_ev = sum(n for _, n in ev)
    return {
        "trials": len(trials),
        "success_rate": round(sum(t["contained"] for t in trials) / len(trials), 4),
        "median_completion_s": round(statistics.median(durations), 2),
        "mean_completion_s": round(statistics.fmean(durations), 2),
        "sca_agreement": round(statistics.fmean(agreement), 4) if agreement else None,
        "sca_agreement_events": round(sum(a * n for a, n in ev if n) / n_ev, 4) if n_ev else None,
        "decision_events": n_ev,
    }


def median_ci(runs: list[list[float]], resamples: int, seed: int = 0) -> list[float]:
    """A 95 % percentile-bootstrap interval of the median of every trial in `runs` (one
    list of completion times per run of the same rows, in row order): the rows are
    resampled with replacement and a row's trials in every run go together."""
    rows = len(runs[0])
    if rows == 0 or any(len(r) != rows for r in runs):
        raise ValueError("every run needs one trial per row of the same rows")
    if resamples < 1:
        raise ValueError("at least one resample")
    d = np.array(runs, dtype=np.float64).T  # (rows, runs)
    pick = np.random.default_rng(seed).integers(0, rows, size=(resamples, rows))
    meds = np.median(d[pick].reshape(resamples, -1), axis=1)
    lo, hi = np.percentile(meds, [2.5, 97.5])
    return [round(float(lo), 2), round(float(hi), 2)]


def evaluate(
    model: str, conditions: str = "C", time_limit_s: float = 300.0, seed: int = 0, progress: bool = True, profile: str = "improved",
    ci_resamples: int = 0,
) -> dict:
    m = f"onnx:{model}"
    pairings = {
        "partner_sca": [([m, "sca"], [0]), (["sca", m], [1])],
        "partner_self": [([m, m], [0, 1])],
        "sca_with_sca": [(["sca", "sca"], [])],
    }
    results = {}
    jobs = [(name, p, slots) for name, plays in pairings.items() for p, slots in plays]
    by_name: dict[str, tuple[list, list]] = {name: ([], []) for name in pairings}
    runs: dict[str, list[list[float]]] = {name: [] for name in pairings}  # completion times per run, row order
    for name, policies, slots in tqdm(jobs, desc="evaluate", unit="pairing", disable=not progress):
        trials = run_trials(policies, conditions=conditions, time_limit_s=time_limit_s, seed=seed, profile=profile)
        by_name[name][0].extend(trials)
        by_name[name][1].extend([slots] * len(trials))
        runs[name].append([t["duration_s"] if t["contained"] else time_limit_s for t in trials])
    for name, (trials, slots) in by_name.items():
        results[name] = summarise(trials, slots, time_limit_s)
        if ci_resamples:
            results[name]["median_ci95_s"] = median_ci(runs[name], ci_resamples, seed)
    if ci_resamples:
        results["median_ci"] = {"method": "percentile bootstrap over the file's rows (a row's trials together)", "resamples": ci_resamples, "seed": seed}
    results["conditions"] = conditions
    results["time_limit_s"] = time_limit_s
    results["profile"] = profile
    # The figures hold for the keep-or-switch period the card names now (`corral.train retime` changes it).
    card = json.loads(card_path(Path(model)).read_text())
    if card.get("observation", {}).get("version") == LAYOUT_VERSION_V2:
        results["decision_period_s"] = decision_period(card)
    return results


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="path of an .onnx policy (its card beside it)")
    ap.add_argument("--conditions", default="C", help="A, B, C (shipped files) or a path")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", default="improved", help="the model's rules: improved (the shipped models' training rules) or thesis")
    ap.add_argument("--ci", type=int, default=0, metavar="N", help="a 95%% interval of each median from N bootstrap resamples of the rows (e.g. 10000)")
    ap.add_argument("--write-card", action="store_true", help="store the results in the model's card under `evaluation`")
    args = ap.parse_args(argv)
    if args.ci < 0:
        raise SystemExit("--ci: a number of resamples, 0 for none")
    results = evaluate(args.model, args.conditions, args.time_limit, args.seed, profile=args.profile, ci_resamples=args.ci)
    for name in ("partner_sca", "partner_self", "sca_with_sca"):
        r = results[name]
        agree = "" if r["sca_agreement"] is None else f"  SCA agreement {r['sca_agreement']:.1%} (at events {r['sca_agreement_events']:.1%})"
        ci = f" (95% CI {r['median_ci95_s'][0]:.1f}-{r['median_ci95_s'][1]:.1f})" if "median_ci95_s" in r else ""
        print(f"{name:>13}: {r['trials']:3d} trials  success {r['success_rate']:.1%}  median {r['median_completion_s']:.1f} s{ci}{agree}")
    if args.write_card:
        path = card_path(Path(args.model))
        card = json.loads(path.read_text())
        card["evaluation"] = results
        path.write_text(json.dumps(card, indent=2) + "\n")
    print(json.dumps(results))
    return results


if __name__ == "__main__":
    main()
