"""A v2 model's "keep or switch" period is part of the model (its card's
`observation.decision_period_s`): trained with (`corral.train dagger --decision-period`), kept by an
ensemble, changed with `corral.train retime`, and followed wherever the model plays."""

import hashlib
import json
import shutil

import numpy as np
import pytest
import torch

import corral
from corral._corral import DECISION_PERIOD_S, OnnxPolicy, check_decision_period, run_trials
from corral.export import card_path
from corral.train.dagger import main as train_main
from corral.train.ensemble import main as ensemble_main
from corral.train.retime import retime

from conftest import ROOT

FIXTURES = ROOT / "sim" / "tests" / "fixtures"


def copy_model(src, dst):
    shutil.copyfile(src, dst)
    shutil.copyfile(card_path(src), card_path(dst))
    return dst


def events(model, conditions="random:6:4242"):
    trials = run_trials([f"onnx:{model}", "sca"], conditions=conditions, time_limit_s=120.0)
    return sum(t["decision_events"][0] for t in trials)


def test_the_env_checks_at_its_period_and_refuses_an_unusable_one():
    assert DECISION_PERIOD_S == 2.0 and check_decision_period(1.0) == 1.0
    env = corral.EventVecEnv("hs", 4, ["C"], seed=3, decision_period_s=1.0)
    assert env.decision_period_s == 1.0
    gaps = []
    for _ in range(100):
        d = env.step(env.teacher_actions("sca"))
        gaps += d["dt_s"][d["deciding"]].tolist()
    # The periodic check ends most long gaps; a gap runs longer only when decisions
    # pause (after a release), rarely.
    gaps = np.array(gaps)
    assert abs(np.percentile(gaps, 90) - 1.0) < 0.02 and (gaps > 1.0 + 1e-3).mean() < 0.05, np.percentile(gaps, [50, 90, 99])
    env.reset(7)
    assert env.decision_period_s == 1.0, "a reset keeps the period"
    assert corral.EventVecEnv("hs", 1, ["C"]).decision_period_s == 2.0
    for bad in (0.1, 0.0, -1.0, 31.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="0.25 to 30 s"):
            corral.EventVecEnv("hs", 1, ["C"], decision_period_s=bad)
        with pytest.raises(ValueError, match="0.25 to 30 s"):
            check_decision_period(bad)


def test_the_gymnasium_env_passes_its_period_on():
    from corral.envs import EventHerdingEnv

    env = EventHerdingEnv(seed=2, decision_period_s=1.0)
    obs, info = env.reset(seed=2)
    gaps = []
    while len(gaps) < 120:
        obs, r, term, trunc, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
        gaps.append(info["dt_s"])
        if term or trunc:
            obs, info = env.reset()
    assert abs(np.percentile(gaps, 90) - 1.0) < 0.02, np.percentile(gaps, [50, 90, 99])
    with pytest.raises(ValueError, match="0.25 to 30 s"):
        EventHerdingEnv(decision_period_s=0.0)


def test_the_self_play_env_passes_its_period_on():
    from corral.envs import EventHerdingParallelEnv

    env = EventHerdingParallelEnv(seed=2, decision_period_s=1.0)
    obs, infos = env.reset(seed=2)
    gaps = []
    while len(gaps) < 200:
        acts = {a: int(np.flatnonzero(infos[a]["action_mask"])[0]) for a in env.agents}
        obs, rew, terms, truncs, infos = env.step(acts)
        gaps += [infos[a]["dt_s"] for a in env.agents if infos[a]["deciding"]]
        if not env.agents:
            obs, infos = env.reset()
    # Each herder's own gaps (from one of its decisions to its next): at most the period, mostly.
    assert abs(np.percentile(gaps, 90) - 1.0) < 0.02, np.percentile(gaps, [50, 90, 99])
    with pytest.raises(ValueError, match="0.25 to 30 s"):
        EventHerdingParallelEnv(decision_period_s=40.0)


def test_retime_changes_only_the_period_and_the_model_then_checks_that_often(tmp_path):
    src = copy_model(FIXTURES / "v2-policy.onnx", tmp_path / "v2.onnx")
    before = json.loads(card_path(src).read_text())
    out = tmp_path / "v2-1s.onnx"
    card = retime(src, 1.0, out)
    assert out.read_bytes() == src.read_bytes() and card["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    on_disk = json.loads(card_path(out).read_text())
    assert on_disk == card and on_disk["observation"]["decision_period_s"] == 1.0
    assert on_disk["training"]["retimed"][-1]["from_s"] == 2.0 and on_disk["training"]["retimed"][-1]["to_s"] == 1.0
    assert on_disk["evaluation"] == {}, "the old period's figures are not kept"
    assert OnnxPolicy(str(out)).decision_period_s == 1.0 and OnnxPolicy(str(src)).decision_period_s == 2.0
    assert OnnxPolicy(str(FIXTURES / "hs-drl-v1.onnx")).decision_period_s is None
    rest = {k: v for k, v in on_disk.items() if k not in ("observation", "training", "evaluation")}
    assert rest == {k: v for k, v in before.items() if k not in ("observation", "training", "evaluation")}
    assert json.loads(card_path(src).read_text()) == before, "the source is untouched"
    # Played with the card's period: more decision events than at 2 s (identical if ignored).
    e1, e2 = events(out), events(src)
    assert e1 > 1.15 * e2, (e1, e2)
    # In place, twice: the history keeps both steps.
    retime(out, 4.0)
    assert [r["to_s"] for r in json.loads(card_path(out).read_text())["training"]["retimed"]] == [1.0, 4.0]


def test_retime_refuses_what_it_cannot_do_and_writes_nothing(tmp_path):
    src = copy_model(FIXTURES / "v2-policy.onnx", tmp_path / "v2.onnx")
    out = tmp_path / "out.onnx"
    with pytest.raises(SystemExit, match="0.25 to 30 s"):
        retime(src, 0.1, out)
    v1 = copy_model(FIXTURES / "hs-drl-v1.onnx", tmp_path / "v1.onnx")
    with pytest.raises(SystemExit, match="only a corral-obs-v2 model"):
        retime(v1, 1.0, out)
    other = copy_model(src, tmp_path / "other.onnx")
    card = json.loads(card_path(other).read_text())
    card["sha256"] = "0" * 64
    card_path(other).write_text(json.dumps(card))
    with pytest.raises(SystemExit, match="describes another model"):
        retime(other, 1.0, out)
    card_path(other).unlink()
    with pytest.raises(SystemExit, match="its card"):
        retime(other, 1.0, out)
    assert not out.exists() and not card_path(out).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["v2.onnx", "v2.card.json", "v1.onnx", "v1.card.json", "other.onnx"])


@pytest.mark.slow
def test_a_run_trains_and_exports_with_its_period_and_keeps_it_on_resume(tmp_path):
    args = ["--mode", "hs", "--hidden", "16", "--out", str(tmp_path), "--envs", "3", "--dagger-rounds", "1", "--dagger-labels", "150",
            "--dagger-epochs", "1", "--critic-warmup", "0", "--ppo-steps", "150", "--rollout", "150", "--minibatch", "64",
            "--validate-every", "150", "--validation", "random:2:9"]
    with pytest.raises(SystemExit, match="0.25 to 30 s"):
        train_main([*args, "--decision-period", "0.1"])
    card = train_main([*args, "--decision-period", "1"])
    assert card["observation"]["decision_period_s"] == 1.0 and card["training"]["decision_period_s"] == 1.0
    assert "1 s check" in card["training"]["environment"]
    assert OnnxPolicy(str(tmp_path / "hs-drl.onnx")).decision_period_s == 1.0, "the simulator reads the period the card names"
    cands = json.loads(card_path(tmp_path / "hs-drl.onnx").read_text())["training"]["selection"]["candidates"]
    assert all(json.loads(card_path(tmp_path / "candidates" / f"hs-drl-{c['label']}.onnx").read_text())["observation"]["decision_period_s"] == 1.0
               for c in cands), "candidates are validated with the run's period"
    data = np.load(tmp_path / "dagger-data.npz")
    assert json.loads(str(data["meta"]))["decision_period_s"] == 1.0
    with pytest.raises(SystemExit, match="keeps it"):
        train_main([*args[:-6], "--ppo-steps", "300", "--rollout", "150", "--validate-every", "150", "--validation", "random:2:9",
                    "--resume", "--decision-period", "2"])
    assert torch.load(tmp_path / "state.pt", weights_only=False)["decision_period_s"] == 1.0
    again = train_main([*args[:-6], "--ppo-steps", "300", "--rollout", "150", "--validate-every", "150", "--validation", "random:2:9", "--resume"])
    assert again["observation"]["decision_period_s"] == 1.0
    # A fine-tune from a model keeps the model's period unless told otherwise.
    tuned = train_main(["--mode", "hs", "--out", str(tmp_path / "ft"), "--envs", "3", "--init", str(tmp_path / "hs-drl.onnx"), "--critic-warmup", "0",
                        "--ppo-steps", "150", "--rollout", "150", "--minibatch", "64", "--validate-every", "150", "--validation", "random:2:9"])
    assert tuned["observation"]["decision_period_s"] == 1.0
    # So does one from a run's state.pt.
    from_state = train_main(["--mode", "hs", "--out", str(tmp_path / "fs"), "--envs", "3", "--init", str(tmp_path / "state.pt"), "--critic-warmup", "0",
                             "--ppo-steps", "150", "--rollout", "150", "--minibatch", "64", "--validate-every", "150", "--validation", "random:2:9"])
    assert from_state["observation"]["decision_period_s"] == 1.0 and from_state["training"]["init"]["state"] == str(tmp_path / "state.pt")


def test_an_ensemble_keeps_its_members_period_and_refuses_a_mixed_one_unless_told(tmp_path):
    a = copy_model(FIXTURES / "v2-policy.onnx", tmp_path / "a.onnx")
    b, c = tmp_path / "b.onnx", tmp_path / "c.onnx"
    retime(a, 1.0, b)
    retime(a, 1.0, c)
    # A retimed copy is the same network: it is not a second member.
    with pytest.raises(SystemExit, match="named twice"):
        ensemble_main(["--mode", "hs", "--out", str(tmp_path / "e0.onnx"), str(b), str(c)])
    other = tmp_path / "d.onnx"
    torch.manual_seed(0)
    from corral.train.nets import Net, export
    net = Net(hidden=16, layers=1)
    export(net, other, "hs-drl", "hs", {"candidate": "x"}, decision_period_s=1.0)
    card = ensemble_main(["--mode", "hs", "--out", str(tmp_path / "e1.onnx"), str(b), str(other)])
    assert card["observation"]["decision_period_s"] == 1.0
    with pytest.raises(SystemExit, match="different keep-or-switch periods"):
        ensemble_main(["--mode", "hs", "--out", str(tmp_path / "e2.onnx"), str(a), str(other)])
    assert not (tmp_path / "e2.onnx").exists()
    card = ensemble_main(["--mode", "hs", "--out", str(tmp_path / "e3.onnx"), str(a), str(other), "--decision-period", "1.5"])
    assert card["observation"]["decision_period_s"] == 1.5
    assert json.loads(card_path(tmp_path / "e3.onnx").read_text())["observation"]["decision_period_s"] == 1.5
    with pytest.raises(SystemExit, match="0.25 to 30 s"):
        ensemble_main(["--mode", "hs", "--out", str(tmp_path / "e4.onnx"), str(a), "--decision-period", "40"])
