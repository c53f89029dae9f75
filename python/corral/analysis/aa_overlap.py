"""Learned co-herders: target-selection (decision) overlap, thesis ch. 7.3.1.

    python -m corral.analysis.aa_overlap [--out runs/aa-overlap] [--trials 1-24] [--stride 1]
        [--models DIR] [--recordings DIR|none]

Every row of a two-herder condition file (iniExperimentC: 3, 4 or 5 TAs) is played, to
containment or the time limit (300 s), once per AA and herder slot: the AA in that slot
beside an SCA partner (standing in for ch. 7's human co-herder), under the `improved`
rules the shipped models were trained under (`_corral.play_trials`, sim's headless loop).
The AAs: `heuristic` (SCA), `hs-drl` and `sp-drl` (the shipped ONNX models) and `plan`.
Each AA's herder is scored by decision overlap (`overlap.py`, both conventions) against

- **sca**: SCA in the same slot of the SCA+SCA run of the same row. The heuristic AA
  scores exactly 1 here (its run *is* that run); the others score how far their decisions
  take the herder's engagements from SCA's, SCA standing in for "typical human TA
  selections" (ch. 6 found SCA the best predictor of human pairs' selections);
- **human**: every human herder of the reference recordings (`--recordings`) who played the
  same row in the same slot (matched by the TA and herder start positions, not by file
  names), over the recording's own ticks: the AA's series is cut to the recording's length,
  tick k of the recording against tick k of the simulation (both 50 Hz from the trial's start).

The recordings and the ONNX models are not shipped with the package (`refdata.py`): run
from a checkout, `--recordings` and `--models` default to its `reference-data/recordings`
and `models/`; an installed package needs `--recordings DIR` (or `--recordings none`: the
SCA reference alone) and, for the learned AAs, `--models DIR`, and says so.

The summary is the mean per AA and TA count over the experimental rows (trial 7 on, as
ch. 6-7) and the contrast AA - heuristic, as ch. 7.3.1 reports it (HS-DRL -.009 at 4 TAs
and -.029 at 5, SP-DRL -.015 and -.051; 3 TAs: no significant differences, no contrasts).
Also the paired contrasts HS-DRL - SP-DRL and plan - HS-DRL (paired t-test). Writes
`overlap.csv` (one row per AA run x reference), `summary.csv`, `contrasts.csv`,
`humans.csv`, `summary.md`, `meta.json` and `aa_overlap.png/.svg` into `--out`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from . import data, overlap, refdata

RECORDINGS = refdata.recordings()
"""The thesis' Unity recordings where this package runs from a checkout, else None (`refdata.py`)."""
MODELS = refdata.models()
"""The checkout's `models/`, else None: an installed package needs `--models DIR` for the learned AAs."""
OUT = (refdata.checkout() or Path()) / "runs" / "aa-overlap"
"""The checkout's `runs/aa-overlap`, else `./runs/aa-overlap`."""
FIRST_EXPERIMENTAL = 7
"""iniExperimentC's rows 1-6 are practice (reference-data/README.md); the thesis scores 7-24."""

AAS = ("heuristic", "hs-drl", "sp-drl", "plan")

THESIS_CONTRAST = {("hs-drl", 4): -0.009, ("sp-drl", 4): -0.015, ("hs-drl", 5): -0.029, ("sp-drl", 5): -0.051}
"""Ch. 7.3.1: AA - heuristic decision overlap with human-human data (3 TAs: F(2, 59) = 2.93,
p = .061, no contrasts reported)."""

START_TOL_M = 0.5
"""A recording plays a row when its first TA positions equal the row's starts within this."""
SLOT_TOL_M = 1.0
"""... and a recorded herder takes the slot whose start is within this of its first position."""


def policy_of(aa: str, models: Path | None = MODELS) -> str:
    """The `play_trials` policy name of an AA."""
    if aa in ("heuristic", "plan"):
        return {"heuristic": "sca", "plan": "plan"}[aa]
    if models is None:
        raise ValueError(f"{aa}: no models folder (the ONNX models are not shipped with the package): pass --models DIR, "
                         "e.g. a Corral checkout's models/")
    return f"onnx:{Path(models) / (aa + '.onnx')}"


def parse_trials(spec: str | None) -> list[int] | None:
    """`"7-24"`, `"2,3,9"` or `"1-3,9"` -> ids; None or "" -> every row."""
    if not spec:
        return None
    ids: list[int] = []
    for part in spec.split(","):
        lo, _, hi = part.strip().partition("-")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    return ids


def play(policies: list[str], trial_ids: list[int] | None = None, conditions: str = "C", time_limit_s: float = 300.0,
         seed: int = 0, profile: str = "improved") -> list[dict]:
    """`_corral.play_trials`: every herder's and TA's positions at every tick."""
    from .. import _corral

    return _corral.play_trials(policies, conditions=conditions, trial_ids=trial_ids, time_limit_s=time_limit_s,
                               seed=seed, profile=profile)


def series(herder: np.ndarray, targets: np.ndarray, stride: int = 1) -> dict:
    """A herder's engagement series in both conventions, every `stride`-th tick."""
    h, t = herder[::stride], targets[::stride]
    return {"onehot": overlap.engagement_onehot(h, t), "ids": overlap.engagement_ids(h, t)}


def score(a: dict, b: dict) -> dict:
    """Both conventions of `overlap.py` for two series of `series`."""
    return {"overlap_thesis": overlap.overlap_thesis(a["onehot"], b["onehot"]),
            "overlap_code": overlap.overlap_code(a["ids"], b["ids"])}


def _cut(s: dict, n: int) -> dict:
    return {k: v[:n] for k, v in s.items()}


def _order(s: dict) -> str:
    """The engagement order of a series (TA indices as first engaged)."""
    seen: list[int] = []
    for k in s["ids"]:
        if k and k - 1 not in seen:
            seen.append(int(k) - 1)
    return " ".join(map(str, seen))


def match_recordings(recorded: list[data.Trial], played: dict[int, dict]) -> list[dict]:
    """The human herders of `recorded` who played a row of `played` (trial id -> a
    `play_trials` dict): the row whose TA starts equal the recording's first TA positions
    within `START_TOL_M`, the slot whose herder start is within `SLOT_TOL_M` of the human's
    first position. One dict per human: trial_id, slot, key, herder (n, 2), targets (n, T, 2)."""
    out = []
    for rec in recorded:
        for tid, p in played.items():
            t0 = p["targets"][0]
            if t0.shape != rec.targets[0].shape or np.abs(t0 - rec.targets[0]).max() > START_TOL_M:
                continue
            starts = p["herders"][0]
            for h, kind in enumerate(rec.kinds):
                if kind != "human":
                    continue
                d = np.linalg.norm(starts - rec.herders[0, h], axis=1)
                if d.min() <= SLOT_TOL_M:
                    out.append({"trial_id": tid, "slot": int(d.argmin()), "key": rec.key, "herder": rec.herder(h),
                                "targets": rec.targets, "duration_s": float(rec.time[-1] - rec.time[0])})
    return out


def run(conditions: str = "C", trials: list[int] | None = None, aas=AAS, time_limit_s: float = 300.0, stride: int = 1,
        profile: str = "improved", seed: int = 0, models: Path | None = MODELS, recordings: Path | None = RECORDINGS,
        progress: bool = True) -> dict:
    """Plays and scores everything; returns {"overlap": DataFrame (one row per AA run x
    reference), "humans_matched": [...], "seconds": ...}. `recordings` None: no human
    reference."""
    t_start = time.perf_counter()
    kw = dict(conditions=conditions, time_limit_s=time_limit_s, seed=seed, profile=profile)
    ref = {p["trial_id"]: p for p in play(["sca", "sca"], trials, **kw)}
    if not ref:
        raise ValueError(f"{conditions}: no two-herder rows to play")
    humans = match_recordings(data.load_recordings(recordings), ref) if recordings and Path(recordings).is_dir() else []
    for u in humans:
        u["series"] = series(u["herder"], u["targets"], stride)
    ref_series = {tid: [series(p["herders"][:, s], p["targets"], stride) for s in range(2)] for tid, p in ref.items()}
    rows = []
    jobs = [(aa, slot, tid) for aa in aas for slot in (0, 1) for tid in ref]
    for aa, slot, tid in tqdm(jobs, desc="AA beside SCA", unit="trial", disable=not progress):
        policies = ["sca", "sca"]
        policies[slot] = policy_of(aa, models)
        (p,) = play(policies, [tid], **kw)
        mine = series(p["herders"][:, slot], p["targets"], stride)
        base = {"trial_id": tid, "n_targets": p["targets"].shape[1], "aa": aa, "policy": policies[slot], "slot": slot,
                "aa_outcome": p["outcome"], "aa_duration_s": p["duration_s"], "aa_order": _order(mine)}
        r = ref[tid]
        rows.append(base | {"reference": "sca", "reference_key": "sca+sca", "ref_outcome": r["outcome"],
                            "ref_duration_s": r["duration_s"], "ref_order": _order(ref_series[tid][slot]), "ticks_compared":
                            f"{len(mine['ids'])}x{len(ref_series[tid][slot]['ids'])}"} | score(mine, ref_series[tid][slot]))
        for u in humans:
            if (u["trial_id"], u["slot"]) != (tid, slot):
                continue
            n = len(u["series"]["ids"])
            cut = _cut(mine, n)
            rows.append(base | {"reference": "human", "reference_key": u["key"], "ref_outcome": "recording",
                                "ref_duration_s": u["duration_s"], "ref_order": _order(u["series"]), "aa_order": _order(cut),
                                "ticks_compared": f"{len(cut['ids'])}x{n}"} | score(cut, u["series"]))
    return {"overlap": pd.DataFrame(rows), "humans_matched": [{k: u[k] for k in ("trial_id", "slot", "key", "duration_s")}
                                                              for u in humans],
            "stride": stride, "seconds": time.perf_counter() - t_start}


def summarise(df: pd.DataFrame, first_trial: int = FIRST_EXPERIMENTAL) -> pd.DataFrame:
    """Mean, SE and n per reference x TA count x AA (and over all TA counts), over trials
    >= `first_trial` for the SCA reference (every matched trial for humans), with the
    contrast AA - heuristic on the same trials and slots, and the thesis' contrast."""
    keep = df[(df.reference != "sca") | (df.trial_id >= first_trial)]
    out = []
    for (ref, nt), g in pd.concat([keep, keep.assign(n_targets="all")]).groupby(["reference", "n_targets"], sort=False):
        heur = g[g.aa == "heuristic"].set_index(["trial_id", "slot", "reference_key"])
        for aa, ga in g.groupby("aa", sort=False):
            row = {"reference": ref, "n_targets": nt, "aa": aa, "n": len(ga),
                   "trials": f"{ga.trial_id.min()}-{ga.trial_id.max()}" if ref == "sca" else ",".join(map(str, sorted(set(ga.trial_id))))}
            for conv in ("thesis", "code"):
                col = f"overlap_{conv}"
                v = ga[col].to_numpy()
                row[f"{conv}_mean"] = float(v.mean())
                row[f"{conv}_se"] = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else np.nan
                paired = ga.set_index(["trial_id", "slot", "reference_key"])[col] - heur[col]
                row[f"{conv}_vs_heuristic"] = float(paired.dropna().mean()) if paired.notna().any() else np.nan
            row["contained"] = float((ga.aa_outcome == "contained").mean())
            row["thesis_contrast"] = THESIS_CONTRAST.get((aa, nt), np.nan)
            out.append(row)
    s = pd.DataFrame(out)
    order = {a: i for i, a in enumerate(AAS)}
    s["_nt"] = s.n_targets.map(lambda v: 99 if v == "all" else int(v))
    s["_aa"] = s.aa.map(lambda a: order.get(a, 99))
    return s.sort_values(["reference", "_nt", "_aa"], ascending=[False, True, True]).drop(columns=["_nt", "_aa"]).reset_index(drop=True)


def paired(df: pd.DataFrame, a: str, b: str, first_trial: int = FIRST_EXPERIMENTAL, reference: str = "sca") -> pd.DataFrame:
    """AA `a` - AA `b` on the same trials and slots, per TA count and over all: mean, SE,
    n and the paired t-test's two-sided p (both conventions)."""
    from scipy import stats

    keep = df[(df.reference == reference) & ((reference != "sca") | (df.trial_id >= first_trial))]
    out = []
    for nt, g in pd.concat([keep, keep.assign(n_targets="all")]).groupby("n_targets", sort=False):
        row = {"n_targets": nt, "contrast": f"{a} - {b}"}
        for conv in ("thesis", "code"):
            col = f"overlap_{conv}"
            x = g[g.aa == a].set_index(["trial_id", "slot", "reference_key"])[col]
            y = g[g.aa == b].set_index(["trial_id", "slot", "reference_key"])[col]
            d = (x - y).dropna()
            row["n"] = len(d)
            row[f"{conv}_mean"] = float(d.mean()) if len(d) else np.nan
            row[f"{conv}_se"] = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else np.nan
            row[f"{conv}_p"] = float(stats.ttest_rel(x[d.index], y[d.index]).pvalue) if len(d) > 1 and d.std() > 0 else np.nan
        out.append(row)
    return pd.DataFrame(out)


def _short(key: str) -> str:
    """A recording's file stem in a few words: `human-human session0000 trial 02`."""
    import re

    s = re.search(r"session(\d+)", key)
    t = re.search(r"trialIdentifier(\d+)", key)
    kind = "human-aa" if "_FirstPersonHerding" in key else "human-human"
    return f"{kind} session{s.group(1) if s else '?'} trial {t.group(1) if t else '?'}"


def _fmt(v, digits: int) -> str:
    return "—" if v is None or np.isnan(v) else f"{v:.{digits}f}"


def markdown(summary: pd.DataFrame, humans: pd.DataFrame, meta: dict, contrasts: pd.DataFrame | None = None) -> str:
    """The tables of `summary.md`."""
    lines = [f"# Decision overlap of the AAs beside an SCA partner ({meta['conditions']}, {meta['time_limit_s']:.0f} s, "
             f"profile {meta['profile']}, stride {meta['stride']})", ""]
    sca = summary[summary.reference == "sca"]
    lines += ["## (a) against SCA in the same slot of the SCA+SCA run", "",
              "| TAs | AA | n | contained | code: mean ± SE | code: AA − heuristic | thesis' contrast (ch. 7.3.1) "
              "| thesis conv.: 1 − mean | thesis conv.: AA − heuristic |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in sca.itertuples():
        lines.append(f"| {r.n_targets} | {r.aa} | {r.n} | {r.contained:.2f} | {r.code_mean:.4f} ± {_fmt(r.code_se, 4)} | "
                     f"{r.code_vs_heuristic:+.4f} | {_fmt(r.thesis_contrast, 3)} | "
                     f"{1 - r.thesis_mean:.2e} | {r.thesis_vs_heuristic:+.2e} |")
    if contrasts is not None and not contrasts.empty:
        lines += ["", "Paired contrasts between AAs (same trials and slots; p: paired t-test, two-sided):", "",
                  "| TAs | contrast | n | code: mean ± SE | p | thesis conv.: mean ± SE | p |", "|---|---|---|---|---|---|---|"]
        for r in contrasts.itertuples():
            lines.append(f"| {r.n_targets} | {r.contrast} | {r.n} | {r.code_mean:+.4f} ± {_fmt(r.code_se, 4)} | {_fmt(r.code_p, 3)} | "
                         f"{r.thesis_mean:+.2e} ± {r.thesis_se:.1e} | {_fmt(r.thesis_p, 3)} |")
    hum = summary[summary.reference == "human"]
    lines += ["", "## (b) against the human herders of the recordings (same row and slot, the recording's ticks)", ""]
    if hum.empty:
        lines.append("No recording plays a played row.")
    else:
        lines += ["| recording | trial | TAs | slot | ticks (AA × human) | AA | engagements AA / human | code | code: AA − heuristic "
                  "| thesis conv. | thesis conv.: AA − heuristic |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        heur = humans[humans.aa == "heuristic"].set_index(["reference_key", "slot"])
        for r in humans.sort_values(["trial_id", "slot"], kind="stable").itertuples():
            h = heur.loc[(r.reference_key, r.slot)]
            lines.append(f"| {_short(r.reference_key)} | {r.trial_id} | {r.n_targets} | {r.slot} | {r.ticks_compared} | {r.aa} | "
                         f"{r.aa_order or '—'} / {r.ref_order or '—'} | {r.overlap_code:.4f} | {r.overlap_code - h.overlap_code:+.4f} | "
                         f"{r.overlap_thesis:.6f} | {r.overlap_thesis - h.overlap_thesis:+.2e} |")
    return "\n".join(lines) + "\n"


def figure(summary: pd.DataFrame, out: Path, title: str = "") -> list[Path]:
    """Bars by TA count and AA: (A) the code convention's overlap with SCA, (B) its contrast
    AA − heuristic with the thesis' contrasts marked, (C) the thesis convention's 1 − overlap."""
    from .figures import _plt, save

    plt = _plt()
    sca = summary[summary.reference == "sca"]
    groups = [g for g in ("3", "4", "5", "all") if g in set(map(str, sca.n_targets))]
    aas = [a for a in AAS if a in set(sca.aa)] + sorted(set(sca.aa) - set(AAS))
    colors = {"heuristic": "#1f4e79", "hs-drl": "#2e8b57", "sp-drl": "#c0392b", "plan": "#e69f00"}
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.0), constrained_layout=True)
    w = 0.8 / max(len(aas), 1)
    x = np.arange(len(groups))

    def cell(aa, g, col):
        r = sca[(sca.aa == aa) & (sca.n_targets.astype(str) == g)]
        return float(r[col].iloc[0]) if len(r) else np.nan

    for i, aa in enumerate(aas):
        off = x - 0.4 + w * (i + 0.5)
        c = colors.get(aa, "#6b6b6b")
        axes[0].bar(off, [cell(aa, g, "code_mean") for g in groups], w, yerr=[cell(aa, g, "code_se") for g in groups],
                    color=c, label=aa, capsize=2)
        axes[1].bar(off, [cell(aa, g, "code_vs_heuristic") for g in groups], w, color=c, label=aa)
        th = [THESIS_CONTRAST.get((aa, int(g)), np.nan) if g != "all" else np.nan for g in groups]
        if not np.all(np.isnan(th)):
            axes[1].plot(off, th, "k_", ms=14, mew=2.5, label="thesis ch. 7.3.1" if aa == "hs-drl" else None)
        gap = [1 - cell(aa, g, "thesis_mean") for g in groups]  # the heuristic's 0 has no bar on a log axis
        axes[2].bar(off, [v if v > 0 else np.nan for v in gap], w, color=c, label=aa)
    lo = np.nanmin(sca.code_mean - sca.code_se.fillna(0))
    axes[0].set_ylim(max(0.0, lo - 0.02), 1.005)
    axes[0].set_title("(A) overlap with SCA, code convention (id, len a + len b)", fontsize=9)
    axes[1].axhline(0, color="black", lw=0.8)
    axes[1].set_title("(B) AA − heuristic, code convention; — thesis' contrast", fontsize=9)
    axes[2].set_yscale("log")
    gaps = (1 - sca.thesis_mean)[1 - sca.thesis_mean > 0]
    if len(gaps):
        axes[2].set_ylim(gaps.min() / 4, gaps.max() * 2)
    axes[2].set_title("(C) 1 − overlap, thesis convention (one-hot, len a × len b);\nthe heuristic's is 0", fontsize=9)
    for ax in axes:
        ax.set_xticks(x, [f"{g} TAs" if g != "all" else "all" for g in groups])
        ax.grid(alpha=0.3, axis="y")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"Decision overlap of each AA (beside an SCA partner) with SCA in the same slot, {title}", fontsize=10)
    return save(fig, out, "aa_overlap")


_NO_RECORDINGS = Path("<none>")


def _recordings_arg(v: str) -> Path:
    return _NO_RECORDINGS if v.lower() == "none" else Path(v)


def _check_inputs(ap: argparse.ArgumentParser, a) -> None:
    """The recordings and models the run needs are there, else a clear error naming the option."""
    if a.recordings is None:
        ap.error("the thesis' recordings (the human reference) are not shipped with the package: pass --recordings DIR "
                 "(a Corral checkout's reference-data/recordings), or --recordings none to score against SCA alone")
    if a.recordings == _NO_RECORDINGS:
        a.recordings = None
    elif not a.recordings.is_dir():
        ap.error(f"--recordings {a.recordings}: no such folder (or --recordings none to score against SCA alone)")
    learned = [aa for aa in a.aas.split(",") if aa not in ("heuristic", "plan")]
    if learned and a.models is None:
        ap.error(f"{', '.join(learned)}: the ONNX models are not shipped with the package: pass --models DIR "
                 "(a Corral checkout's models/), or --aas heuristic,plan")
    missing = [f"{aa}.onnx" for aa in learned if not (a.models / f"{aa}.onnx").is_file()]
    if missing:
        ap.error(f"--models {a.models}: no {', '.join(missing)}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.analysis.aa_overlap", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--conditions", default="C", help="A two-herder condition file: C (shipped) or a path")
    ap.add_argument("--trials", default=None, help="rows to play, e.g. 7-24 or 2,3,9 (default: every two-herder row)")
    ap.add_argument("--aas", default=",".join(AAS), help=f"comma-separated, of {', '.join(AAS)} or any model name in --models")
    ap.add_argument("--models", type=Path, default=MODELS,
                    help="folder of NAME.onnx (+ card) for the learned AAs (default: the checkout's models/; not shipped)")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--stride", type=int, default=1, help="keep every k-th tick of the series (1: 50 Hz, as the thesis)")
    ap.add_argument("--profile", default="improved")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first-trial", type=int, default=FIRST_EXPERIMENTAL, help="first row of the SCA summary (7: skip practice)")
    ap.add_argument("--recordings", type=_recordings_arg, default=RECORDINGS,
                    help="folder of Unity-layout recordings for the human reference, or `none` (default: the checkout's "
                         "reference-data/recordings; not shipped with the package)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--no-figure", action="store_true")
    a = ap.parse_args(argv)
    _check_inputs(ap, a)
    res = run(a.conditions, parse_trials(a.trials), a.aas.split(","), a.time_limit, a.stride, a.profile, a.seed, a.models,
              a.recordings)
    df = res["overlap"]
    summary = summarise(df, a.first_trial)
    humans = df[df.reference == "human"]
    pairs = [paired(df, x, y, a.first_trial) for x, y in (("hs-drl", "sp-drl"), ("plan", "hs-drl")) if {x, y} <= set(df.aa)]
    contrasts = pd.concat(pairs, ignore_index=True) if pairs else pd.DataFrame()
    a.out.mkdir(parents=True, exist_ok=True)
    contrasts.to_csv(a.out / "contrasts.csv", index=False)
    df.to_csv(a.out / "overlap.csv", index=False)
    summary.to_csv(a.out / "summary.csv", index=False)
    humans.to_csv(a.out / "humans.csv", index=False)
    meta = {"conditions": a.conditions, "time_limit_s": a.time_limit, "profile": a.profile, "stride": a.stride, "seed": a.seed,
            "trials": sorted(set(df.trial_id.tolist())), "first_trial": a.first_trial, "humans_matched": res["humans_matched"],
            "seconds": round(res["seconds"], 1)}
    (a.out / "summary.md").write_text(markdown(summary, humans, meta, contrasts))
    (a.out / "meta.json").write_text(json.dumps(meta, indent=1))
    sca_trials = sorted(t for t in meta["trials"] if t >= a.first_trial)
    name = {"A": "iniExperimentA", "B": "iniExperimentB", "C": "iniExperimentC"}.get(a.conditions, Path(a.conditions).stem)
    title = f"{name} rows {sca_trials[0]}-{sca_trials[-1]}" if sca_trials else name
    figs = [] if a.no_figure or summary[summary.reference == "sca"].empty else figure(summary, a.out, title)
    print(json.dumps({k: meta[k] for k in ("seconds", "humans_matched")} | {"rows": len(df), "out": str(a.out),
                                                                            "figures": [str(f) for f in figs]}))
    return {"overlap": df, "summary": summary, "meta": meta}


if __name__ == "__main__":
    main()
