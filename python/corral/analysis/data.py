"""Reading trials: Corral exports (`corral export --format tidy|unity|jsonl`), the original
Unity recordings (`reference-data/recordings/`), `corral simulate --out` folders, and the
mean human trajectories (`reference-data/mean-human-trajectories/`; the package's own copy
of those, and of the condition files, is `refdata.py`'s).

Everything becomes a `Trial`: per tick the time, every herder's and every TA's position on
the plane (Unity `z` is the plane's `y`), and the TAs' contained flags, plus what is known
of the trial (condition, herder kinds, AA policies, participants, room group, outcome,
engagement order).

Exports of schema `corral-export/2` (trials.csv, trial_herders.csv, selection.csv,
herder_ticks.csv / target_ticks.csv, participants.csv, participant_trials.csv, attention.csv, events.csv,
codebook.json) and of schema 1 (ticks.csv and trials.csv's list cells) both load.
`read_table(folder, name)` reads any table of a schema 2 export with the pandas dtypes its
codebook.json declares.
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
    """Per herder, the export's engagement order (schema 2: selection.csv; schema 1:
    trials.csv's `selection_order`): cows in the order each first became the herder's
    nearest cow within 10 m."""
    participants: list[int | None] = field(default_factory=list)
    """Per herder: the participant in the seat (schema 2 exports of participant rooms),
    None for AAs and unknown seats; empty where the source does not say."""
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
    if info:  # a Corral Unity export: trials.csv / trial_herders.csv know more
        # The Unity layout lists humans first, then AAs; put the herders back in slot order:
        # by trial_herders.csv's unity_column (schema 2), else by the slots' kinds.
        cols_of_slot = info.get("unity_columns") or []
        slot_kinds = info.get("kinds") or []
        if sorted(cols_of_slot) == sorted(herder_prefixes):
            trial.herders = trial.herders[:, [herder_prefixes.index(c) for c in cols_of_slot]]
        elif len(slot_kinds) == len(kinds):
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

def codebook(folder) -> dict | None:
    """`codebook.json` of an export (schema `corral-export/2` on), None where there is none
    (schema 1 exports wrote only `codebook.md`)."""
    p = Path(folder) / "codebook.json"
    return json.loads(p.read_text()) if p.is_file() else None


def schema(folder) -> int:
    """The export's schema version: 2 (`codebook.json` says `corral-export/2`), or 1."""
    cb = codebook(folder)
    if cb is None:
        return 1
    m = re.search(r"/(\d+)$", str(cb.get("schema", "")))
    return int(m.group(1)) if m else 1


def _table_name(name: str) -> str:
    name = str(name)
    return name if name.endswith(".csv") else f"{name}.csv"


def _codebook_columns(folder, name: str) -> list[dict]:
    cb = codebook(folder)
    if cb is None:
        raise FileNotFoundError(f"{Path(folder) / 'codebook.json'}: no codebook.json (an export before corral-export/2?)")
    t = cb["tables"].get(_table_name(name))
    if t is None:
        raise KeyError(f"{_table_name(name)} is not in {Path(folder) / 'codebook.json'} (tables: {', '.join(cb['tables'])})")
    return t["columns"]


def table_dtypes(folder, name: str) -> dict[str, str]:
    """Column -> pandas dtype of table `name` (`trials` or `trials.csv`), as the folder's
    `codebook.json` declares them."""
    return {c["name"]: c["pandas_dtype"] for c in _codebook_columns(folder, name)}


def table_na_values(folder, name: str) -> dict[str, list[str]]:
    """`na_values` for `pd.read_csv` (with `keep_default_na=False`): an empty cell is
    missing in a nullable column (type `…?`) and in a float one (a non-finite value is
    written empty); in a non-nullable string column it is the empty string."""
    return {c["name"]: [""] for c in _codebook_columns(folder, name) if c["type"].endswith("?") or c["type"].startswith("float")}


def read_table(folder, name: str, columns: list[str] | None = None) -> pd.DataFrame:
    """One table of an export (`read_table(folder, "target_ticks")`) with the dtypes its
    `codebook.json` declares: `int64`, `Int64` (nullable ints: empty cell = <NA>),
    `float64`, `boolean` (`true`/`false`), `string` (also timestamps, RFC 3339, and JSON
    texts). So `df[df.contained]` works on target_ticks. The text "NA" stays "NA"; floats
    read back exactly as written (pandas 3's parser, shortest decimals). `columns`: read
    only these."""
    folder = Path(folder)
    dtypes = table_dtypes(folder, name)
    na = table_na_values(folder, name)
    path = folder / _table_name(name)
    if columns is not None:
        missing = [c for c in columns if c not in dtypes]
        if missing:
            raise KeyError(f"{path}: no column(s) {', '.join(missing)} in the codebook")
        dtypes = {c: dtypes[c] for c in columns}
        na = {c: v for c, v in na.items() if c in dtypes}
    return pd.read_csv(path, dtype=dtypes, usecols=list(dtypes) if columns is not None else None, keep_default_na=False, na_values=na)


def _str_table(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, dtype=str, keep_default_na=False)


def _int_or_none(v) -> int | None:
    s = str(v).strip()
    return int(s) if s.lstrip("-").isdigit() else None


def _room_kinds_from_events(folder: Path) -> dict[str, str]:
    """Schema 1: a room's kind from its `room_opened` event."""
    room_kind: dict[str, str] = {}
    epath = folder / "events.csv"
    if epath.is_file():
        ev = _str_table(epath)
        for _, r in ev[ev["kind"] == "room_opened"].iterrows():
            try:
                room_kind[r["room_id"]] = json.loads(r["data"]).get("kind", "")
            except (json.JSONDecodeError, AttributeError):
                pass
    return room_kind


def _trials_info(folder: Path) -> dict[int, dict]:
    """What an export knows of each trial, by trial_id: trials.csv's row (as strings) plus
    per herder slot `kinds`, `policies`, `unity_columns`, `participants` and the
    `selection_order` (lists, or None where the export does not say).

    Schema 2: from trial_herders.csv and selection.csv. Schema 1: trials.csv's list cells
    `herder_kinds` ("human artificial"), `policies`, `selection_order` ("0 1 | 2"), and the
    room kind from events.csv."""
    info: dict[int, dict] = {}
    tpath = folder / "trials.csv"
    if not tpath.is_file():
        return info
    trials = _str_table(tpath)
    v2 = (folder / "trial_herders.csv").is_file()
    room_kind = {} if "room_kind" in trials.columns else _room_kinds_from_events(folder)
    for _, r in trials.iterrows():
        d = dict(r)
        if "room_kind" not in trials.columns:
            d["room_kind"] = room_kind.get(d.get("room_id", ""), "")
        raw = dict(d)
        d.update(kinds=None, policies=None, unity_columns=None, participants=None, selection_order=None)
        if not v2:
            kinds = raw.get("herder_kinds", "").split()
            pols = raw.get("policies", "").split()
            if kinds:
                d["kinds"] = kinds
                d["policies"] = [None if k == "human" else (pols[i] if i < len(pols) else "artificial") for i, k in enumerate(kinds)]
            if "selection_order" in raw:
                order = raw["selection_order"]
                d["selection_order"] = [[int(x) for x in part.split()] for part in order.split("|")] if order.strip(" |") else [[] for _ in kinds]
        info[int(r["trial_id"])] = d
    if v2:
        th = _str_table(folder / "trial_herders.csv")
        th["_h"] = th["herder"].astype(int)
        for tid, g in th.groupby(th["trial_id"].astype(int), sort=False):
            if tid not in info:
                continue
            g = g.sort_values("_h")
            d = info[tid]
            d["kinds"] = list(g["kind"])
            d["policies"] = [None if k == "human" else (p or "artificial") for k, p in zip(g["kind"], g["policy"])]
            d["unity_columns"] = list(g["unity_column"])
            d["participants"] = [_int_or_none(p) for p in g["participant_id"]]
            d["selection_order"] = [[] for _ in d["kinds"]]
        spath = folder / "selection.csv"
        if spath.is_file():
            sel = pd.read_csv(spath, dtype="int64")
            for (tid, h), g in sel.sort_values(["trial_id", "herder", "order"]).groupby(["trial_id", "herder"], sort=False):
                d = info.get(int(tid))
                if d is not None and d["selection_order"] is not None and int(h) < len(d["selection_order"]):
                    d["selection_order"][int(h)] = [int(x) for x in g["target"]]
    return info


def _apply_info(trial: Trial, d: dict) -> None:
    src = Path(d.get("condition_source", "") or "conditions").name
    cid = _int_or_none(d.get("condition_trial_id", ""))
    trial.condition_trial_id = cid if cid is not None else trial.condition_trial_id
    trial.condition = f"{src}#{trial.condition_trial_id}"
    trial.outcome = d.get("outcome") or None
    trial.group = f"room{d.get('room_id', '')}"
    kinds = d.get("kinds")
    if kinds and len(kinds) == len(trial.kinds):
        trial.kinds = list(kinds)
        trial.policies = list(d["policies"])
    else:
        # What the export does not say: humans have no policy, AAs an unknown one.
        trial.policies = [None if k == "human" else "artificial" for k in trial.kinds]
    if d.get("participants") and len(d["participants"]) == len(trial.kinds):
        trial.participants = list(d["participants"])
    trial.profile = d.get("profile", "") or ""
    if d.get("selection_order") is not None:
        trial.selection_order = [list(o) for o in d["selection_order"]]


def _grid(df: pd.DataFrame, ticks: np.ndarray, agent: str, values: list[str]) -> np.ndarray:
    """(n ticks, agents, values) from rows (tick, agent, values...), agents in index order;
    a missing row is NaN."""
    agents = np.sort(df[agent].unique())
    p = df.pivot(index="tick", columns=agent, values=values).reindex(ticks)
    return np.stack([np.stack([p[(v, a)].to_numpy(float) for v in values], axis=1) for a in agents], axis=1)


def load_tidy(folder: Path) -> list[Trial]:
    """`corral export --format tidy`: herder_ticks.csv and target_ticks.csv, one row per
    herder / cow per tick (schema 2), or ticks.csv, one row per agent per tick (schema 1)."""
    folder = Path(folder)
    if not (folder / "herder_ticks.csv").is_file() and (folder / "ticks.csv").is_file():
        return _load_tidy_v1(folder)
    hdf = pd.read_csv(folder / "herder_ticks.csv", usecols=["trial_id", "tick", "time_s", "herder", "x", "y", "keys"],
                      dtype={"trial_id": "int64", "tick": "int64", "time_s": "float64", "herder": "int64", "x": "float64",
                             "y": "float64", "keys": "Int64"}, keep_default_na=False, na_values={"keys": [""]})
    tdf = pd.read_csv(folder / "target_ticks.csv", usecols=["trial_id", "tick", "target", "x", "y", "contained"],
                      dtype={"trial_id": "int64", "tick": "int64", "target": "int64", "x": "float64", "y": "float64", "contained": "boolean"},
                      keep_default_na=False)
    tdf["contained"] = tdf["contained"].to_numpy(bool)
    info = _trials_info(folder)
    targets_by_trial = dict(iter(tdf.groupby("trial_id", sort=True)))
    out = []
    for tid, h in hdf.groupby("trial_id", sort=True):
        tid = int(tid)
        t = targets_by_trial.get(tid, tdf.iloc[:0])
        ticks = np.sort(h["tick"].unique())
        time = h.drop_duplicates("tick").set_index("tick")["time_s"].reindex(ticks).to_numpy(float)
        herders = _grid(h, ticks, "herder", ["x", "y"])
        if len(t):
            targets = _grid(t, ticks, "target", ["x", "y"])
            contained = np.nan_to_num(_grid(t, ticks, "target", ["contained"])[:, :, 0], nan=0.0).astype(bool)
        else:
            targets, contained = np.zeros((len(ticks), 0, 2)), np.zeros((len(ticks), 0), bool)
        # Without trial_herders.csv: a human has held keys (0 when none), an AA an empty cell.
        slot_keys = h.groupby("herder")["keys"].apply(lambda k: k.notna().any())
        kinds = ["human" if slot_keys[a] else "artificial" for a in np.sort(h["herder"].unique())]
        trial = Trial(
            key=f"trial{tid}",
            condition=f"conditions#{tid}",
            time=time,
            herders=herders,
            targets=targets,
            contained=contained,
            kinds=kinds,
            policies=[None if k == "human" else "artificial" for k in kinds],
            group=f"trial{tid}",
            source=str(folder / "herder_ticks.csv"),
        )
        if tid in info:
            _apply_info(trial, info[tid])
        out.append(trial)
    return out


def _load_tidy_v1(folder: Path) -> list[Trial]:
    """Schema 1's tidy export: ticks.csv (room_id, trial_id, ..., agent h0/t0, kind, ...)."""
    df = pd.read_csv(folder / "ticks.csv", dtype={"keys": str, "target": str, "contained": str}, keep_default_na=False)
    info = _trials_info(folder)
    out = []
    for tid, g in df.groupby("trial_id", sort=True):
        g = g.sort_values(["tick", "agent"], kind="stable")
        ticks = np.sort(g["tick"].unique())
        h = g[g["kind"] != "target"].assign(slot=lambda x: x["agent"].str[1:].astype(int))
        t = g[g["kind"] == "target"].assign(slot=lambda x: x["agent"].str[1:].astype(int), c=lambda x: _flag(x["contained"]))
        herders = _grid(h, ticks, "slot", ["x", "y"])
        targets = _grid(t, ticks, "slot", ["x", "y"])
        contained = np.nan_to_num(_grid(t, ticks, "slot", ["c"])[:, :, 0], nan=0.0).astype(bool)
        kinds_row = h.drop_duplicates("slot").set_index("slot")["kind"]
        kinds = [kinds_row[a] for a in np.sort(h["slot"].unique())]
        trial = Trial(
            key=f"trial{tid}",
            condition=f"conditions#{int(g['condition_trial_id'].iloc[0])}",
            time=ticks * DT,
            herders=herders,
            targets=targets,
            contained=contained,
            kinds=kinds,
            policies=[None if k == "human" else "artificial" for k in kinds],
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


_UNITY_TRIAL = re.compile(r"_trial(\d+)(?:_[a-z_]+)?$")
_UNITY_NAME = re.compile(r"session(\d+)__trialIdentifier(\d+)_trialOrder(\d+)")


def load_unity_export(folder: Path) -> list[Trial]:
    """`corral export --format unity`: one CSV per trial, under `unity/` (the flat layout,
    `…_trial{id}.csv`) or in the original folders (`--layout original`: the authors' folders,
    `RAW_EXPERIMENT_DATA/…` and `OtherResults/…`, matched to trials.csv by room, trialIdentifier and trialOrder), with trials.csv and
    trial_herders.csv beside them."""
    folder = Path(folder)
    info = _trials_info(folder)
    by_name = {(_int_or_none(d.get("room_id")), _int_or_none(d.get("condition_trial_id")), (_int_or_none(d.get("trial_index")) or 0) + 1): tid
               for tid, d in info.items()}
    files = sorted((folder / "unity").rglob("*.csv")) if (folder / "unity").is_dir() else sorted(
        p for p in folder.rglob("*.csv") if p.parent != folder)
    out = []
    for p in files:
        m = _UNITY_TRIAL.search(p.stem)
        tid = int(m.group(1)) if m else None
        if tid is None and (n := _UNITY_NAME.search(p.stem)):
            tid = by_name.get(tuple(int(x) for x in n.groups()))
        try:
            t = read_unity(p, info.get(tid) if tid is not None else None)
        except (ValueError, pd.errors.EmptyDataError):
            continue  # a header-only file (a trial without ticks)
        if tid is not None:
            t.key = f"trial{tid}"
        out.append(t)
    return out


def _simulate_summaries(folder: Path) -> dict[int, dict]:
    """`trials.jsonl` of a `corral simulate --out` folder: the simulator's own line per
    trial (outcome, duration, policies, the condition file), by trial id."""
    path = folder / "trials.jsonl"
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            if "trial_id" in d:
                out[int(d["trial_id"])] = d
    return out


def load_simulate_out(folder: Path) -> list[Trial]:
    """`corral simulate --out DIR`: trial_NNN.csv (tick,time,agent,kind,x,y,...,contained)
    and trials.jsonl (the simulator's summary of each trial). Outcomes, containment,
    policies and condition names are the simulator's own where the folder has them
    (folders from before it say neither: containment then comes from the motion, and the
    condition is named after the folder)."""
    folder = Path(folder)
    summaries = _simulate_summaries(folder)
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
        s = summaries.get(tid, {})
        if "contained" in t.columns:
            cp = t.pivot(index="tick", columns="agent", values="contained").reindex(ticks)
            contained = np.stack([_flag(cp[a]) for a in ta], axis=1)
        else:
            contained = contained_from_motion(time, targets)
        source = Path(s["conditions"]).stem if s.get("conditions") else folder.name
        pol = s.get("policies")
        out.append(
            Trial(
                key=p.stem,
                condition=f"{source}#{tid}",
                time=time,
                herders=herders,
                targets=targets,
                contained=contained,
                kinds=["artificial" if k != "human" else "human" for k in h.drop_duplicates("agent").set_index("agent").loc[ha, "kind"]],
                policies=list(pol) if isinstance(pol, list) and len(pol) == len(ha) else ["artificial"] * len(ha),
                group="simulation",
                outcome=s.get("outcome"),
                condition_trial_id=tid,
                source=str(p),
                profile=s.get("profile", ""),
            )
        )
    return out


def load(path) -> list[Trial]:
    """Whatever `path` is: an export folder (tidy, jsonl or unity), a `corral simulate
    --out` folder, a folder of recordings, or one recording."""
    path = Path(path)
    if path.is_file():
        return [read_unity(path)]
    if (path / "herder_ticks.csv").is_file() or (path / "ticks.csv").is_file():
        return load_tidy(path)
    if (path / "ticks.jsonl").is_file():
        return load_jsonl(path)
    if (path / "unity").is_dir() or (codebook(path) or {}).get("format") == "unity":
        return load_unity_export(path)
    if any(path.glob("trial_*.csv")):
        return load_simulate_out(path)
    trials = load_recordings(path)
    if not trials:
        raise ValueError(f"{path}: no export (herder_ticks.csv, ticks.csv, ticks.jsonl, unity/), simulate output or recordings found")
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
