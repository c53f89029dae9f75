"""`corral.train select`: every candidate of every run played on one fresh set of starts,
ranked by dagger's rule (all contained, then the lowest mean)."""

import csv
import shutil

import pytest

from conftest import MODELS
from corral.train.selection import main, rank


def test_rank_puts_every_trial_contained_first_then_the_lowest_mean():
    rows = [
        {"model": "a", "success_rate": 1.0, "mean_completion_s": 61.0, "median_completion_s": 55.0},
        {"model": "b", "success_rate": 0.99, "mean_completion_s": 50.0, "median_completion_s": 50.0},
        {"model": "c", "success_rate": 1.0, "mean_completion_s": 60.0, "median_completion_s": 58.0},
    ]
    assert [r["model"] for r in rank(rows)] == ["c", "a", "b"]
    # Where none contains every trial, the mean decides (it counts each timeout as the
    # limit), not a one-trial difference in the share contained.
    rows = [
        {"model": "d", "success_rate": 0.9971, "mean_completion_s": 61.99, "median_completion_s": 58.74},
        {"model": "e", "success_rate": 0.996, "mean_completion_s": 61.10, "median_completion_s": 57.70},
    ]
    assert [r["model"] for r in rank(rows)] == ["e", "d"]


def test_runs_and_files_are_played_on_the_same_starts_and_ranked(tmp_path):
    run = tmp_path / "run"
    (run / "candidates").mkdir(parents=True)
    for name in ("hs-drl", "sp-drl"):
        for ext in (".onnx", ".card.json"):
            shutil.copy(MODELS / f"{name}{ext}", run / "candidates" / f"{name}{ext}")
    out = tmp_path / "sel.csv"
    rows = main(["--mode", "hs", "--validation", "random:3:9", str(run), str(MODELS / "hs-drl.onnx"), "--out", str(out)])
    assert len(rows) == 3 and all(r["trials"] == 6 for r in rows)
    assert rows == rank(rows)
    # The same model as a run's candidate and as a file: the same figures.
    same = [r for r in rows if r["model"].endswith("hs-drl.onnx")]
    assert len(same) == 2 and same[0]["mean_completion_s"] == same[1]["mean_completion_s"]
    with out.open() as f:
        assert [r["model"] for r in csv.DictReader(f)] == [r["model"] for r in rows]


def test_the_evaluation_file_and_missing_runs_are_refused(tmp_path):
    with pytest.raises(SystemExit, match="random:N:SEED"):
        main(["--mode", "hs", "--validation", "C", str(MODELS / "hs-drl.onnx")])
    with pytest.raises(SystemExit, match="no candidates"):
        main(["--mode", "hs", "--validation", "random:2:1", str(tmp_path)])
    with pytest.raises(SystemExit, match="neither"):
        main(["--mode", "hs", "--validation", "random:2:1", str(tmp_path / "nothing.onnx")])


def test_ship_copies_the_chosen_model_with_its_runs_record_and_the_selection(tmp_path):
    import hashlib
    import json

    run = tmp_path / "run"
    (run / "candidates").mkdir(parents=True)
    shutil.copy(MODELS / "hs-drl.onnx", run / "candidates" / "hs-drl-ppo1.onnx")
    cand = json.loads((MODELS / "hs-drl.card.json").read_text())
    cand["training"] = {"candidate": "ppo1"}
    (run / "candidates" / "hs-drl-ppo1.card.json").write_text(json.dumps(cand))
    rec = json.loads((MODELS / "hs-drl.card.json").read_text())
    # A dagger run's record (whatever the shipped model's own record is).
    rec["training"] = {"algorithm": "DAgger distillation of `plan`, then PPO", "dagger": {"rounds": []}, "selection": {"chosen": "ppo9"}}
    (run / "hs-drl.card.json").write_text(json.dumps(rec))
    to = tmp_path / "models"
    main(["--mode", "hs", "--validation", "random:2:3", str(run), "--ship", str(to)])
    card = json.loads((to / "hs-drl.card.json").read_text())
    assert card["sha256"] == hashlib.sha256((to / "hs-drl.onnx").read_bytes()).hexdigest()
    t = card["training"]
    assert t["candidate"] == "ppo1" and "dagger" in t, "the run's training record, and which of its candidates"
    a = t["selection"]["across_runs"]
    assert a["validation"] == "random:2:3" and a["chosen"].endswith("hs-drl-ppo1.onnx") and a["candidates"] == 1
    assert t["export_check"]["actions_equal"] and card["evaluation"] == {}
    assert t["selection"]["chosen"] == "ppo1" and t["selection"]["run_chosen"] == "ppo9"
