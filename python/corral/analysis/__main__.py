"""`python -m corral.analysis COMMAND ...` (see `--help`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd


def _xy(path: str, agent: str | None = None) -> np.ndarray:
    """The path in a CSV: its x,y columns (one row per point), one agent's rows of a file
    with an `agent` column (`corral simulate --out`'s trial_NNN.csv: `--agent h0`; a file
    with several agents and no `--agent` is refused, not mixed), or a mean human
    trajectory's p1xpos,p1zpos."""
    df = pd.read_csv(path)
    cols = {c.strip().lower(): c for c in df.columns}
    if "agent" in cols:
        names = list(dict.fromkeys(df[cols["agent"]].astype(str)))
        if agent is None:
            if len(names) > 1:
                raise SystemExit(f"{path}: rows of {len(names)} agents ({', '.join(names[:8])}); say which with --agent (e.g. --agent {names[0]})")
        elif agent not in names:
            raise SystemExit(f"{path}: no agent {agent!r} (agents: {', '.join(names[:12])})")
        else:
            df = df[df[cols["agent"]].astype(str) == agent]
    elif agent is not None:
        raise SystemExit(f"{path}: --agent {agent} given, but the file has no agent column")
    if "x" in cols and "y" in cols:
        return df[[cols["x"], cols["y"]]].to_numpy(float)
    if "p1xpos" in cols and "p1zpos" in cols:  # a mean human trajectory
        return df[[cols["p1xpos"], cols["p1zpos"]]].to_numpy(float)
    raise SystemExit(f"{path}: expected columns x,y")


def cmd_similarity(a) -> None:
    from .similarity import measures

    print(json.dumps(measures(_xy(a.a, a.agent or a.agent_a), _xy(a.b, a.agent or a.agent_b))))


def cmd_report(a) -> None:
    from .report import report

    s = report(a.path, a.out, a.max_figures, a.include_interrupted, a.overlap_stride)
    print(json.dumps({k: s[k] for k in ("trials", "herders", "seconds")} | {"out": str(a.out), "figures": len(s["figures"])}))


def cmd_policies(a) -> None:
    from . import data, policies
    from .report import _md

    trials = [t for t in data.load(a.path) if a.include_interrupted or t.outcome != "interrupted"]
    res = policies.score(trials, herders=a.herders, min_targets=a.min_targets, collinear_deg=a.collinear_deg)
    print(f"{res['trials']} engagement orders from {len(trials)} trials; scoring the 36 policies took {res['seconds'] * 1e3:.2f} ms\n")
    print(_md(res["table"][["policy", "excl_n", "excl_p", "non_excl_n", "non_excl_p"]]))
    if a.orders:
        for (key, h), obs in zip(res["pairs"], res["observed"]):
            print(f"{key} herder {h}: observed {obs}")


def _means(a):
    from . import data, refdata

    if a.means:
        means = data.load_mean_trajectories(a.means)
        if not means:
            raise SystemExit(f"--means {a.means}: no MEAN_HUMAN_Trial_ID_*.csv there")
    else:
        means = refdata.mean_trajectories()
    if a.trials:
        keep = {int(x) for x in a.trials.split(",")}
        if keep - set(means):
            raise SystemExit(f"--trials: no mean trajectory of trial {', '.join(map(str, sorted(keep - set(means))))} "
                             f"(there are: {', '.join(map(str, sorted(means)))})")
        means = {k: v for k, v in means.items() if k in keep}
    return means


def cmd_simerror(a) -> None:
    from .fit import sim_error

    rows, items = [], []
    for tid, mean in sorted(_means(a).items()):
        r = sim_error(tid, mean, json.loads(a.params) if a.params else None, start=a.start, trim=a.trim)
        rows.append({k: r[k] for k in ("trial_id", "error_m", "path_length_m", "outcome", "duration_s")})
        items.append({"trial_id": tid, "mean": mean, "sim": r["path"], "target": r["target"], "error_m": r["error_m"]})
    df = pd.DataFrame(rows)
    if a.figure:
        from .figures import sim_vs_mean_grid

        sim_vs_mean_grid(Path(a.figure).parent, Path(a.figure).stem,
                         f"SCA simulation vs mean human path (start {a.start}): mean DTW/1000 {df['error_m'].mean():.2f} m", items)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"mean error {df['error_m'].mean():.3f} m (start {a.start}, trim {a.trim}); thesis: sim 4.84 m, 90th-percentile human 6.46 m")


def cmd_fit(a) -> None:
    from .fit import fit

    t0 = time.perf_counter()
    rep = fit(_means(a), n_starts=a.starts, seed=a.seed, maxiter=a.maxiter, start=a.start,
              log=lambda s: print(s, file=sys.stderr, flush=True))
    for st in rep["stages"]:
        print(json.dumps({"stage": st["names"], "summary": st["summary"],
                          "per_trial": {k: {"median": v["median"], "iqr": v["iqr"]} for k, v in st["per_trial"].items()}}))
    print(json.dumps({"params": rep["params"], "seconds": time.perf_counter() - t0}))
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=1, default=float))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m corral.analysis", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("similarity", help="DTW, Fréchet, Hausdorff of two paths (CSV with x,y)")
    s.add_argument("a")
    s.add_argument("b")
    s.add_argument("--agent", help="the agent of both files with an agent column (corral simulate --out: h0, h1, t0, ...)")
    s.add_argument("--agent-a", help="the agent of the first file")
    s.add_argument("--agent-b", help="the agent of the second file")
    s.set_defaults(f=cmd_similarity)
    s = sub.add_parser("report", help="figures and summary tables for a whole export")
    s.add_argument("path", help="export folder (tidy/jsonl/unity), corral simulate --out folder, or recordings")
    s.add_argument("--out", required=True, type=Path)
    s.add_argument("--max-figures", type=int, default=12, help="conditions drawn (trajectories + trace maps)")
    s.add_argument("--include-interrupted", action="store_true", help="keep trials that were interrupted")
    s.add_argument("--overlap-stride", type=int, default=1,
                   help="engagement series keep every k-th tick (1 = 50 Hz, exact; 5 = 10 Hz, ~25x faster on long studies)")
    s.set_defaults(f=cmd_report)
    s = sub.add_parser("policies", help="the 36 offline policies scored on recorded engagement orders (table 5.1)")
    s.add_argument("path")
    s.add_argument("--herders", default="human", choices=["human", "artificial", "all"])
    s.add_argument("--min-targets", type=int, default=2)
    s.add_argument("--collinear-deg", type=float, default=18.9)
    s.add_argument("--orders", action="store_true", help="print each observed order")
    s.add_argument("--include-interrupted", action="store_true", help="keep trials that were interrupted")
    s.set_defaults(f=cmd_policies)
    for name, f, h in (("simerror", cmd_simerror, "simulated (SCA) vs mean human paths: DTW/1000 per trial"),
                       ("fit", cmd_fit, "SLSQP fit of the DPMP parameters to the mean human paths")):
        s = sub.add_parser(name, help=h)
        s.add_argument("--means", help="folder of MEAN_HUMAN_Trial_ID_*.csv (default: the 12 the package ships, trials 6-17)")
        s.add_argument("--trials", help="comma-separated trial ids (default: all)")
        s.add_argument("--start", default="mean-trajectory", choices=["mean-trajectory", "tangent-50-200", "condition"])
        s.set_defaults(f=f)
        if name == "simerror":
            s.add_argument("--trim", default="last-influence", choices=["last-influence", "drop-20%"])
            s.add_argument("--figure", help="also draw every trial into FILE (.png and .svg beside it)")
            s.add_argument("--params", help='thesis-named DPMP parameters as JSON, e.g. \'{"c1": 0.27}\' (default: the thesis values)')
        else:
            s.add_argument("--starts", type=int, default=10)
            s.add_argument("--seed", type=int, default=0)
            s.add_argument("--maxiter", type=int, default=30)
            s.add_argument("--json", help="write the full fit report here")
    a = p.parse_args(argv)
    a.f(a)


if __name__ == "__main__":
    main()
