"""Reading trials: Corral exports (`corral export --format tidy|unity|jsonl`), the original
Unity recordings (`reference-data/recordings/`), `corral simulate --out` folders, and the
mean human trajectories (`reference-data/mean-human-trajectories/`).

Everything becomes a `Trial`: per tick the time, every herder's and every TA's position on
the plane (Unity `z` is the plane's `y`), and the TAs' contained flags, plus what is known
of the trial (condition, herder kinds, AA type, participant/room group, outcome).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

CZ_RADIUS = 4.0
CONTAINED_SPEED = 0.1
DT = 0.02


@dataclass
class Trial:
    """One recorded trial, tick by tick."""

    key: str
    """Unique within a study: `trial{id}` for exports, the file stem for recordings."""
    condition: str
    """Which trials share initial conditions: `SOURCE#ID` (source = condition file or
    `{n}TA` when a recording does not say)."""
    time: np.ndarray
    """(n,) seconds."""
    herders: np.ndarray
    """(n, H, 2) positions, m."""
    targets: np.ndarray
    """(n, T, 2) positions, m."""
    contained: np.ndarray
    """(n, T) bool."""
    kinds: list[str]
    """Per herder: `human` or `artificial`."""
    policies: list[str | None] = field(default_factory=list)
    """Per herder: the AA's policy where known (`sca`, `hs-drl`, ...), None for humans."""
    group: str = ""
    """Participant, pair or room (leave-one-out unit)."""
    outcome: str | None = None
    condition_trial_id: int | None = None
    source: str = ""
    selection_order: list[list[int]] | None = None
    """Per herder, as the export's trials.csv wrote it (first engagement order)."""
    profile: str = ""
    """The model's rule set the trial ran under (`thesis`, `improved`), where the export says."""

    @property
    def n_targets(self) -> int:
        return self.targets.shape[1]

    @property
    def aa_type(self) -> str:
        """The AA policies in the trial (`none` for human-only trials)."""
        aas = [p or "artificial" for k, p in zip(self.kinds, self.policies or [None] * len(self.kinds)) if k == "artificial"]
        return "+".join(aas) if aas else "none"

    def herder(self, h: int) -> np.ndarray:
        return self.herders[:, h, :]


def contained_from_motion(time: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Contained flags where a file carries none: inside the CZ and slower than 0.1 m/s
    (SPEC §2), speeds from position differences."""
    n = len(time)
    speed = np.zeros(targets.shape[:2])
    if n > 1:
        dt = np.diff(time)
        dt[dt <= 0] = DT
        v = np.linalg.norm(np.diff(targets, axis=0), axis=2) / dt[:, None]
        speed[1:] = v
        speed[0] = v[0]
    return (np.linalg.norm(targets, axis=2) <= CZ_RADIUS) & (speed < CONTAINED_SPEED)


def _flag(col: pd.Series) -> np.ndarray:
    if col.dtype == bool:
        return col.to_numpy()
    return col.astype(str).str.strip().str.lower().isin(["true", "1"]).to_numpy()


# ---------------------------------------------------------------- Unity layout


_POLICY_PREFIXES = {"selfplay": "sp-drl", "humansensitiveplay": "hs-drl", "heuristic": "sca"}


def read_unity(path: Path, info: dict | None = None) -> Trial:
    """One recording in the original FirstPersonHerding layout (`p*` players, `hA*`
    artificial herders, `t*` targets with `ct` contained flags, `time`)."""
    path = Path(path)
    df = pd.read_csv(path, skipinitialspace=True)
    if df.empty:
        raise ValueError(f"{path}: no rows")
    cols = set(df.columns)
    herder_prefixes = [f"p{i}" for i in range(8) if f"p{i}x" in cols] + [f"hA{i}" for i in range(8) if f"hA{i}x" in cols]
    if not herder_prefixes:
        raise ValueError(f"{path}: no p0x / hA0x columns")
    targets = [f"t{i}" for i in range(8) if f"t{i}x" in cols]
    herders = np.stack([df[[p + "x", p + "z"]].to_numpy(float) for p in herder_prefixes], axis=1)
    tpos = np.stack([df[[t + "x", t + "z"]].to_numpy(float) for t in targets], axis=1)
    time = df["time"].to_numpy(float) if "time" in cols else np.arange(len(df)) * DT
    if all(t + "ct" in cols for t in targets):
        contained = np.stack([_flag(df[t + "ct"]) for t in targets], axis=1)
    else:
        contained = contained_from_motion(time, tpos)
    kinds = ["human" if p.startswith("p") else "artificial" for p in herder_prefixes]
    name = path.stem
    m = re.search(r"trialIdentifier(\d+)", name)
    cond_id = int(m.group(1)) if m else None
    s = re.search(r"session(\d+)", name)
    policies: list[str | None] = [None] * len(kinds)
    prefix = name.split("_FirstPersonHerding")[0].lower() if "_FirstPersonHerding" in name else ""
    aa = next((v for k, v in _POLICY_PREFIXES.items() if k in prefix), None)
    for i, k in enumerate(kinds):
        if k == "artificial":
            policies[i] = aa
    trial = Trial(
        key=name,
        condition=f"{len(targets)}TA#{cond_id}",
        time=time,
        herders=herders,
        targets=tpos,
        contained=contained,
        kinds=kinds,
        policies=policies,
        group=f"session{s.group(1)}" if s else name,
        condition_trial_id=cond_id,
        source=str(path),
    )
    if info:  # a Corral Unity export: trials.csv knows more
        slot_kinds = info.get("herder_kinds", "").split()
        if len(slot_kinds) == len(kinds):
            # The Unity layout lists humans first, then AAs; put the herders back in slot order.
            order = [i for i, k in enumerate(slot_kinds) if k != "artificial"] + [i for i, k in enumerate(slot_kinds) if k == "artificial"]
            slots = np.empty_like(trial.herders)
            slots[:, order] = trial.herders
            trial.herders = slots
        _apply_info(trial, info)
    return trial


def load_recordings(folder: Path) -> list[Trial]:
    """Every Unity-layout CSV under `folder` with at least two rows."""
    out = []
    for p in sorted(Path(folder).rglob("*.csv")):
        try:
            t = read_unity(p)
        except (ValueError, KeyError, pd.errors.EmptyDataError):
            continue
        if len(t.time) >= 2:
            out.append(t)
    return out


# ---------------------------------------------------------------- Corral exports


def _trials_info(folder: Path) -> dict[int, dict]:
    """trials.csv rows by trial_id, plus the room kind from events.csv."""
    info: dict[int, dict] = {}
    tpath = folder / "trials.csv"
    if not tpath.is_file():
        return info
    trials = pd.read_csv(tpath, dtype=str, keep_default_na=False)
    room_kind: dict[str, str] = {}
    epath = folder / "events.csv"
    if epath.is_file():
        ev = pd.read_csv(epath, dtype=str, keep_default_na=False)
        for _, r in ev[ev["kind"] == "room_opened"].iterrows():
            try:
                room_kind[r["room_id"]] = json.loads(r["data"]).get("kind", "")
            except (json.JSONDecodeError, AttributeError):
                pass
    for _, r in trials.iterrows():
        d = dict(r)
        d["room_kind"] = room_kind.get(d.get("room_id", ""), "")
        info[int(r["trial_id"])] = d
    return info


def _apply_info(trial: Trial, d: dict) -> None:
    src = Path(d.get("condition_source", "") or "conditions").name
    cid = d.get("condition_trial_id", "")
    trial.condition_trial_id = int(cid) if str(cid).strip().lstrip("-").isdigit() else trial.condition_trial_id
    trial.condition = f"{src}#{trial.condition_trial_id}"
    trial.outcome = d.get("outcome") or None
    trial.group = f"room{d.get('room_id', '')}"
    kinds = d.get("herder_kinds", "").split()
    if kinds and len(kinds) == len(trial.kinds):
        trial.kinds = kinds
    # The AA's policy: a `policies` column where the export has one, else unknown.
    pols = d.get("policies", "").split()
    trial.policies = [
        (pols[i] if i < len(pols) and k == "artificial" else (None if k == "human" else "artificial")) for i, k in enumerate(trial.kinds)
    ]
    trial.profile = d.get("profile", "") or ""
    order = d.get("selection_order", "")
    if order or "selection_order" in d:
        trial.selection_order = [[int(x) for x in part.split()] for part in order.split("|")] if order else [[] for _ in trial.kinds]


def load_tidy(folder: Path) -> list[Trial]:
    """`corral export --format tidy`: ticks.csv, one row per agent per tick."""
    folder = Path(folder)
    df = pd.read_csv(folder / "ticks.csv", dtype={"keys": str, "target": str, "contained": str}, keep_default_na=False)
    info = _trials_info(folder)
    out = []
    for tid, g in df.groupby("trial_id", sort=True):
        g = g.sort_values(["tick", "agent"], kind="stable")
        ticks = np.sort(g["tick"].unique())
        n = len(ticks)
        h = g[g["kind"] != "target"]
        t = g[g["kind"] == "target"]
        h_agents = sorted(h["agent"].unique(), key=lambda a: int(a[1:]))
        t_agents = sorted(t["agent"].unique(), key=lambda a: int(a[1:]))
        hp = h.pivot(index="tick", columns="agent", values=["x", "y"]).reindex(ticks)
        tp = t.pivot(index="tick", columns="agent", values=["x", "y"]).reindex(ticks)
        herders = np.stack([np.stack([hp[("x", a)], hp[("y", a)]], axis=1) for a in h_agents], axis=1).astype(float)
        targets = np.stack([np.stack([tp[("x", a)], tp[("y", a)]], axis=1) for a in t_agents], axis=1).astype(float)
        cflag = t.assign(c=_flag(t["contained"])).pivot(index="tick", columns="agent", values="c").reindex(ticks)
        contained = np.stack([cflag[a].to_numpy(bool) for a in t_agents], axis=1)
        kinds_row = h.drop_duplicates("agent").set_index("agent")["kind"]
        trial = Trial(
            key=f"trial{tid}",
            condition=f"conditions#{int(g['condition_trial_id'].iloc[0])}",
            time=ticks * DT,
            herders=herders,
            targets=targets,
            contained=contained,
            kinds=[kinds_row[a] for a in h_agents],
            policies=[None if kinds_row[a] == "human" else "artificial" for a in h_agents],
            group=f"room{g['room_id'].iloc[0]}",
            condition_trial_id=int(g["condition_trial_id"].iloc[0]),
            source=str(folder / "ticks.csv"),
        )
        if int(tid) in info:
            _apply_info(trial, info[int(tid)])
        out.append(trial)
    return out


def load_jsonl(folder: Path) -> list[Trial]:
    """`corral export --format jsonl`: ticks.jsonl, one object per tick."""
    folder = Path(folder)
    info = _trials_info(folder)
    rows: dict[int, list] = {}
    with open(folder / "ticks.jsonl") as f:
        for line in f:
            if line.strip():
                o = json.loads(line)
                rows.setdefault(int(o["trial_id"]), []).append(o)
    out = []
    for tid, ticks in sorted(rows.items()):
        ticks.sort(key=lambda o: o["tick"])
        herders = np.array([[h[:2] for h in o["herders"]] for o in ticks], dtype=float)
        targets = np.array([[t[:2] for t in o["targets"]] for o in ticks], dtype=float)
        contained = np.array([[bool(t[4]) for t in o["targets"]] for o in ticks], dtype=bool)
        n_h = herders.shape[1]
        trial = Trial(
            key=f"trial{tid}",
            condition=f"conditions#{tid}",
            time=np.array([o["time_s"] for o in ticks], dtype=float),
            herders=herders,
            targets=targets,
            contained=contained,
            kinds=["human"] * n_h,
            policies=[None] * n_h,
            source=str(folder / "ticks.jsonl"),
        )
        if tid in info:
            _apply_info(trial, info[tid])
        out.append(trial)
    return out


def load_unity_export(folder: Path) -> list[Trial]:
    """`corral export --format unity`: unity/*.csv (one per trial) and trials.csv."""
    folder = Path(folder)
    info = _trials_info(folder)
    out = []
    for p in sorted((folder / "unity").glob("*.csv")):
        m = re.search(r"_trial(\d+)$", p.stem)
        d = info.get(int(m.group(1))) if m else None
        t = read_unity(p, d)
        if m:
            t.key = f"trial{m.group(1)}"
        out.append(t)
    return out


def load_simulate_out(folder: Path) -> list[Trial]:
    """`corral simulate --out DIR`: trial_NNN.csv (tick,time,agent,kind,x,y,...)."""
    folder = Path(folder)
    out = []
    for p in sorted(folder.glob("trial_*.csv")):
        df = pd.read_csv(p, keep_default_na=False, dtype={"current_target": str})
        ticks = np.sort(df["tick"].unique())
        h = df[df["kind"] != "target"]
        t = df[df["kind"] == "target"]
        ha = sorted(h["agent"].unique(), key=lambda a: int(a[1:]))
        ta = sorted(t["agent"].unique(), key=lambda a: int(a[1:]))
        hp = h.pivot(index="tick", columns="agent", values=["x", "y"]).reindex(ticks)
        tp = t.pivot(index="tick", columns="agent", values=["x", "y"]).reindex(ticks)
        herders = np.stack([np.stack([hp[("x", a)], hp[("y", a)]], axis=1) for a in ha], axis=1).astype(float)
        targets = np.stack([np.stack([tp[("x", a)], tp[("y", a)]], axis=1) for a in ta], axis=1).astype(float)
        time = ticks * DT
        tid = int(re.search(r"(\d+)", p.stem).group(1))
        out.append(
            Trial(
                key=p.stem,
                condition=f"{folder.name}#{tid}",
                time=time,
                herders=herders,
                targets=targets,
                contained=contained_from_motion(time, targets),
                kinds=["artificial" if k != "human" else "human" for k in h.drop_duplicates("agent").set_index("agent").loc[ha, "kind"]],
                policies=["artificial"] * len(ha),
                group="simulation",
                condition_trial_id=tid,
                source=str(p),
            )
        )
    return out


def load(path) -> list[Trial]:
    """Whatever `path` is: an export folder (tidy, jsonl or unity), a `corral simulate
    --out` folder, a folder of recordings, or one recording."""
    path = Path(path)
    if path.is_file():
        return [read_unity(path)]
    if (path / "ticks.csv").is_file():
        return load_tidy(path)
    if (path / "ticks.jsonl").is_file():
        return load_jsonl(path)
    if (path / "unity").is_dir():
        return load_unity_export(path)
    if any(path.glob("trial_*.csv")):
        return load_simulate_out(path)
    trials = load_recordings(path)
    if not trials:
        raise ValueError(f"{path}: no export (ticks.csv, ticks.jsonl, unity/), simulate output or recordings found")
    return trials


def load_mean_trajectory(path) -> np.ndarray:
    """A `MEAN_HUMAN_Trial_ID_NN.csv` (index, P1xpos, P1zpos) as (1000, 2)."""
    df = pd.read_csv(path)
    return df[["P1xpos", "P1zpos"]].to_numpy(float)


def load_mean_trajectories(folder) -> dict[int, np.ndarray]:
    """Every mean human trajectory in `folder` by its iniExperimentA trial id."""
    out = {}
    for p in sorted(Path(folder).glob("MEAN_HUMAN_Trial_ID_*.csv")):
        out[int(re.search(r"(\d+)$", p.stem).group(1))] = load_mean_trajectory(p)
    return out


def load_conditions(path) -> pd.DataFrame:
    """A condition file (the original iniData layout) as a DataFrame indexed by trial_id."""
    return pd.read_csv(path).set_index("trial_id")
