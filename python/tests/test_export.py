"""A real study export, end to end (issue 17): the Rust test `study_data` runs a human-AA
study with several AA conditions and bot participants through the real flow, exports the
database (tidy and Unity formats) and writes what each participant was assigned; here
pandas reads it as an analyst would.

- every table loads with exactly the dtypes codebook.json declares;
- the participant x trial table, built by joins on ids, has the condition, the partner's
  policy and model hash of every row, as assigned;
- engagement derived from the Unity export's `tKrun` the way the thesis' analyses do it
  (per row the nearest cow within 10 m among those whose `tKrun` holds) gives
  selection.csv's orders.

The export is at $CORRAL_STUDY_EXPORT, by default `target/test-exports/study-data`:
`tidy/`, `unity/` (its files in `unity/unity/`) and `expected.json`
({"participants": [{"participant_id", "aa_condition", "policy", "model_sha256", "trials"}]}).
"""

import json
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corral.analysis import data

ROOT = Path(__file__).resolve().parents[2]
# Reads the Rust tests' export: scripts/test runs this module after them.
pytestmark = pytest.mark.rust_outputs
EXPORT = Path(os.environ.get("CORRAL_STUDY_EXPORT", ROOT / "target" / "test-exports" / "study-data"))
RADIUS = 10.0
# The codebook's column types and the pandas dtype each must have (server/src/codebook.rs).
PANDAS = {"int": "int64", "int?": "Int64", "float": "float64", "float?": "float64", "bool": "boolean", "bool?": "boolean",
          "string": "string", "string?": "string", "timestamp": "string", "timestamp?": "string", "json": "string", "json?": "string"}
TABLES = {"trials.csv", "trial_herders.csv", "selection.csv", "events.csv", "participants.csv", "participant_trials.csv",
          "attention.csv"}
TICK_TABLES = {"herder_ticks.csv", "target_ticks.csv"}


@pytest.fixture(scope="module")
def export() -> Path:
    for p in (EXPORT / "tidy" / "codebook.json", EXPORT / "unity" / "codebook.json", EXPORT / "expected.json"):
        if not p.is_file():
            pytest.fail(f"{p} is missing: the study export is written by the Rust test suite; run "
                        f"`cargo test --release -p corral-tests --test study_data` first (scripts/test does), "
                        f"or point CORRAL_STUDY_EXPORT at such an export", pytrace=False)
    return EXPORT


@pytest.fixture(scope="module")
def expected(export) -> dict[int, dict]:
    rows = json.loads((export / "expected.json").read_text())["participants"]
    assert rows, "expected.json lists no participant"
    return {int(r["participant_id"]): r for r in rows}


def _dtypes(folder: Path, name: str) -> dict[str, str]:
    cb = json.loads((folder / "codebook.json").read_text())
    return {c["name"]: c["pandas_dtype"] for c in cb["tables"][name]["columns"]}


# ---------------------------------------------------------------- a. types


@pytest.mark.parametrize("fmt", ["tidy", "unity"])
def test_every_table_loads_with_the_codebook_dtypes(export, fmt):
    folder = export / fmt
    cb = json.loads((folder / "codebook.json").read_text())
    assert cb["schema"] == "corral-export/2" and cb["format"] == fmt
    written = {p.name for p in folder.glob("*.csv")}
    want = TABLES | (TICK_TABLES if fmt == "tidy" else set())
    assert written == want and set(cb["tables"]) == want, "every CSV is in the codebook, every table of the codebook is written"
    for name, table in cb["tables"].items():
        cols = table["columns"]
        dtypes = {c["name"]: c["pandas_dtype"] for c in cols}
        for c in cols:
            assert c["pandas_dtype"] == PANDAS[c["type"]], (name, c)
        with open(folder / name, newline="") as f:
            assert f.readline().rstrip("\r\n").split(",") == list(dtypes), f"{name}: header in the codebook's order"
        # What an analyst types, from codebook.json alone: its dtypes, and an empty cell is
        # missing where the column may be empty (`?`) or is a float.
        na = {c["name"]: [""] for c in cols if c["type"].endswith("?") or c["type"].startswith("float")}
        df = pd.read_csv(folder / name, dtype=dtypes, keep_default_na=False, na_values=na)
        assert {c: str(t) for c, t in df.dtypes.items()} == dtypes, name
        pd.testing.assert_frame_equal(data.read_table(folder, name), df)
        if name != "events.csv":
            assert len(df), f"{name} is empty: the checks below would pass vacuously"
        raw = pd.read_csv(folder / name, dtype=str, keep_default_na=False)
        for c in cols:
            col = df[c["name"]]
            where = f"{fmt}/{name}: {c['name']}"
            if c["type"].startswith("bool"):
                assert raw[c["name"]].isin(["true", "false", ""]).all(), f"{where}: a bool is written true/false"
            if not c["type"].endswith("?"):
                assert col.notna().all(), f"{where} ({c['type']}) has empty cells"
            if c["values"]:
                assert set(col.dropna().unique()) <= set(c["values"]), f"{where}: values outside {c['values']}"
            if c["type"].startswith("timestamp"):
                pd.to_datetime(col.dropna(), utc=True, format="ISO8601")  # raises on anything else
            if c["type"].startswith("json"):
                for v in col.dropna():
                    json.loads(v)
    if fmt == "tidy":
        tt = data.read_table(folder, "target_ticks")
        contained = tt[tt.contained]
        assert contained["contained"].all() and len(contained) == int(tt["contained"].sum())
        assert len(tt[~tt.contained]) + len(contained) == len(tt)
        ht = data.read_table(folder, "herder_ticks")
        assert str(ht["keys"].dtype) == "Int64" and str(ht["target"].dtype) == "Int64"


# ---------------------------------------------------------------- b. participant x trial


def test_participant_by_trial_table_has_each_participants_assignment(export, expected):
    tidy = export / "tidy"
    participants = data.read_table(tidy, "participants")
    pt = data.read_table(tidy, "participant_trials")
    trials = data.read_table(tidy, "trials")
    herders = data.read_table(tidy, "trial_herders")
    assert participants["participant_id"].is_unique and trials["trial_id"].is_unique
    assert not pt.duplicated(["participant_id", "trial_id"]).any()

    seat = pt[["participant_id", "trial_id", "herder"]]
    # The participant's own herder slot names them.
    own = seat.merge(herders, on=["trial_id", "herder"], how="left", validate="one_to_one", suffixes=("", "_slot"))
    assert (own["kind"] == "human").all() and (own["participant_id_slot"] == own["participant_id"]).all()
    # participants ⋈ trials ⋈ the partner's trial_herders row (none in a solo trial).
    partner = herders.astype({"herder": "Int64"}).add_prefix("partner_").rename(columns={"partner_trial_id": "trial_id"})
    partner = seat.merge(partner, on="trial_id", how="inner")
    partner = partner[partner["partner_herder"] != partner["herder"]]
    assert not partner.duplicated(["participant_id", "trial_id"]).any(), "one partner at most (two-herder rooms)"
    table = (
        seat.merge(participants[["participant_id", "corral_study_id", "session_index", "aa_condition", "player_swap"]],
                   on="participant_id", how="inner", validate="many_to_one")
        .merge(trials.drop(columns=["profile"]), on="trial_id", how="inner", validate="many_to_one")
        .merge(partner, on=["participant_id", "trial_id", "herder"], how="left", validate="one_to_one")
    )
    assert len(table) == len(seat), "every participant x trial resolves to its participant and trial"
    assert (table["partner_herder"].notna() == (table["n_herders"] == 2)).all() and table["n_herders"].isin([1, 2]).all()

    for r in table.to_dict("records"):
        exp = expected.get(int(r["participant_id"]))
        assert exp is not None, f"participant {r['participant_id']} played but is not in expected.json"
        what = f"participant {r['participant_id']}, trial {r['trial_id']}"
        assert not pd.isna(r["aa_condition"]) and r["aa_condition"] == exp["aa_condition"], what
        assert r["study_id"] == r["corral_study_id"], what
        if r["n_herders"] == 1:
            assert pd.isna(r["partner_kind"]) and pd.isna(r["partner_policy"]), f"{what}: a solo trial has no partner"
            continue
        assert r["partner_kind"] == "artificial", what
        assert not pd.isna(r["partner_policy"]) and r["partner_policy"] == exp["policy"], what
        if exp["model_sha256"] is None:
            assert pd.isna(r["partner_model_sha256"]), what
        else:
            assert r["partner_model_sha256"] == exp["model_sha256"], what
            assert re.fullmatch(r"[0-9a-f]{64}", r["partner_model_sha256"]), what
    counts = table.groupby("participant_id").size().to_dict()
    with_aa = table[table["partner_kind"] == "artificial"].groupby("participant_id").size().to_dict()
    for pid, exp in expected.items():
        assert pid in set(participants["participant_id"]), f"participant {pid} is not in participants.csv"
        assert counts.get(pid, 0) == exp["trials"], f"participant {pid}: {counts.get(pid, 0)} trials, expected {exp['trials']}"
        assert with_aa.get(pid, 0) > 0, f"participant {pid} never had an AA partner: nothing to check the policy against"
    assert len({e["aa_condition"] for e in expected.values()}) >= 2, "a study with two or more AA conditions"
    assert any(e["model_sha256"] for e in expected.values()), "at least one learned policy (a model hash to check)"

    # participant_trials.csv's own columns say the same as the joins.
    joined = table.sort_values(["participant_id", "trial_id"]).reset_index(drop=True)
    own_cols = pt.sort_values(["participant_id", "trial_id"]).reset_index(drop=True)
    for c in own_cols.columns:
        pd.testing.assert_series_equal(own_cols[c], joined[c], check_dtype=False, check_names=False, obj=f"participant_trials.{c}")


# ---------------------------------------------------------------- c. engagement from tKrun

_HERDER = re.compile(r"^(p\d+|hA\d+)x$")
_COW = re.compile(r"^t(\d+)x$")


def _first_appearances(ids: np.ndarray) -> list[int]:
    return [int(x) for x in pd.unique(ids)]


def test_engagement_from_unity_tkrun_gives_the_selection_orders(export):
    u = export / "unity"
    herders = data.read_table(u, "trial_herders")
    selection = data.read_table(u, "selection")
    trials = data.read_table(u, "trials")
    expected = {k: list(g.sort_values("order")["target"]) for k, g in selection.groupby(["trial_id", "herder"])}
    files = sorted((u / "unity").rglob("*.csv"))
    assert files, f"no Unity files under {u / 'unity'}"
    got: dict[tuple[int, int], list[int]] = {}
    for f in files:
        m = re.search(r"_trial(\d+)(?:_[a-z_]+)?$", f.stem)
        assert m, f"{f.name}: no _trial{{id}} in the name"
        tid = int(m.group(1))
        df = pd.read_csv(f, dtype=str, keep_default_na=False)
        slots = herders[herders["trial_id"] == tid].set_index("unity_column")["herder"]
        prefixes = [_HERDER.match(c).group(1) for c in df.columns if _HERDER.match(c)]
        assert sorted(prefixes) == sorted(slots.index), f"{f.name}: herder columns vs trial_herders.unity_column"
        cows = sorted(int(_COW.match(c).group(1)) for c in df.columns if _COW.match(c))
        assert len(df), f"{f.name}: a finished trial with no rows"
        num = lambda c: np.array(df[c].tolist(), dtype=float)  # noqa: E731 (exact: the export writes shortest decimals)
        tx = np.stack([num(f"t{k}x") for k in cows], axis=1)
        tz = np.stack([num(f"t{k}z") for k in cows], axis=1)
        run = np.stack([df[f"t{k}run"].map({"True": True, "False": False}).to_numpy(bool) for k in cows], axis=1)
        assert df[[f"t{k}run" for k in cows]].isin(["True", "False"]).all().all(), f"{f.name}: tKrun not True/False"
        # tKrun as the codebook defines it: some herder within 10 m of cow K in the previous row.
        near = np.zeros_like(run)
        for p in prefixes:
            dx, dz = tx - num(p + "x")[:, None], tz - num(p + "z")[:, None]
            near |= dx * dx + dz * dz < RADIUS * RADIUS
        assert not run[0].any() and (run[1:] == near[:-1]).all(), f"{f.name}: tKrun is not 'a herder within 10 m in the previous row'"
        # The original analyses: per row the nearest cow within 10 m of the herder among those whose tKrun holds.
        for p in prefixes:
            dx, dz = tx - num(p + "x")[:, None], tz - num(p + "z")[:, None]
            d2 = dx * dx + dz * dz
            cand = np.where(run & (d2 < RADIUS * RADIUS), d2, np.inf)
            engaged = np.isfinite(cand).any(axis=1)
            nearest = np.argmin(cand, axis=1)  # ties: the lower index, as the export's rule
            got[(tid, int(slots[p]))] = [cows[i] for i in _first_appearances(nearest[engaged])]
    in_files = {t for t, _ in got}
    assert in_files == set(trials["trial_id"]), "one Unity file per exported (finished) trial"
    for key in sorted(got):
        assert got[key] == expected.get(key, []), f"trial {key[0]} herder {key[1]}: from tKrun {got[key]}, selection.csv {expected.get(key, [])}"
    assert set(expected) <= set(got)
    assert sum(1 for o in got.values() if o) > 0, "no herder engaged any cow: the comparison would be vacuous"
    # The same database's tidy export has the same orders for these trials.
    tidy_sel = data.read_table(export / "tidy", "selection")
    tidy_sel = tidy_sel[tidy_sel["trial_id"].isin(in_files)].sort_values(["trial_id", "herder", "order"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(tidy_sel, selection.sort_values(["trial_id", "herder", "order"]).reset_index(drop=True))


# ---------------------------------------------------------------- the loaders on it


def test_the_loaders_read_the_tidy_and_unity_exports_alike(export, expected):
    tidy = {t.key: t for t in data.load(export / "tidy")}
    unity = {t.key: t for t in data.load(export / "unity")}
    herders = data.read_table(export / "tidy", "trial_herders")
    assert unity and set(unity) <= set(tidy)
    for key, u in unity.items():
        t = tidy[key]
        assert (t.kinds, t.policies, t.participants, t.selection_order, t.condition, t.outcome) == (
            u.kinds, u.policies, u.participants, u.selection_order, u.condition, u.outcome), key
        assert np.array_equal(t.herders, u.herders) and np.array_equal(t.targets, u.targets), key
        assert np.array_equal(t.contained, u.contained) and np.array_equal(t.time, u.time), key
    for key, t in tidy.items():
        rows = herders[herders["trial_id"] == int(key.removeprefix("trial"))].sort_values("herder")
        assert t.kinds == list(rows["kind"]) and t.herders.shape[1] == len(rows), key
        humans = [p for p in t.participants if p is not None]
        assert len(humans) == 1 and humans[0] in expected, f"{key}: one participant per trial in this study"
        for kind, pol in zip(t.kinds, t.policies):
            assert pol == (expected[humans[0]]["policy"] if kind == "artificial" else None), key


# ---------------------------------------------------------------- e. Parquet


def test_the_parquet_export_holds_the_same_tables_with_the_codebook_types(export):
    """`corral export --format parquet`: every tidy table as Parquet, read by pyarrow and
    pandas, with the codebook's types, equal to the CSV tables row by row."""
    import pyarrow as pa  # in python/requirements.txt
    import pyarrow.parquet as pq

    folder, tidy = export / "parquet", export / "tidy"
    cb = json.loads((folder / "codebook.json").read_text())
    assert cb["format"] == "parquet"
    want = {n.replace(".csv", ".parquet") for n in TABLES | TICK_TABLES}
    assert {p.name for p in folder.glob("*.parquet")} == want == set(cb["tables"])
    arrow_type = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "string": pa.string(),
                  "timestamp": pa.string(), "json": pa.string()}
    for name, table in cb["tables"].items():
        t = pq.read_table(folder / name)
        cols = table["columns"]
        assert t.schema.names == [c["name"] for c in cols], name
        for c in cols:
            field = t.schema.field(c["name"])
            assert field.type == arrow_type[c["type"].rstrip("?")], (name, c["name"], field.type)
            assert field.nullable == c["type"].endswith("?") or t.column(c["name"]).null_count == 0, (name, c["name"])
        df = t.to_pandas().astype({c["name"]: c["pandas_dtype"] for c in cols})
        csv = data.read_table(tidy, name.replace(".parquet", ".csv"))
        assert len(df) == len(csv) > 0 or name in {"selection.parquet"}, name
        pd.testing.assert_frame_equal(df.reset_index(drop=True), csv.reset_index(drop=True), check_dtype=True, obj=name)


def test_a_plain_read_parquet_gives_the_codebook_dtypes(export):
    """`pd.read_parquet(file)` with no arguments: every column has the codebook's pandas dtype
    (nullable integers `Int64`, strings `string`, flags `boolean`) whether or not the column
    has a blank in this export, and a plain range index."""
    folder = export / "parquet"
    cb = json.loads((folder / "codebook.json").read_text())
    for name, table in cb["tables"].items():
        df = pd.read_parquet(folder / name)
        got = {c: str(t) for c, t in df.dtypes.items()}
        want = {c["name"]: c["pandas_dtype"] for c in table["columns"]}
        assert got == want, (name, {k: (got.get(k), v) for k, v in want.items() if got.get(k) != v})
        assert isinstance(df.index, pd.RangeIndex), name
