"""The AAs beside a human-like partner: ch. 7's trajectory and decision overlap, and team times.

    python -m corral.analysis.humanlike [--conditions random:60:7301] [--refs 21] [--partners 10]
        [--aas heuristic,hs-drl,sp-drl] [--profile improved] [--stride 5] [--models DIR] [--out DIR]

Ch. 7 compared its three AAs (heuristic, HS-DRL, SP-DRL) with *people*: each AA played
beside participants, and its trajectory and its target choices were scored against what
human-human pairs did on the same starts (binary-trace overlap: heuristic − HS +.071,
HS − SP +.049; decision overlap at 5 TAs: heuristic − HS +.029, HS − SP +.022). Corral has
no participants' raw data, so the human here is sim's human-like herder (`humanlike`:
the DPMP of ch. 4 with a reaction delay, heading noise, and each trial's target-choice rule
drawn from the shares of table 5.1).

For every row of a fresh two-herder set (`random:N:SEED`, 3–5 TAs, seeds never tuned on):

- **The human reference:** `--refs` human-like pairs (the thesis' 21 human-human pairs),
  each with its own seed. Per herder slot their paths make the binary trace map (5 m bins,
  sqrt of the sample counts > 10, `traces.py`), and their engagement series the decision
  reference.
- **Each AA beside a human-like partner:** the AA in slot s, a human-like herder in the
  other, `--partners` times (a fresh partner seed each: the participants of ch. 7). The AA's
  path is scored by its binary trace on slot s's map, its engagement series by decision
  overlap (`overlap.py`, the published code's convention and the thesis') with every
  reference pair's slot s, averaged; and the team's completion time.
- **The human-like herders themselves** (`humanlike` in the tables): each reference pair's
  slot s scored against the map of the other pairs (leave-one-out, ch. 6.2.1's surrogate),
  and against the other pairs' series: the scores a human gets, for scale.

A unit is a row and a slot (scores averaged over the partners); contrasts are paired over
units (t-test, two-sided, and a 95 % interval). Writes `plays.csv`, `units.csv`,
`summary.csv`, `contrasts.csv`, `times.csv`, `summary.md`, `meta.json` and
`humanlike.png/.svg` into `--out`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from . import overlap, refdata, traces
from .aa_overlap import MODELS, play, policy_of

OUT = (refdata.checkout() or Path()) / "runs" / "humanlike"
AAS = ("heuristic", "hs-drl", "sp-drl")
REF_SEED = 1_000
"""Reference pair k plays with seed REF_SEED + k; partner m with PARTNER_SEED + m: never the same human."""
PARTNER_SEED = 2_000

THESIS = {
    "binary": {("heuristic", "hs-drl"): 0.071, ("hs-drl", "sp-drl"): 0.049, ("heuristic", "sp-drl"): 0.121},
    "decision_5": {("heuristic", "hs-drl"): 0.029, ("hs-drl", "sp-drl"): 0.022, ("heuristic", "sp-drl"): 0.051},
}
"""Ch. 7.3.1-7.3.2: the contrasts between the AAs with people (binary trace over all TA counts;
decision overlap at 5 TAs)."""


def _series(p: dict, slot: int, stride: int) -> dict:
    h, t = p["herders"][::stride, slot], p["targets"][::stride]
    return {"onehot": overlap.engagement_onehot(h, t), "ids": overlap.engagement_ids(h, t)}


def _decision(a: dict, refs: list[dict]) -> dict:
    """Mean decision overlap of series `a` with each of `refs` (both conventions)."""
    code = [overlap.overlap_code(a["ids"], r["ids"]) for r in refs]
    thesis = [overlap.overlap_thesis(a["onehot"], r["onehot"]) for r in refs]
    return {"decision_code": float(np.mean(code)), "decision_thesis": float(np.mean(thesis))}


def run(conditions: str = "random:60:7301", aas=AAS, refs: int = 21, partners: int = 10, profile: str = "improved",
        stride: int = 5, time_limit_s: float = 300.0, models: Path | None = MODELS, progress: bool = True) -> dict:
    """Plays and scores everything; returns {"plays": DataFrame (one row per herder scored), "seconds"}."""
    if refs < 2:
        raise ValueError("--refs must be at least 2 (the human-like herders are scored leave-one-out)")
    if partners < 1:
        raise ValueError("--partners must be at least 1")
    t0 = time.perf_counter()
    kw = dict(conditions=conditions, time_limit_s=time_limit_s, profile=profile)
    ref_plays: list[dict[int, dict]] = []
    for k in tqdm(range(refs), desc="human-like pairs", unit="set", disable=not progress):
        ref_plays.append({p["trial_id"]: p for p in play(["humanlike", "humanlike"], seed=REF_SEED + k, **kw)})
    tids = sorted(ref_plays[0])
    if not tids:
        raise ValueError(f"{conditions}: no two-herder rows to play")
    rows = []
    maps, ref_series = {}, {}
    for tid in tids:
        for slot in (0, 1):
            paths = [rp[tid]["herders"][:, slot] for rp in ref_plays]
            maps[tid, slot] = traces.binary_map(traces.weighted_map(paths))
            ref_series[tid, slot] = [_series(rp[tid], slot, stride) for rp in ref_plays]
            loo = traces.leave_one_out(paths)
            for k, rp in enumerate(ref_plays):
                p = rp[tid]
                others = ref_series[tid, slot][:k] + ref_series[tid, slot][k + 1:]
                rows.append({"trial_id": tid, "n_targets": p["targets"].shape[1], "slot": slot, "aa": "humanlike",
                             "policy": p["policies"][slot], "partner": k, "partner_policy": p["policies"][1 - slot],
                             "outcome": p["outcome"], "duration_s": p["duration_s"], "binary": loo[k]["binary"]}
                            | _decision(ref_series[tid, slot][k], others))
    jobs = [(aa, slot, m) for aa in aas for slot in (0, 1) for m in range(partners)]
    for aa, slot, m in tqdm(jobs, desc="AAs beside a human-like partner", unit="set", disable=not progress):
        policies = ["humanlike", "humanlike"]
        policies[slot] = policy_of(aa, models)
        for p in play(policies, seed=PARTNER_SEED + m, **kw):
            tid = p["trial_id"]
            rows.append({"trial_id": tid, "n_targets": p["targets"].shape[1], "slot": slot, "aa": aa,
                         "policy": p["policies"][slot], "partner": m, "partner_policy": p["policies"][1 - slot],
                         "outcome": p["outcome"], "duration_s": p["duration_s"],
                         "binary": traces.binary_trace(p["herders"][:, slot], maps[tid, slot])}
                        | _decision(_series(p, slot, stride), ref_series[tid, slot]))
    return {"plays": pd.DataFrame(rows), "seconds": time.perf_counter() - t0}


MEASURES = ("binary", "decision_code", "decision_thesis")


def units(plays: pd.DataFrame) -> pd.DataFrame:
    """One row per AA x row x slot: each measure averaged over the partners."""
    return plays.groupby(["aa", "trial_id", "slot", "n_targets"], sort=False)[list(MEASURES)].mean().reset_index()


def _ci(v: np.ndarray) -> tuple[float, float, float]:
    """Mean, SE and the 95 % half-width (t) of `v`."""
    from scipy import stats

    n = len(v)
    if n < 2:
        return float(np.mean(v)) if n else np.nan, np.nan, np.nan
    se = float(np.std(v, ddof=1) / np.sqrt(n))
    return float(np.mean(v)), se, float(stats.t.ppf(0.975, n - 1) * se)


def summarise(u: pd.DataFrame) -> pd.DataFrame:
    """Mean, SE and 95 % half-width per AA and TA count (and over all), each measure."""
    out = []
    for nt, g in pd.concat([u, u.assign(n_targets="all")]).groupby("n_targets", sort=False):
        for aa, ga in g.groupby("aa", sort=False):
            row = {"n_targets": nt, "aa": aa, "n": len(ga)}
            for m in MEASURES:
                row[f"{m}_mean"], row[f"{m}_se"], row[f"{m}_ci95"] = _ci(ga[m].to_numpy())
            out.append(row)
    return _sorted(pd.DataFrame(out))


def _sorted(df: pd.DataFrame) -> pd.DataFrame:
    order = {a: i for i, a in enumerate(("humanlike",) + AAS)}
    df = df.assign(_nt=df.n_targets.map(lambda v: 99 if v == "all" else int(v)), _aa=df.aa.map(lambda a: order.get(a, 98)))
    return df.sort_values(["_nt", "_aa"]).drop(columns=["_nt", "_aa"]).reset_index(drop=True)


def contrasts(u: pd.DataFrame, pairs=(("heuristic", "hs-drl"), ("hs-drl", "sp-drl"), ("heuristic", "sp-drl"))) -> pd.DataFrame:
    """AA a − AA b on the same rows and slots: mean, 95 % interval, paired t-test p."""
    from scipy import stats

    out = []
    for nt, g in pd.concat([u, u.assign(n_targets="all")]).groupby("n_targets", sort=False):
        for a, b in pairs:
            x = g[g.aa == a].set_index(["trial_id", "slot"])
            y = g[g.aa == b].set_index(["trial_id", "slot"])
            idx = x.index.intersection(y.index)
            if len(idx) < 2:
                continue
            row = {"n_targets": nt, "contrast": f"{a} - {b}", "n": len(idx)}
            for m in MEASURES:
                d = (x.loc[idx, m] - y.loc[idx, m]).to_numpy()
                row[f"{m}_mean"], _, row[f"{m}_ci95"] = _ci(d)
                row[f"{m}_p"] = float(stats.ttest_rel(x.loc[idx, m], y.loc[idx, m]).pvalue) if d.std() > 0 else np.nan
            out.append(row)
    return pd.DataFrame(out)


def times(plays: pd.DataFrame) -> pd.DataFrame:
    """Per AA (the human-like pairs too): the team's completion times over every play."""
    out = []
    for aa, g in plays.groupby("aa", sort=False):
        g = g.drop_duplicates(["trial_id", "partner"]) if aa == "humanlike" else g
        d = g.duration_s.to_numpy()
        mean, _, ci = _ci(d)
        out.append({"aa": aa, "plays": len(g), "contained": float((g.outcome == "contained").mean()),
                    "timeouts": int((g.outcome != "contained").sum()), "median_s": float(np.median(d)), "mean_s": mean,
                    "mean_ci95_s": ci, "p90_s": float(np.percentile(d, 90)), "max_s": float(d.max())})
    return _sorted(pd.DataFrame(out).assign(n_targets="all")).drop(columns="n_targets")


def markdown(summary: pd.DataFrame, con: pd.DataFrame, tim: pd.DataFrame, meta: dict) -> str:
    f = lambda v, d=3: "—" if pd.isna(v) else f"{v:+.{d}f}"  # noqa: E731
    g = lambda v, d=3: "—" if pd.isna(v) else f"{v:.{d}f}"  # noqa: E731
    md = [f"# AAs beside a human-like partner ({meta['conditions']}, {meta['profile']}, {meta['refs']} reference pairs, "
          f"{meta['partners']} partners per AA and slot; {meta['seconds']:.0f} s)\n",
          "| TAs | AA | units | binary trace | decision overlap (code) | decision overlap (thesis conv.) |",
          "|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        md.append(f"| {r.n_targets} | {r.aa} | {r.n} | {g(r.binary_mean)} ± {g(r.binary_ci95)} | "
                  f"{g(r.decision_code_mean)} ± {g(r.decision_code_ci95)} | {g(r.decision_thesis_mean, 6)} |")
    md += ["\nPaired contrasts (mean, 95 % interval, p), and the thesis' with people:\n",
           "| TAs | contrast | units | binary trace | p | thesis | decision (code) | p | thesis (5 TAs) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in con.itertuples():
        key = tuple(r.contrast.split(" - "))
        thb = THESIS["binary"].get(key) if r.n_targets == "all" else None
        thd = THESIS["decision_5"].get(key) if r.n_targets == 5 else None
        md.append(f"| {r.n_targets} | {r.contrast} | {r.n} | {f(r.binary_mean)} ± {g(r.binary_ci95)} | {g(r.binary_p, 2)} | "
                  f"{f(thb) if thb else ''} | {f(r.decision_code_mean)} ± {g(r.decision_code_ci95)} | "
                  f"{g(r.decision_code_p, 2)} | {f(thd) if thd else ''} |")
    md += ["\nThe team's completion times (every play):\n",
           "| AA | plays | contained | timeouts | median, s | mean ± 95 %, s | p90, s | max, s |", "|---|---|---|---|---|---|---|---|"]
    for r in tim.itertuples():
        md.append(f"| {r.aa} | {r.plays} | {r.contained:.3f} | {r.timeouts} | {r.median_s:.1f} | {r.mean_s:.1f} ± "
                  f"{r.mean_ci95_s:.1f} | {r.p90_s:.1f} | {r.max_s:.1f} |")
    return "\n".join(md) + "\n"


def figure(summary: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summary[summary.n_targets != "all"]
    aas = [a for a in ("humanlike",) + AAS if a in set(s.aa)]
    nts = sorted(set(s.n_targets))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    for ax, m, label in ((axes[0], "binary", "binary trace"), (axes[1], "decision_code", "decision overlap (code)")):
        w = 0.8 / len(aas)
        for i, aa in enumerate(aas):
            r = s[s.aa == aa].set_index("n_targets").reindex(nts)
            ax.bar(np.arange(len(nts)) + i * w, r[f"{m}_mean"], w, yerr=r[f"{m}_ci95"], label=aa, capsize=2)
        ax.set_xticks(np.arange(len(nts)) + 0.4 - w / 2, [f"{n} TAs" for n in nts])
        lo = np.nanmin(s[f"{m}_mean"] - s[f"{m}_ci95"].fillna(0))
        ax.set_ylim(max(0.0, lo - 0.05), 1.0)
        ax.set_title(label)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(aas), fontsize=8, frameon=False)
    fig.suptitle("Beside a human-like partner: overlap with human-like pairs (95 % intervals)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    paths = [out / "humanlike.png", out / "humanlike.svg"]
    for p in paths:
        fig.savefig(p, dpi=120)
    plt.close(fig)
    return paths


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.analysis.humanlike", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--conditions", default="random:60:7301", help="two-herder rows: random:N:SEED (fresh starts), C or a path")
    ap.add_argument("--aas", default=",".join(AAS), help="comma-separated: heuristic, plan, or model names in --models")
    ap.add_argument("--refs", type=int, default=21, help="human-like reference pairs per row (the thesis' 21 pairs)")
    ap.add_argument("--partners", type=int, default=10, help="human-like partners per AA, row and slot")
    ap.add_argument("--profile", default="improved")
    ap.add_argument("--stride", type=int, default=5, help="every k-th tick of the engagement series (5: 10 Hz)")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--models", type=Path, default=MODELS, help="folder of NAME.onnx (default: the checkout's models/)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--no-figure", action="store_true")
    a = ap.parse_args(argv)
    aas = [x.strip() for x in a.aas.split(",") if x.strip()]
    learned = [x for x in aas if x not in ("heuristic", "plan")]
    if learned and a.models is None:
        ap.error(f"{', '.join(learned)}: the ONNX models are not shipped with the package: pass --models DIR")
    missing = [f"{x}.onnx" for x in learned if not (a.models / f"{x}.onnx").is_file()]
    if missing:
        ap.error(f"--models {a.models}: no {', '.join(missing)}")
    try:
        res = run(a.conditions, aas, a.refs, a.partners, a.profile, a.stride, a.time_limit, a.models)
    except ValueError as e:
        ap.error(str(e))
    plays = res["plays"]
    u = units(plays)
    summary, con, tim = summarise(u), contrasts(u, list(itertools.combinations(aas, 2))), times(plays)
    meta = {"conditions": a.conditions, "profile": a.profile, "refs": a.refs, "partners": a.partners, "stride": a.stride,
            "time_limit_s": a.time_limit, "aas": aas, "rows": int(plays.trial_id.nunique()), "seconds": round(res["seconds"], 1)}
    a.out.mkdir(parents=True, exist_ok=True)
    plays.to_csv(a.out / "plays.csv", index=False)
    u.to_csv(a.out / "units.csv", index=False)
    summary.to_csv(a.out / "summary.csv", index=False)
    con.to_csv(a.out / "contrasts.csv", index=False)
    tim.to_csv(a.out / "times.csv", index=False)
    (a.out / "summary.md").write_text(markdown(summary, con, tim, meta))
    (a.out / "meta.json").write_text(json.dumps(meta, indent=1))
    figs = [] if a.no_figure else figure(summary, a.out)
    print((a.out / "summary.md").read_text())
    return {"plays": plays, "summary": summary, "contrasts": con, "times": tim, "meta": meta,
            "figures": [str(f) for f in figs]}


if __name__ == "__main__":
    main()
