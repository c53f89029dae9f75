"""How much `plan`'s choices depend on seeing the exact future.

    python -m corral.train teacher-noise --variants '[{"rollout_noise": 0.005}, {"rollout_noise": 0.02}]' --decisions 1500

Steps one event environment (HS, beside SCA) with the exact `plan` as the teacher and, on
the same seed and the same actions, one more environment per variant whose `plan` rolls
out with a little TA velocity noise (`PlanParams::rollout_noise`, m/s per sqrt(s);
`samples`: rollouts per candidate, averaged). At every decision it reports how often
each variant picks what the exact `plan` picks, the same where the exact pick is better
than the runner-up by more than a second, and what the variant's picks cost by the exact
rollouts (regret, s per decision, capped as in distillation). A learner that sees only
the present cannot do better than a teacher that sees the future through such noise.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from tqdm import tqdm

from .._corral import EventVecEnv
from .dagger import regret_table


def measure(variants: list[dict], decisions: int = 1500, worlds: int = 8, conditions: str = "random:50000:77", seed: int = 77) -> list[dict]:
    envs = []
    for v in [{}, *variants]:
        e = EventVecEnv("hs", worlds, [conditions], seed=seed)
        e.teacher_plan = json.dumps(v)
        envs.append(e)
    stats = [{"variant": json.loads(e.teacher_plan), "decisions": 0, "agree": 0, "clear": 0, "agree_clear": 0, "regret_s": 0.0} for e in envs[1:]]
    with tqdm(total=decisions, desc="decisions", unit="decision") as bar:
        while stats[0]["decisions"] < decisions:
            labels = [e.teacher_labels("plan") for e in envs]
            dec = envs[0].observe()["deciding"]
            exact, costs = labels[0][0][dec], labels[0][1][dec]
            regret = regret_table(costs)
            ranked = np.sort(costs, 1)
            clear = (ranked[:, 1] - ranked[:, 0]) > 1.0  # inf - x is inf: a single allowed TA is clear
            for s, (a, _) in zip(stats, labels[1:]):
                pick = a[dec]
                s["decisions"] += len(pick)
                s["agree"] += int((pick == exact).sum())
                s["clear"] += int(clear.sum())
                s["agree_clear"] += int((pick == exact)[clear].sum())
                s["regret_s"] += float(regret[np.arange(len(pick)), pick].sum())
            for e in envs:
                e.step(labels[0][0])
            bar.update(int(dec.sum()))
    return [
        {
            "variant": s["variant"],
            "decisions": s["decisions"],
            "agreement": round(s["agree"] / s["decisions"], 4),
            "agreement_where_clear": round(s["agree_clear"] / max(1, s["clear"]), 4),
            "clear_decisions": s["clear"],
            "regret_s_per_decision": round(s["regret_s"] / s["decisions"], 3),
        }
        for s in stats
    ]


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m corral.train teacher-noise", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default='[{"rollout_noise": 0.005}, {"rollout_noise": 0.02}, {"rollout_noise": 0.1}]',
                    help="JSON list of PlanParams overrides, each compared with the exact plan")
    ap.add_argument("--decisions", type=int, default=1500)
    ap.add_argument("--worlds", type=int, default=8)
    ap.add_argument("--conditions", default="random:50000:77")
    ap.add_argument("--seed", type=int, default=77)
    args = ap.parse_args(argv)
    variants = json.loads(args.variants)
    if not isinstance(variants, list) or not variants or not all(isinstance(v, dict) for v in variants):
        raise SystemExit("--variants: expected a non-empty JSON list of objects")
    rows = measure(variants, args.decisions, args.worlds, args.conditions, args.seed)
    for r in rows:
        print(json.dumps(r))
    return rows


if __name__ == "__main__":
    main()
