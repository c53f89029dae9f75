"""`_corral.play_trials` (every tick of a headless trial with any policy per slot) and
`corral.analysis.aa_overlap` (the AAs' decision overlap with SCA and with the recorded
humans, thesis ch. 7.3.1) on a few rows of iniExperimentC."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corral import _corral, run_trials
from corral.analysis import aa_overlap, overlap

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
HS = f"onnx:{MODELS / 'hs-drl.onnx'}"
SP = f"onnx:{MODELS / 'sp-drl.onnx'}"
ROWS = pd.read_csv(ROOT / "reference-data" / "conditions" / "iniExperimentC.csv")


def _first_engagements(herder, targets):
    on = overlap.engagement_onehot(herder, targets)
    first = [(int(np.argmax(on[:, k])), k) for k in range(on.shape[1]) if on[:, k].any()]
    return [k for _, k in sorted(first)]


# Its module-scoped fixture is computed once: the module's tests go to one pytest-xdist worker.
pytestmark = pytest.mark.xdist_group("aa_overlap")

@pytest.fixture(scope="module")
def played():
    return _corral.play_trials([HS, "sca"], conditions="C", trial_ids=[2, 9], time_limit_s=300.0)


def test_play_trials_every_tick_of_the_rows_asked(played):
    assert [p["trial_id"] for p in played] == [2, 9]
    for p in played:
        row = ROWS[ROWS.trial_id == p["trial_id"]].iloc[0]
        n, T = p["ticks"] + 1, int(row.num_targets)
        assert p["herders"].shape == (n, 2, 2) and p["targets"].shape == (n, T, 2)
        assert p["target_contained"].shape == (n, T) and p["time"].shape == (n,)
        assert np.allclose(np.diff(p["time"]), 0.02) and p["time"][0] == 0.0
        assert p["time"][-1] == pytest.approx(p["duration_s"])
        # The start state is the row's: herder slots p1, p2 and the TAs, from the file itself.
        assert np.allclose(p["herders"][0], [[row.p1_x, row.p1_z], [row.p2_x, row.p2_z]])
        assert np.allclose(p["targets"][0], [[row[f"t{k + 1}_x"], row[f"t{k + 1}_z"]] for k in range(T)])
        # The trajectories are the ones the summary was made of.
        steps = np.linalg.norm(np.diff(p["herders"], axis=0), axis=2).sum(axis=0)
        assert np.allclose(steps, p["path_length_m"], rtol=1e-9, atol=1e-6)
        for h in range(2):
            assert _first_engagements(p["herders"][:, h], p["targets"]) == p["selection_order"][h]
        assert p["contained"] == (p["outcome"] == "contained") == bool(p["target_contained"][-1].all())
        assert not p["target_contained"][-2].all() or not p["contained"]  # it ends at the first all-contained tick
        assert p["policies"][1] == "sca" and p["policies"][0] != "sca"


def test_play_trials_agrees_with_run_trials(played):
    summaries = {t["trial_id"]: t for t in run_trials([HS, "sca"], conditions="C", time_limit_s=300.0)}
    assert len(summaries) == len(ROWS)  # every two-herder row, where play_trials took two
    for p in played:
        s = summaries[p["trial_id"]]
        assert (p["duration_s"], p["contained"], p["selection_order"], p["policies"]) == (
            s["duration_s"], s["contained"], s["selection_order"], s["policies"])


def test_play_trials_is_bounded_and_checks_its_rows():
    for bad in (0.0, -1.0, 3600.5, math.inf, math.nan):
        with pytest.raises(ValueError, match="time_limit_s"):
            _corral.play_trials(["sca", "sca"], trial_ids=[7], time_limit_s=bad)
    with pytest.raises(ValueError, match="no trial 99"):
        _corral.play_trials(["sca", "sca"], trial_ids=[99])
    with pytest.raises(ValueError, match="2 herder slots, 1 policies"):
        _corral.play_trials(["sca"], trial_ids=[7])
    with pytest.raises(ValueError):
        _corral.play_trials(["sca", "nope"], trial_ids=[7])
    # A time limit that ends the trial: every tick up to it, no more.
    (p,) = _corral.play_trials(["sca", "sca"], trial_ids=[9], time_limit_s=2.0)
    assert p["outcome"] == "timeout" and p["ticks"] == 100 and p["herders"].shape == (101, 2, 2)


@pytest.fixture(scope="module")
def res():
    return aa_overlap.run(trials=[2, 3, 9], aas=("heuristic", "sp-drl"), stride=5, progress=False)


def test_heuristic_overlap_with_sca_is_one_and_learned_is_not(res):
    df = res["overlap"]
    sca = df[df.reference == "sca"]
    assert len(sca) == 2 * 2 * 3  # AA x slot x trial
    heur = sca[sca.aa == "heuristic"]
    assert (heur.overlap_thesis == 1.0).all() and (heur.overlap_code == 1.0).all()
    assert (heur.aa_order == heur.ref_order).all()
    sp = sca[sca.aa == "sp-drl"]
    assert sp.policy.str.endswith("sp-drl.onnx").all()
    assert ((df.overlap_code >= 0) & (df.overlap_code <= 1) & (df.overlap_thesis >= 0) & (df.overlap_thesis <= 1)).all()
    # The learned AA decides otherwise somewhere: its engagements leave SCA's.
    assert (sp.aa_order != sp.ref_order).any() and (sp.overlap_code < 1).any()
    assert ((sp.overlap_code < 1) == (sp.overlap_thesis < 1)).all()


def test_humans_are_found_by_their_start_positions(res):
    matched = {(m["trial_id"], m["slot"]): m["key"] for m in res["humans_matched"]}
    # The two recordings of iniExperimentC rows: a human-human trial 2 (the human in slot 0)
    # and a human-AA trial 3 (the human in slot 1, its HS-DRL AA in slot 0 not a human).
    assert set(matched) == {(2, 0), (3, 1)}
    assert "trialIdentifier02" in matched[(2, 0)] and "trialIdentifier03" in matched[(3, 1)]
    hum = res["overlap"][res["overlap"].reference == "human"]
    assert len(hum) == 2 * 2  # two humans x two AAs
    for r in hum.itertuples():
        a, b = map(int, r.ticks_compared.split("x"))
        assert a == b  # the AA's series cut to the recording's length


def test_summary_contrast_is_paired_against_the_heuristic(res):
    s = aa_overlap.summarise(res["overlap"], first_trial=1)
    a = s[(s.reference == "sca") & (s.n_targets == "all")].set_index("aa")
    assert a.loc["heuristic", "code_mean"] == 1.0 and a.loc["heuristic", "code_vs_heuristic"] == 0.0
    assert a.loc["sp-drl", "code_vs_heuristic"] == pytest.approx(a.loc["sp-drl", "code_mean"] - 1.0)
    assert a.loc["sp-drl", "n"] == 6
    five = s[(s.reference == "sca") & (s.n_targets == 5)].set_index("aa")
    assert set(five.index) == {"heuristic", "sp-drl"} and five.loc["sp-drl", "thesis_contrast"] == -0.051
    # Practice rows (1-6) are left out of the SCA summary by default.
    assert set(aa_overlap.summarise(res["overlap"]).query("reference == 'sca'").n_targets) == {5, "all"}


def test_cli_writes_tables_and_figure(tmp_path):
    out = aa_overlap.main(["--trials", "9", "--aas", "heuristic,hs-drl", "--stride", "5", "--out", str(tmp_path),
                           "--recordings", "none"])
    for f in ("overlap.csv", "summary.csv", "summary.md", "aa_overlap.png", "aa_overlap.svg", "meta.json"):
        assert (tmp_path / f).stat().st_size > 0, f
    md = (tmp_path / "summary.md").read_text()
    assert "| 5 | hs-drl |" in md and "No recording plays a played row." in md
    df = pd.read_csv(tmp_path / "overlap.csv")
    assert len(df) == 4 and set(df.aa) == {"heuristic", "hs-drl"}
    assert out["meta"]["trials"] == [9]


def test_parse_trials():
    assert aa_overlap.parse_trials("7-9,2") == [7, 8, 9, 2]
    assert aa_overlap.parse_trials(None) is None
