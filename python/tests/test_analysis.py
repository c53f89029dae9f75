"""corral.analysis: appendix A's cases, agreement with similaritymeasures, trace maps,
overlap, the 36 offline policies through the bindings, the fit's plumbing, the loaders on
the reference data, and the CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import similaritymeasures as sm

from corral.analysis import data, fit, overlap, policies, traces, trajectories
from corral.analysis.similarity import dtw, dtw_numpy, frechet, hausdorff, measures

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "reference-data"


# ---------------------------------------------------------------- appendix A


def test_table_a1_parallel_lines_and_concentric_arcs():
    x = np.linspace(0, 10, 100)
    a = np.column_stack([x, np.zeros(100)])
    b = np.column_stack([x, np.full(100, 5.0)])
    assert measures(a, b) == pytest.approx({"dtw": 500.0, "frechet": 5.0, "hausdorff": 5.0}, abs=1e-9)
    th = np.linspace(0, np.pi, 100)
    r1 = np.column_stack([3 * np.cos(th), 3 * np.sin(th)])
    r2 = np.column_stack([5 * np.cos(th), 5 * np.sin(th)])
    assert measures(r1, r2) == pytest.approx({"dtw": 200.0, "frechet": 2.0, "hausdorff": 2.0}, abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_agrees_with_similaritymeasures_on_random_curves(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(int(rng.integers(20, 80)), 2)).cumsum(axis=0)
    b = rng.normal(size=(int(rng.integers(20, 80)), 2)).cumsum(axis=0)
    ref_dtw, _ = sm.dtw(a, b)
    assert dtw(a, b) == pytest.approx(ref_dtw, rel=1e-12)
    assert dtw_numpy(a, b) == pytest.approx(ref_dtw, rel=1e-12)
    assert frechet(a, b) == pytest.approx(sm.frechet_dist(a, b), rel=1e-12)
    from scipy.spatial.distance import directed_hausdorff

    assert hausdorff(a, b) == pytest.approx(max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0]), rel=1e-12)


def test_dtw_is_not_the_root_sum_square_convention():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 3.0], [1.0, 4.0]])
    assert dtw(a, b) == pytest.approx(7.0)  # 3 + 4, not sqrt(9 + 16)


# ---------------------------------------------------------------- ch. 4 preprocessing


def test_trim_resample_band_and_coverage():
    n = 300
    herder = np.column_stack([np.linspace(-30, 0, n), np.zeros(n)])
    ta = np.tile([[-9.0, 0.0]], (n, 1))[:, None, :]
    # The herder is within 10 m of the TA from x = -19 on, to its end.
    end = trajectories.last_influence_index(herder, ta)
    assert herder[end, 0] == pytest.approx(0.0)
    ta2 = np.tile([[-25.0, 0.0]], (n, 1))[:, None, :]
    cut = trajectories.last_influence_index(herder, ta2)
    assert herder[cut, 0] < -15 + 0.2 and herder[cut + 1, 0] >= -15
    r = trajectories.resample(herder, 1000)
    assert r.shape == (1000, 2) and r[0, 0] == -30 and r[-1, 0] == pytest.approx(0)
    assert trajectories.path_length(r) == pytest.approx(30.0)
    # Paths offset by +-1 m: the mean is the middle line, the SD of the (constant 1 m) distances is 0.
    x = np.linspace(0, 50, 1000)
    paths = [np.column_stack([x, np.full(1000, dy)]) for dy in (-1.0, 1.0, -3.0, 3.0)]
    mean = trajectories.mean_trajectory(paths)
    assert np.allclose(mean[:, 1], 0)
    hw = trajectories.band_halfwidth(paths, mean)
    assert hw == pytest.approx(1.645 * np.std([1.0] * 2000 + [3.0] * 2000))
    assert trajectories.coverage(paths[0], mean, hw) == 1.0
    assert trajectories.coverage(paths[2], mean, hw) == 0.0
    half = np.column_stack([x, np.where(x < 25, 0.0, 10.0)])
    assert trajectories.coverage(half, mean, 2.0) == pytest.approx(25 / (50 + 10), abs=0.02)
    assert trajectories.error(paths[1], mean) == pytest.approx(1.0)


# ---------------------------------------------------------------- trace maps


def test_trace_maps_bins_threshold_and_leave_one_out():
    assert traces.SHAPE == (24, 18)
    # 200 samples in the bin [0, 5) x [0, 5): weight sqrt(200) > 10; 50 samples elsewhere: sqrt(50) < 10.
    dense = np.full((200, 2), 2.5)
    sparse = np.full((50, 2), -32.5)
    w = traces.weighted_map([dense, sparse])
    assert w[12, 9] == pytest.approx(np.sqrt(200)) and w[5, 2] == pytest.approx(np.sqrt(50))
    b = traces.binary_map(w)
    assert b.sum() == 1 and b[12, 9]
    both = np.vstack([dense[:1], sparse[:1]])
    assert traces.binary_trace(both, b) == 0.5
    assert traces.weighted_trace(both, w) == pytest.approx((np.sqrt(200) + np.sqrt(50)) / 2)
    # Leave-one-out: a path alone in its bins scores 0 against the others' map.
    loo = traces.leave_one_out([dense, dense.copy(), sparse])
    assert loo[0]["binary"] == 1.0 and loo[2]["binary"] == 0.0
    grouped = traces.leave_one_out([dense, dense.copy(), sparse], groups=["a", "a", "b"])
    assert grouped[0]["binary"] == 0.0, "the group's own samples are left out"
    s = traces.surrogate_scores(dense[:3], [dense, dense.copy(), sparse], groups=["a", "b", "c"])
    assert [x["binary"] for x in s] == [1.0, 1.0, 1.0]


# ---------------------------------------------------------------- overlap


def test_overlap_conventions():
    n = 100
    herder = np.column_stack([np.linspace(-40, 40, n), np.zeros(n)])
    targets = np.tile([[-32.0, 0.0], [32.0, 0.0]], (n, 1, 1))
    one = overlap.engagement_onehot(herder, targets)
    ids = overlap.engagement_ids(herder, targets)
    assert one.shape == (n, 2) and set(np.unique(ids)) == {0, 1, 2}
    assert ids[0] == 1 and ids[-1] == 2 and ids[n // 2] == 0
    assert overlap.overlap_thesis(one, one) == 1.0 and overlap.overlap_code(ids, ids) == 1.0
    # A herder that engages the TAs in the other order.
    back = herder[::-1]
    o = overlap.overlap(herder, targets, back, targets)
    assert o["code"] < 0.8, o
    assert 1 - o["thesis"] == pytest.approx(dtw(one, overlap.engagement_onehot(back, targets)) / n**2)
    assert o["thesis"] > o["code"], "the product of lengths normalises far more"


# ---------------------------------------------------------------- the 36 policies (Rust)


def _scene(order):
    """A herder that visits three TAs (on a circle of radius 30) in `order`, one tick each."""
    tas = np.array([[30.0, 0.0], [0.0, 30.0], [-30.0, 0.0]])
    ticks = [np.array([[0.0, -40.0]])] + [tas[i : i + 1] * 1.05 for i in order]
    herders = np.stack(ticks)
    targets = np.tile(tas, (len(ticks), 1, 1))
    return data.Trial(key=f"t{order}", condition="c#1", time=np.arange(len(ticks)) * 0.02, herders=herders,
                      targets=targets, contained=np.zeros(targets.shape[:2], bool), kinds=["human"], policies=[None])


def test_offline_policies_through_the_bindings():
    ps = policies.policies()
    assert len(ps) == 36 and len({p["name"] for p in ps}) == 36
    assert sum(p["collinear"] for p in ps) == 18
    t = _scene([0, 1, 2])
    assert policies.engagement_order(t) == [0, 1, 2]
    pred = policies.predict(t)
    # From (0, -40) the TA at (30, 0) is closest (50 m) and (-30, 0) too; ties go to the lower index.
    assert pred["initial-closest-distance"][0] == 0
    assert pred["initial-furthest-cz"] == [0, 1, 2]  # all 30 m from the CZ: index order
    # Successive closest distance: from each visited TA the next nearest.
    assert pred["successive-closest-distance"] == [0, 1, 2]
    res = policies.score([t, _scene([2, 1, 0]), _scene([1, 0, 2])])
    assert res["trials"] == 3
    tab = res["table"]
    assert tab["excl_n"].sum() == 3, "each trial credited once"
    sd = tab.set_index("name").loc["successive-closest-distance"]
    assert sd["non_excl_n"] >= 1
    assert res["observed"] == [[0, 1, 2], [2, 1, 0], [1, 0, 2]]


def test_policy_scoring_on_the_recordings():
    trials = data.load_recordings(REF / "recordings")
    multi = [t for t in trials if t.n_targets >= 2]
    res = policies.score(multi, herders="all")
    # Only one multi-target recording is a full trial (the rest stop before any engagement).
    assert res["trials"] == 1 and [0, 1, 2] in res["observed"]
    assert len(res["table"]) == 37
    hits = set(res["table"][res["table"]["non_excl_n"] == 1]["name"])
    assert "successive-collinear-closest-angle" in hits, hits
    assert res["seconds"] < 1.0


# ---------------------------------------------------------------- loaders


def test_loaders_read_the_reference_data():
    trials = data.load(REF / "recordings")
    assert len(trials) >= 8
    hh = [t for t in trials if "session4234__trialIdentifier01" in t.key][0]
    assert hh.herders.shape[1] == 1 and hh.n_targets == 3 and hh.kinds == ["human"]
    assert hh.condition_trial_id == 1 and hh.group == "session4234"
    haa = [t for t in trials if t.key.startswith("Model1HumanSensitivePlay")][0]
    assert haa.kinds == ["human", "artificial"] and haa.aa_type == "hs-drl" and haa.n_targets == 5
    means = data.load_mean_trajectories(REF / "mean-human-trajectories")
    assert sorted(means) == list(range(6, 18)) and means[6].shape == (1000, 2)
    cond = data.load_conditions(REF / "conditions" / "iniExperimentA.csv")
    assert np.allclose(means[6][0], cond.loc[6, ["p1_x", "p1_z"]].to_numpy(float), atol=0.5)


_TRIALS_V2 = ("trial_id,room_id,room_kind,room_purpose,study_id,block_index,block_name,block_kind,trial_index,condition_source,"
              "condition_trial_id,seed,time_limit_s,outcome,end_reason,started_at,ended_at,duration_s,ticks,n_herders,n_targets,profile")
_HERDERS_V2 = "trial_id,herder,kind,unity_column,participant_id,policy,model_name,model_sha256,parameters,path_length_m,n_engaged"
# The codebook.json entries of the tick tables (server/src/codebook.rs).
_TICK_DTYPES = {
    "herder_ticks.csv": {"trial_id": "int64", "tick": "int64", "time_s": "float64", "herder": "int64", "x": "float64", "y": "float64",
                         "heading_deg": "float64", "vx": "float64", "vy": "float64", "keys": "Int64", "target": "Int64"},
    "target_ticks.csv": {"trial_id": "int64", "tick": "int64", "time_s": "float64", "target": "int64", "x": "float64", "y": "float64",
                         "vx": "float64", "vy": "float64", "contained": "boolean"},
}


def _unity_columns(kinds):
    n = {"p": 0, "hA": 0}
    out = []
    for k in kinds:
        p = "hA" if k == "artificial" else "p"
        out.append(f"{p}{n[p]}")
        n[p] += 1
    return out


def _write_tidy(folder: Path, trials: list[data.Trial], aa_policies=None):
    """A tidy export in the layout server/src/export.rs writes (schema corral-export/2):
    trial 7 + i in room 1 + i, herder and target ticks in their own tables, per herder
    slot a trial_herders.csv row, the engagement orders in selection.csv."""
    hrows, trows, info, herders, sel = [], [], [], [], []
    for n, trial in enumerate(trials):
        tid, room = 7 + n, 1 + n
        for k in range(len(trial.time)):
            for h in range(trial.herders.shape[1]):
                human = trial.kinds[h] == "human"
                hrows.append([tid, k, k * 0.02, h, *trial.herders[k, h], 0.0, 0.0, 0.0, 0 if human else "", "" if human else 1])
            for i in range(trial.n_targets):
                trows.append([tid, k, k * 0.02, i, *trial.targets[k, i], 0.0, 0.0, "true" if trial.contained[k, i] else "false"])
        info.append(f"{tid},{room},solo,public,,,,,0,studies/x/iniExperimentB.csv,3,0,60.0,contained,,2026-01-01T00:00:00Z,"
                    f"2026-01-01T00:00:01Z,1.0,{len(trial.time) - 1},{len(trial.kinds)},{trial.n_targets},thesis\n")
        for h, (kind, col) in enumerate(zip(trial.kinds, _unity_columns(trial.kinds))):
            pol = (aa_policies or {}).get(h, "sca") if kind == "artificial" else ""
            order = policies.engagement_order(trial, h)
            herders.append(f"{tid},{h},{kind},{col},{'' if kind == 'artificial' else 40 + n},{pol},,,,1.0,{len(order)}\n")
            sel += [f"{tid},{h},{j + 1},{c},{j}\n" for j, c in enumerate(order)]
    hcols = list(_TICK_DTYPES["herder_ticks.csv"])
    tcols = list(_TICK_DTYPES["target_ticks.csv"])
    pd.DataFrame(hrows, columns=hcols).to_csv(folder / "herder_ticks.csv", index=False)
    pd.DataFrame(trows, columns=tcols).to_csv(folder / "target_ticks.csv", index=False)
    (folder / "trials.csv").write_text(_TRIALS_V2 + "\n" + "".join(info))
    (folder / "trial_herders.csv").write_text(_HERDERS_V2 + "\n" + "".join(herders))
    (folder / "selection.csv").write_text("trial_id,herder,order,target,tick\n" + "".join(sel))
    tables = {name: {"row": "", "columns": [{"name": c, "type": "", "unit": "", "values": [], "meaning": "", "pandas_dtype": d}
                                            for c, d in cols.items()]} for name, cols in _TICK_DTYPES.items()}
    (folder / "codebook.json").write_text(json.dumps({"schema": "corral-export/2", "format": "tidy", "tables": tables}))


def _write_tidy_v1(folder: Path, trials: list[data.Trial]):
    """A tidy export of schema corral-export/1: one ticks.csv, list cells in trials.csv."""
    rows, info = [], []
    cols = "room_id,trial_id,trial_index,condition_trial_id,tick,time_s,agent,kind,x,y,heading_deg,vx,vy,keys,target,contained".split(",")
    for n, trial in enumerate(trials):
        tid, room = 7 + n, 1 + n
        for k in range(len(trial.time)):
            for h in range(trial.herders.shape[1]):
                rows.append([room, tid, 0, 3, k, round(k * 0.02, 2), f"h{h}", trial.kinds[h], *trial.herders[k, h], 0, 0, 0, "", "", ""])
            for i in range(trial.n_targets):
                rows.append([room, tid, 0, 3, k, round(k * 0.02, 2), f"t{i}", "target", *trial.targets[k, i], "", 0, 0, "", "",
                             str(bool(trial.contained[k, i])).lower()])
        info.append(f"{tid},{room},0,studies/x/iniExperimentB.csv,3,0,60,contained,,2026-01-01T00:00:00Z,1.0,3,"
                    f"{' '.join(trial.kinds)},1.0,0 1 2,thesis\n")
    pd.DataFrame(rows, columns=cols).to_csv(folder / "ticks.csv", index=False)
    (folder / "trials.csv").write_text(
        "trial_id,room_id,trial_index,condition_source,condition_trial_id,seed,time_limit_s,outcome,end_reason,started_at,duration_s,ticks,herder_kinds,path_length_m,selection_order,profile\n"
        + "".join(info))


def test_tidy_export_schema_1_still_loads(tmp_path):
    t = _scene([0, 1, 2])
    t.contained[-1] = True
    _write_tidy_v1(tmp_path, [t])
    assert data.schema(tmp_path) == 1
    (back,) = data.load(tmp_path)
    assert np.allclose(back.herders, t.herders) and np.allclose(back.targets, t.targets)
    assert (back.contained == t.contained).all() and back.kinds == ["human"] and back.policies == [None]
    assert back.condition == "iniExperimentB.csv#3" and back.outcome == "contained" and back.selection_order == [[0, 1, 2]]
    assert back.group == "room1" and back.profile == "thesis"
    with pytest.raises(FileNotFoundError, match="codebook.json"):
        data.read_table(tmp_path, "trials")


def test_tidy_export_schema_2_kinds_policies_selection_and_read_table(tmp_path):
    """An AA in slot 0 and a human in slot 1: kinds and policies from trial_herders.csv,
    the orders from selection.csv, contained from target_ticks.csv's true/false."""
    t = _scene([2, 1, 0])
    aa = _scene([0, 1, 2])
    two = data.Trial(**{**t.__dict__, "herders": np.concatenate([aa.herders, t.herders], axis=1), "kinds": ["artificial", "human"],
                        "policies": ["onnx:hs-drl", None]})
    two.contained[-1, 1] = True
    _write_tidy(tmp_path, [two], aa_policies={0: "onnx:hs-drl"})
    assert data.schema(tmp_path) == 2
    (back,) = data.load(tmp_path)
    assert back.kinds == ["artificial", "human"] and back.policies == ["onnx:hs-drl", None] and back.aa_type == "onnx:hs-drl"
    assert back.selection_order == [[0, 1, 2], [2, 1, 0]] and back.participants == [None, 40]
    assert np.allclose(back.herders, two.herders) and (back.contained == two.contained).all()
    assert np.allclose(back.time, np.arange(len(t.time)) * 0.02)
    tt = data.read_table(tmp_path, "target_ticks")
    assert str(tt.contained.dtype) == "boolean" and len(tt[tt.contained]) == 1
    ht = data.read_table(tmp_path, "herder_ticks.csv")
    assert str(ht["keys"].dtype) == "Int64" and ht["keys"].isna().sum() == len(t.time)
    assert ht[ht.herder == 0]["target"].eq(1).all() and ht[ht.herder == 1]["target"].isna().all()
    with pytest.raises(KeyError, match="participants.csv"):
        data.read_table(tmp_path, "participants")


def test_tidy_export_round_trip_and_report(tmp_path):
    t = _scene([0, 1, 2])
    other = _scene([0, 1, 2])
    other.herders = other.herders + np.array([0.0, 1.0])  # a second participant, 1 m to the north
    _write_tidy(tmp_path, [t, other])
    back, back2 = data.load(tmp_path)
    assert np.allclose(back.herders, t.herders) and np.allclose(back.targets, t.targets)
    assert back.condition == "iniExperimentB.csv#3" and back.outcome == "contained" and back.selection_order == [[0, 1, 2]]
    assert back.group == "room1" and back2.group == "room2" and back.profile == "thesis"
    from corral.analysis.report import report

    s = report(tmp_path, tmp_path / "out", max_figures=1)
    assert (tmp_path / "out" / "summary.md").is_file() and (tmp_path / "out" / "policies.csv").is_file()
    assert any(f.endswith("trajectories_iniExperimentB_csv_3.png") for f in s["figures"])
    assert s["policies"]["trials"] == 2
    # Leave-one-group-out: each participant is scored against the other alone.
    h = pd.read_csv(tmp_path / "out" / "herders.csv")
    p0, _ = trajectories.human_path(back)
    p1, _ = trajectories.human_path(back2)
    expect = dtw(trajectories.resample(p0), trajectories.resample(p1)) / 1000
    assert h["error_m"].tolist() == pytest.approx([expect, expect])
    t41 = pd.read_csv(tmp_path / "out" / "table41.csv")
    assert t41["n"].tolist() == [2] and t41["path_length_mean"][0] == pytest.approx(trajectories.path_length(p0))


# ---------------------------------------------------------------- fitting


def test_simulation_against_a_mean_trajectory_and_one_slsqp_step():
    means = data.load_mean_trajectories(REF / "mean-human-trajectories")
    r = fit.sim_error(6, means[6])
    assert r["outcome"] == "contained" and 0 < r["error_m"] < 10 and r["path_length_m"] > 20
    # The heading convention matters: the condition's own heading gives another path.
    r2 = fit.sim_error(6, means[6], start="condition")
    assert r2["error_m"] != r["error_m"]
    # The objective responds to the fitted parameters, and SLSQP moves them inside the bounds.
    f0 = fit.objective([0.1, 0.4], ["c1", "c2"], fit.THESIS, 6, means[6])
    f1 = fit.objective([0.8, 0.8], ["c1", "c2"], fit.THESIS, 6, means[6])
    assert f0 != f1
    runs = fit.fit_trial(6, means[6], ["c1", "c2"], [(0.1, 0.9), (0.1, 0.9)], np.array([[0.5, 0.5]]), fit.THESIS, maxiter=2)
    assert len(runs) == 1 and all(0.1 <= v <= 0.9 for v in runs[0]["x"]) and runs[0]["nfev"] >= 3


# ---------------------------------------------------------------- CLI


def test_cli_similarity(tmp_path):
    x = np.linspace(0, 10, 100)
    pd.DataFrame({"x": x, "y": 0.0}).to_csv(tmp_path / "a.csv", index=False)
    pd.DataFrame({"x": x, "y": 5.0}).to_csv(tmp_path / "b.csv", index=False)
    out = subprocess.run([sys.executable, "-m", "corral.analysis", "similarity", str(tmp_path / "a.csv"), str(tmp_path / "b.csv")],
                         capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == pytest.approx({"dtw": 500.0, "frechet": 5.0, "hausdorff": 5.0})


def test_unity_export_puts_herders_back_in_slot_order(tmp_path):
    """The Unity layout lists humans (p*) before AAs (hA*); trials.csv's herder_kinds give the slots."""
    (tmp_path / "unity").mkdir()
    cols = [f"p0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq")] + [f"hA0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq")]
    cols += [f"t0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq", "xv", "yv", "zv", "ct", "run")] + ["cZxpos", "cZy", "cZz", "time"]
    rows = [[1.0, 1, 2.0, 0, 0, 0, 1, -5.0, 1, -6.0, 0, 0, 0, 1, 10.0, 0.5, 10.0, 0, 0, 0, 1, 0, 0, 0, "False", "False", 0, 0.2, 0, 0.0],
            [1.5, 1, 2.0, 0, 0, 0, 1, -5.5, 1, -6.0, 0, 0, 0, 1, 10.0, 0.5, 10.0, 0, 0, 0, 1, 0, 0, 0, "False", "False", 0, 0.2, 0, 0.02]]
    pd.DataFrame(rows, columns=cols).to_csv(tmp_path / "unity" / "FirstPersonHerding_session4__trialIdentifier07_trialOrder01_trial9.csv", index=False)
    (tmp_path / "trials.csv").write_text(
        "trial_id,room_id,trial_index,condition_source,condition_trial_id,seed,time_limit_s,outcome,end_reason,started_at,duration_s,ticks,herder_kinds,path_length_m,selection_order\n"
        "9,4,0,iniExperimentC.csv,7,0,60,timeout,,x,0.02,1,artificial human,0.5 0.5, | \n")
    (t,) = data.load(tmp_path)
    assert t.kinds == ["artificial", "human"] and t.key == "trial9" and t.condition == "iniExperimentC.csv#7"
    assert np.allclose(t.herders[:, 0], [[-5.0, -6.0], [-5.5, -6.0]]), "slot 0 is the AA (hA0)"
    assert np.allclose(t.herders[:, 1], [[1.0, 2.0], [1.5, 2.0]])
    assert t.selection_order == [[], []]


@pytest.mark.parametrize("layout", ["flat", "original"])
def test_unity_export_schema_2_slots_policies_and_orders(tmp_path, layout):
    """Schema 2: trial_herders.csv's unity_column says which slot each p*/hA* column is;
    the original layout's files (no trial id in the name) match trials.csv by room,
    trialIdentifier and trialOrder."""
    cols = [f"p0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq")] + [f"hA0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq")]
    cols += [f"t0{s}" for s in ("x", "y", "z", "xq", "yq", "zq", "wq", "xv", "yv", "zv", "ct", "run")] + ["cZxpos", "cZy", "cZz", "time"]
    rows = [[1.0, 1, 2.0, 0, 0, 0, 1, -5.0, 1, -6.0, 0, 0, 0, 1, 10.0, 0.5, 10.0, 0, 0, 0, 1, 0, 0, 0, "False", "False", 0, 0.2, 0, 0.0],
            [1.5, 1, 2.0, 0, 0, 0, 1, -5.5, 1, -6.0, 0, 0, 0, 1, 10.0, 0.5, 10.0, 0, 0, 0, 1, 0, 0, 0, "True", "True", 0, 0.2, 0, 0.02]]
    if layout == "flat":
        d, name = tmp_path / "unity", "FirstPersonHerding_session4__trialIdentifier07_trialOrder02_trial9.csv"
    else:
        d = tmp_path / "session4" / "HumanPlayer2" / "ExperimentData"
        name = "Model1HumanSensitivePlay_FirstPersonHerding_session4__trialIdentifier07_trialOrder02_2026111_91011.csv"
    d.mkdir(parents=True)
    pd.DataFrame(rows, columns=cols).to_csv(d / name, index=False)
    # A header-only file (a trial without ticks) is skipped.
    (d / name.replace("07_trialOrder02", "08_trialOrder03").replace("trial9", "trial10")).write_text(",".join(cols[:14] + cols[-4:]) + "\n")
    (tmp_path / "trials.csv").write_text(_TRIALS_V2 + "\n"
                                         "9,4,human-aa,study,1,0,test,test,1,iniExperimentC.csv,7,0,60.0,timeout,,x,y,0.02,1,2,1,thesis\n")
    (tmp_path / "trial_herders.csv").write_text(_HERDERS_V2 + "\n9,0,artificial,hA0,,onnx:hs-drl,hs-drl,ab12,{},0.5,1\n"
                                                "9,1,human,p0,12,,,,,0.5,0\n")
    (tmp_path / "selection.csv").write_text("trial_id,herder,order,target,tick\n9,0,1,0,1\n")
    (tmp_path / "codebook.json").write_text(json.dumps({"schema": "corral-export/2", "format": "unity", "tables": {}}))
    (t,) = data.load(tmp_path)
    assert t.kinds == ["artificial", "human"] and t.key == "trial9" and t.condition == "iniExperimentC.csv#7"
    assert t.policies == ["onnx:hs-drl", None] and t.participants == [None, 12] and t.outcome == "timeout"
    assert np.allclose(t.herders[:, 0], [[-5.0, -6.0], [-5.5, -6.0]]), "slot 0 is the AA (hA0)"
    assert np.allclose(t.herders[:, 1], [[1.0, 2.0], [1.5, 2.0]])
    assert t.selection_order == [[0], []] and t.contained.tolist() == [[False], [True]]


def test_condition_summary_is_table_4_1s_row():
    x = np.linspace(0, 60, 600)
    humans = [np.column_stack([x, np.full(600, dy)]) for dy in (-2.0, -1.0, 0.0, 1.0, 2.0, 6.0)]
    times = [np.linspace(0, 20 + i, 600) for i in range(6)]
    sim = np.column_stack([x, np.full(600, 0.5)])
    s = trajectories.condition_summary(humans, times, sim)
    assert s["n"] == 6 and s["path_length_mean"] == pytest.approx(60.0)
    assert s["navigation_time_mean_s"] == pytest.approx(22.5)
    # The 90th-percentile human is the outlier 6 m out (mean at y = 1): error 5 m, outside the band.
    assert s["comp_human_error_m"] == pytest.approx(5.0)
    assert s["comp_human_coverage"] == 0.0
    assert s["sim_error_m"] == pytest.approx(0.5) and s["sim_coverage"] == 1.0


def test_simulate_out_folder(tmp_path):
    """`corral simulate --out` writes trial_NNN.csv: tick,time,agent,kind,x,y,heading,vx,vy,current_target."""
    lines = ["tick,time,agent,kind,x,y,heading,vx,vy,current_target"]
    for k in range(3):
        lines.append(f"{k},{k * 0.02:.2f},h0,aa,{20 - k},0,270,-5,0,0")
        lines.append(f"{k},{k * 0.02:.2f},t0,target,{12 - 0.1 * k:.4f},0,,0,0,")
    (tmp_path / "trial_004.csv").write_text("\n".join(lines) + "\n")
    (t,) = data.load(tmp_path)
    assert t.key == "trial_004" and t.condition_trial_id == 4 and t.kinds == ["artificial"]
    assert np.allclose(t.herders[:, 0, 0], [20, 19, 18]) and np.allclose(t.targets[:, 0, 0], [12, 11.9, 11.8])
    assert not t.contained.any()
    assert policies.engagement_order(t) == [0]


def test_distance_to_path_rust_and_numpy_agree():
    from corral.analysis.trajectories import distance_to_path, distance_to_path_numpy

    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([[5.0, 3.0], [-4.0, 3.0], [12.0, 5.0], [10.0, 0.0]])
    assert distance_to_path(pts, path).tolist() == pytest.approx([3.0, 5.0, 2.0, 0.0])
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(300, 2)) * 20, rng.normal(size=(200, 2)).cumsum(axis=0)
    assert distance_to_path(p, q) == pytest.approx(distance_to_path_numpy(p, q), rel=1e-12)


def test_report_scores_single_target_trials_against_the_thesis_mean(tmp_path):
    from corral.analysis.report import analyse

    mean = data.load_mean_trajectories(REF / "mean-human-trajectories")[6]
    n = len(mean)
    ta = np.tile(mean[-1] + [1.0, 0.0], (n, 1))[:, None, :]  # within 10 m at the end: nothing trimmed
    t = data.Trial(key="a", condition="iniExperimentA.csv#6", time=np.arange(n) * 0.02, herders=mean[:, None, :].copy(),
                   targets=ta, contained=np.zeros((n, 1), bool), kinds=["human"], policies=[None], group="p1")
    shifted = data.Trial(**{**t.__dict__, "key": "b", "group": "p2", "herders": t.herders + [0.0, 2.0]})
    rows = analyse([t, shifted], tmp_path, max_figures=0)["herders"].set_index("trial")
    assert rows.loc["a", "error_vs_thesis_mean_m"] == pytest.approx(0.0, abs=1e-9)
    # 2 m off at every index; warping may only shorten that.
    assert 1.0 < rows.loc["b", "error_vs_thesis_mean_m"] <= 2.0 + 1e-9
    other = data.Trial(**{**t.__dict__, "condition": "iniExperimentB.csv#6"})
    assert np.isnan(analyse([other], tmp_path, max_figures=0)["herders"]["error_vs_thesis_mean_m"][0])


SIMULATE_OUT = Path(__file__).resolve().parents[2] / "target" / "test-exports" / "simulate-out"


@pytest.mark.rust_outputs
def test_report_agrees_with_simulate_on_every_outcome_and_names_the_conditions(tmp_path):
    """`corral simulate --out` (written by server/tests/cli/simulate_cli.rs, which
    scripts/test runs first): `report` takes each trial's outcome and containment from the
    simulator, and names each condition after its file, not the folder."""
    if not (SIMULATE_OUT / "trials.jsonl").is_file():
        pytest.fail(f"{SIMULATE_OUT}: run the Rust tests first (cargo nextest run -p corral-server -E 'test(simulate)')", pytrace=False)
    from corral.analysis.report import report

    sim = {json.loads(line)["trial_id"]: json.loads(line) for line in (SIMULATE_OUT / "trials.jsonl").read_text().splitlines()}
    trials = data.load(SIMULATE_OUT)
    assert {t.condition_trial_id for t in trials} == set(sim)
    for t in trials:
        s = sim[t.condition_trial_id]
        assert t.condition == f"iniExperimentC#{t.condition_trial_id}"
        assert t.outcome == s["outcome"] and t.policies == s["policies"] and t.profile == "improved"
        # The simulator's own containment: all in at the end of a contained trial only.
        assert bool(t.contained[-1].all()) == (s["outcome"] == "contained")
        assert t.time[-1] == pytest.approx(s["duration_s"], abs=0.021)
    report(SIMULATE_OUT, tmp_path, max_figures=0)
    rows = pd.read_csv(tmp_path / "herders.csv")
    per = rows.groupby("trial")[["outcome", "contained", "condition"]].first()
    assert len(per) == len(sim)
    for trial, r in per.iterrows():
        s = sim[int(str(trial).split("_")[-1])]
        assert (r["outcome"], bool(r["contained"])) == (s["outcome"], s["outcome"] == "contained"), trial
        assert r["condition"].startswith("iniExperimentC#")


def test_similarity_asks_which_agent_of_a_simulate_out_file(tmp_path):
    """Given a `simulate --out` trial CSV, `similarity` takes one agent's rows (`--agent`)
    and refuses to mix them without it; a plain x,y CSV is read as it is."""
    lines = ["tick,time,agent,kind,x,y,heading,vx,vy,current_target,contained"]
    for k in range(4):
        lines.append(f"{k},{k * 0.02:.2f},h0,aa,{k},0,90,5,0,0,")
        lines.append(f"{k},{k * 0.02:.2f},t0,target,{k},5,,0,0,,false")
    (tmp_path / "trial_001.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "path.csv").write_text("x,y\n0,0\n1,0\n2,0\n3,0\n")
    run = lambda *a: subprocess.run([sys.executable, "-m", "corral.analysis", "similarity", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True)
    r = run(tmp_path / "trial_001.csv", tmp_path / "path.csv")
    assert r.returncode != 0 and "--agent" in r.stderr and "2 agents" in r.stderr
    r = run(tmp_path / "trial_001.csv", tmp_path / "path.csv", "--agent-a", "h0")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["dtw"] == pytest.approx(0.0)
    r = run(tmp_path / "trial_001.csv", tmp_path / "path.csv", "--agent-a", "t0")
    assert json.loads(r.stdout)["dtw"] == pytest.approx(20.0)
    r = run(tmp_path / "trial_001.csv", tmp_path / "path.csv", "--agent-a", "h7")
    assert r.returncode != 0 and "no agent 'h7'" in r.stderr
    r = run(tmp_path / "path.csv", tmp_path / "path.csv", "--agent", "h0")
    assert r.returncode != 0 and "no agent column" in r.stderr
