"""`python -m corral.analysis report EXPORT_DIR --out DIR`: every measure of the thesis on
a whole study, per condition and per AA type, with figures and a summary table.

Per herder of every trial: outcome, duration, path length (trimmed at the last influence),
DTW/1000 error from the condition's mean *reference* path and coverage of its 90 % band,
binary and weighted traces, and target-selection overlap with every human of the same
condition (both conventions). The reference set of a condition is its human herders when
it has at least two, else every herder (an all-AA study is compared with itself). Humans
are scored against leave-one-group-out maps and means (their own participant/room left out);
AAs against the whole human reference.

Writes `herders.csv` (one row per herder), `summary.csv` / `summary.md` (per condition x
AA type x herder kind, then overall), `policies.csv` (table 5.1 on the multi-target trials),
`report.json`, and figures under `figures/` (PNG + SVG).
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd

from . import data, figures, overlap, policies, refdata, traces
from .trajectories import N_POINTS, band_halfwidth, condition_summary, coverage, human_path, mean_trajectory, path_length, resample
from .similarity import dtw


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in s).strip("_")


def _contained(t: data.Trial) -> bool:
    if t.outcome:
        return t.outcome == "contained"
    return bool(t.contained[-1].all())


def analyse(trials: list[data.Trial], out: Path, max_figures: int = 12, overlap_stride: int = 1) -> dict:
    """Per condition and herder slot (player position): the reference paths, their mean and
    band, traces and overlaps; one row per herder; figures for the first `max_figures`
    conditions. Single-herder iniExperimentA trials 6-17 are also scored against the
    thesis' published mean human path (`error_vs_thesis_mean_m`; the package ships them,
    `refdata.py`)."""
    out = Path(out)
    published = refdata.mean_trajectories()
    figdir = out / "figures"
    by_cond: dict[str, list[data.Trial]] = defaultdict(list)
    for t in trials:
        by_cond[t.condition].append(t)
    rows = []
    table41 = []
    pair_cache: dict[tuple, dict] = {}

    def pair_overlap(x, u) -> dict:
        # DTW is symmetric: each unordered pair once. `overlap_stride` > 1 keeps every k-th tick.
        key = tuple(sorted([(x["trial"].key, x["h"]), (u["trial"].key, u["h"])]))
        if key not in pair_cache:
            k = overlap_stride
            pair_cache[key] = overlap.overlap(x["trial"].herder(x["h"])[::k], x["trial"].targets[::k],
                                              u["trial"].herder(u["h"])[::k], u["trial"].targets[::k])
        return pair_cache[key]

    figs: list[str] = []
    n_fig = 0
    for cond, ts in sorted(by_cond.items(), key=lambda kv: kv[0]):
        herders = []
        for t in ts:
            for h, k in enumerate(t.kinds):
                path, tm = human_path(t, h)
                herders.append({"trial": t, "h": h, "kind": k, "path": path, "time": tm,
                                "res": resample(path, time=tm), "aa": (t.policies[h] if k == "artificial" else "human") or "artificial"})
        drawn = {"humans": [], "aas": [], "means": []}
        for slot in sorted({x["h"] for x in herders}):
            here = [x for x in herders if x["h"] == slot]
            humans = [x for x in here if x["kind"] == "human"]
            ref = humans if len(humans) >= 2 else here
            ref_label = "human" if ref is humans else "all herders"
            groups = [x["trial"].group or x["trial"].key for x in ref]
            counts = {id(x): traces.counts(x["path"]) for x in ref}
            total = np.sum(list(counts.values()), axis=0) if ref else np.zeros(traces.SHAPE)
            mean = mean_trajectory([x["res"] for x in ref]) if len(ref) >= 2 else None
            hw = band_halfwidth([x["res"] for x in ref], mean) if mean is not None else None
            for x in here:
                t = x["trial"]
                in_ref = any(x is r for r in ref)
                # Leave the herder's own group out of the maps and mean it is scored against.
                if in_ref and len(set(groups)) > 1:
                    g = t.group or t.key
                    others = [r for r, gg in zip(ref, groups) if gg != g]
                    w = np.sqrt(total - np.sum([counts[id(r)] for r, gg in zip(ref, groups) if gg == g], axis=0))
                    m = mean_trajectory([r["res"] for r in others])
                    mhw = band_halfwidth([r["res"] for r in others], m) if len(others) >= 2 else hw
                else:
                    w, m, mhw = np.sqrt(total), mean, hw
                scored = len(ref) >= 2 and (not in_ref or len(set(groups)) > 1)
                row = {
                    "condition": cond, "slot": slot, "trial": t.key, "herder": x["h"], "kind": x["kind"], "herder_type": x["aa"],
                    "trial_aa_type": t.aa_type, "profile": t.profile, "group": t.group, "n_targets": t.n_targets, "outcome": t.outcome or "",
                    "contained": _contained(t), "duration_s": float(t.time[-1] - t.time[0]),
                    "path_length_m": path_length(x["path"]),
                    "error_m": dtw(x["res"], m) / N_POINTS if scored else np.nan,
                    "coverage": coverage(x["res"], m, mhw) if scored else np.nan,
                    "binary_trace": traces.binary_trace(x["path"], traces.binary_map(w)) if scored else np.nan,
                    "weighted_trace": traces.weighted_trace(x["path"], w) if scored else np.nan,
                    "reference": ref_label,
                }
                src, _, cid = cond.rpartition("#")
                pm = published.get(int(cid)) if src == "iniExperimentA.csv" and cid.isdigit() and t.herders.shape[1] == 1 else None
                row["error_vs_thesis_mean_m"] = dtw(x["res"], pm) / N_POINTS if pm is not None else np.nan
                # Overlap with every human of the same condition and slot (not itself).
                ov = [pair_overlap(x, u) for u in humans if u is not x]
                row["overlap_thesis"] = float(np.mean([o["thesis"] for o in ov])) if ov else np.nan
                row["overlap_code"] = float(np.mean([o["code"] for o in ov])) if ov else np.nan
                rows.append(row)
            if len(humans) >= 2:  # table 4.1's row: humans vs the slot's first AA
                aa = next((x for x in here if x["kind"] == "artificial"), None)
                cs = condition_summary([x["path"] for x in humans], [x["time"] for x in humans], None if aa is None else aa["path"])
                cs.pop("mean")
                if aa is not None:
                    cs["sim_navigation_time_s"] = float(aa["time"][-1] - aa["time"][0])
                    cs["sim_type"] = aa["aa"]
                table41.append({"condition": cond, "slot": slot, **cs})
            drawn["humans"] += [x["path"] for x in here if x["kind"] == "human"]
            drawn["aas"] += [x["path"] for x in here if x["kind"] == "artificial"]
            if mean is not None:
                drawn["means"].append((mean, hw))
            if n_fig < max_figures and len(ref) >= 2:
                stem = _slug(f"tracemap_{cond}_slot{slot}")
                figs += [str(p.relative_to(out)) for p in figures.trace_maps(
                    figdir, stem, f"{cond} slot {slot}", np.sqrt(total), traces.THRESHOLD,
                    [x["path"] for x in here if x["kind"] == "artificial"] if ref is humans else [])]
        if n_fig < max_figures and herders:
            n_fig += 1
            stem = _slug(f"trajectories_{cond}")
            figs += [str(p.relative_to(out)) for p in figures.trajectories(
                figdir, stem, f"{cond}: {len(ts)} trials", drawn["humans"], drawn["aas"], ts[0].targets[0], drawn["means"])]
    df = pd.DataFrame(rows)
    return {"herders": df, "figures": figs, "table41": pd.DataFrame(table41)}


def summarise(df: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    agg = {
        "trials": ("trial", "nunique"), "herders": ("trial", "size"), "contained": ("contained", "mean"),
        "duration_s_median": ("duration_s", "median"), "path_length_m_mean": ("path_length_m", "mean"),
        "path_length_m_sd": ("path_length_m", "std"), "error_m_mean": ("error_m", "mean"), "coverage_mean": ("coverage", "mean"),
        "binary_trace_mean": ("binary_trace", "mean"), "binary_trace_sd": ("binary_trace", "std"),
        "weighted_trace_mean": ("weighted_trace", "mean"), "overlap_thesis_mean": ("overlap_thesis", "mean"),
        "overlap_code_mean": ("overlap_code", "mean"), "error_vs_thesis_mean_m": ("error_vs_thesis_mean_m", "mean"),
    }
    per = df.groupby(["condition", "slot", "trial_aa_type", "kind", "herder_type"], sort=True).agg(**agg).reset_index()
    overall = df.groupby(["trial_aa_type", "kind", "herder_type"], sort=True).agg(**agg).reset_index()
    return per, overall


def _md(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    fmt = lambda v: ("" if pd.isna(v) else f"{v:.3f}") if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in df.itertuples(index=False)]
    return "\n".join(lines)


def report(path, out, max_figures: int = 12, include_interrupted: bool = False, overlap_stride: int = 1) -> dict:
    """Runs everything on the export (or recordings) at `path`, writing into `out`.
    Interrupted trials (a participant left, the server stopped) are left out unless
    `include_interrupted`."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trials = data.load(path)
    skipped = [t.key for t in trials if t.outcome == "interrupted"]
    if not include_interrupted:
        trials = [t for t in trials if t.outcome != "interrupted"]
    res = analyse(trials, out, max_figures, overlap_stride)
    df = res["herders"]
    df.to_csv(out / "herders.csv", index=False)
    per, overall = summarise(df)
    per.to_csv(out / "summary.csv", index=False)
    overall.to_csv(out / "summary_overall.csv", index=False)
    figs = list(res["figures"])
    t41 = res["table41"]
    if len(t41):
        t41.to_csv(out / "table41.csv", index=False)
    pol = None
    multi = [t for t in trials if t.n_targets >= 2]
    if multi:
        who = "human" if any(k == "human" for t in multi for k in t.kinds) else "artificial"
        pol = policies.score(multi, herders=who)
        pol["table"].to_csv(out / "policies.csv", index=False)
        top = pol["table"][pol["table"]["non_excl_n"] + pol["table"]["excl_n"] > 0].head(15)
        if len(top):
            figs += [str(p.relative_to(out)) for p in figures.bars(
                out / "figures", "policies", f"36 offline policies vs {pol['trials']} {who} engagement orders",
                list(top["policy"]), {"non-exclusive": list(top["non_excl_p"]), "exclusive": list(top["excl_p"])},
                "share of trials predicted exactly", (0, 1), horizontal=True)]
    ov = df.dropna(subset=["overlap_code"])
    if len(ov):
        g = ov.groupby(["kind", "herder_type"]).agg(thesis=("overlap_thesis", "mean"), code=("overlap_code", "mean")).reset_index()
        figs += [str(p.relative_to(out)) for p in figures.bars(
            out / "figures", "overlap", "overlap with the humans of the same condition and slot",
            [f"{a} ({b})" for a, b in zip(g["kind"], g["herder_type"])],
            {"thesis (one-hot / product)": list(g["thesis"]), "code (id / sum)": list(g["code"])}, "overlap",
            (max(0.0, float(min(g["thesis"].min(), g["code"].min())) - 0.05), 1.0))]
    bt = df.dropna(subset=["binary_trace"])
    if len(bt):
        g = bt.groupby(["kind", "herder_type"]).agg(binary=("binary_trace", "mean"), coverage=("coverage", "mean")).reset_index()
        figs += [str(p.relative_to(out)) for p in figures.bars(
            out / "figures", "traces", "binary trace and band coverage (humans: leave-one-out)",
            [f"{a} ({b})" for a, b in zip(g["kind"], g["herder_type"])],
            {"binary trace": list(g["binary"]), "coverage": list(g["coverage"])}, "share", (0, 1.05))]
    md = [f"# Corral analysis report\n\nSource: `{path}` · {len(trials)} trials · {len(df)} herder paths"
          + (f" · {len(skipped)} interrupted trials {'included' if include_interrupted else 'left out'}" if skipped else "") + "\n",
          "Measures as in `python/corral/analysis` (docs/analysis.md), per condition and herder slot (player position): "
          "error = DTW/1000 from the mean reference path (m), "
          "coverage of its 90 % band, binary/weighted traces (5 m bins, sqrt counts, threshold 10), overlap in the thesis' "
          "and the published code's conventions.\n",
          "## Overall (per AA type and herder kind)\n", _md(overall), "\n## Per condition\n", _md(per)]
    if len(t41):
        md += ["\n## Table 4.1 layout (conditions with at least two humans in a slot; 'comp' = the 90th-percentile human by error)\n",
               _md(t41)]
    if pol is not None:
        md += [f"\n## 36 offline policies ({pol['trials']} engagement orders, table 5.1 layout; scoring took {pol['seconds'] * 1e3:.1f} ms)\n",
               _md(pol["table"][["policy", "excl_n", "excl_p", "non_excl_n", "non_excl_p"]])]
    md += ["\n## Figures\n"] + [f"![{f}]({f})" for f in figs if f.endswith(".png")]
    (out / "summary.md").write_text("\n".join(md) + "\n")
    summary = {"source": str(path), "trials": len(trials), "herders": len(df), "figures": figs,
               "policies": None if pol is None else {k: pol[k] for k in ("trials", "other", "policies", "seconds")},
               "seconds": time.perf_counter() - t0}
    (out / "report.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary
