"""`corral.train ensemble`: several dagger candidates as one model (the mean of their logits),
exported and checked torch = onnxruntime = tract, played by the simulator like any model."""

import hashlib
import json

import numpy as np
import pytest
import torch

from corral._corral import N_ACTIONS, OBS_DIM_V2, OnnxPolicy
from corral.train.ensemble import main
from corral.train.nets import Net, ensemble_from_onnx, export


def fake_run(root, seed: int, labels=("ppo1", "ppo2"), hidden: int = 16, layers: int = 1):
    """A dagger run directory with `state.pt` holding candidates and their ONNX files."""
    root.mkdir(parents=True)
    torch.manual_seed(seed)
    cands = []
    for label in labels:
        net = Net(hidden=hidden, layers=layers)
        with torch.no_grad():  # logits that matter (Net starts its last layer near zero)
            net.actor[-1].weight.normal_(0, 1.0)
        export(net, root / "candidates" / f"hs-drl-{label}.onnx", "hs-drl", "hs", {"candidate": label})
        cands.append({"label": label, "ppo_steps": 1, "state": net.state_dict(), "mean_completion_s": 60.0})
    torch.save({"hidden": hidden, "layers": layers, "candidates": cands}, root / "state.pt")
    return [root / "candidates" / f"hs-drl-{label}.onnx" for label in labels]


def test_the_ensemble_is_the_mean_of_its_members_logits_in_tract(tmp_path):
    members = fake_run(tmp_path / "a", 1) + fake_run(tmp_path / "b", 2, labels=("ppo7",), hidden=8, layers=2)
    out = tmp_path / "ens" / "hs-drl.onnx"
    card = main(["--mode", "hs", "--out", str(out), *map(str, members)])
    obs = np.random.default_rng(3).normal(0, 0.7, size=(200, OBS_DIM_V2)).astype(np.float32)
    mean = np.mean([OnnxPolicy(str(m)).logits(obs) for m in members], axis=0)
    ens = OnnxPolicy(str(out))
    np.testing.assert_allclose(ens.logits(obs), mean, atol=1e-4)
    masks = np.random.default_rng(4).random((200, N_ACTIONS)) < 0.6
    masks[:, 1] = True
    assert np.array_equal(ens.act(obs, masks), np.where(masks, mean, -np.inf).argmax(1))
    # The card: every member with the hash of its own file, and the export check.
    t = card["training"]
    assert [m["label"] for m in t["members"]] == ["ppo1", "ppo2", "ppo7"]
    assert all(m["sha256"] == hashlib.sha256(open(m["file"], "rb").read()).hexdigest() for m in t["members"])
    assert t["members"][2]["hidden"] == 8 and t["members"][2]["layers"] == 2
    assert t["export_check"]["actions_equal"]
    assert 0 < t["decision_time"]["p50_us"] <= t["decision_time"]["p99_us"] and t["decision_time"]["server_limit_p99_us"] == 2000.0
    assert t["mode"] == "beside the SCA heuristic AA" and t["policy"].startswith("3 MLPs (1x16, 2x8 tanh)")
    on_disk = json.loads(out.with_name("hs-drl.card.json").read_text())
    assert on_disk["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest() and on_disk["observation"]["version"] == card["observation"]["version"]


def test_one_member_acts_as_that_member(tmp_path):
    (m,) = fake_run(tmp_path / "a", 5, labels=("ppo3",))
    out = tmp_path / "one.onnx"
    main(["--mode", "hs", "--out", str(out), str(m)])
    obs = np.random.default_rng(0).normal(0, 0.5, size=(100, OBS_DIM_V2)).astype(np.float32)
    masks = np.ones((100, N_ACTIONS), dtype=bool)
    assert np.array_equal(OnnxPolicy(str(out)).act(obs, masks), OnnxPolicy(str(m)).act(obs, masks))


def test_validation_plays_the_ensemble_its_members_and_sca_on_one_set(tmp_path):
    members = fake_run(tmp_path / "a", 6)
    out = tmp_path / "ens.onnx"
    card = main(["--mode", "hs", "--out", str(out), "--validation", "random:2:11", "--time-limit", "30", *map(str, members)])
    v = card["training"]["validation"]
    assert v["set"] == "random:2:11"
    assert set(v["results"]) == {"sca+sca", "ensemble", *map(str, members)}
    assert all(r["trials"] == 4 for r in v["results"].values()), "hs: each start with the model in either slot"
    assert json.loads(out.with_name("ens.card.json").read_text())["training"]["validation"] == v


def test_bad_members_and_sets_are_refused(tmp_path):
    members = fake_run(tmp_path / "a", 7)
    out = str(tmp_path / "e.onnx")
    with pytest.raises(SystemExit, match="not a dagger candidate"):
        main(["--mode", "hs", "--out", out, str(tmp_path / "a" / "state.pt")])
    with pytest.raises(SystemExit, match="no candidate `ppo9`"):
        p = members[0].with_name("hs-drl-ppo9.onnx")
        p.write_bytes(members[0].read_bytes())
        main(["--mode", "hs", "--out", out, str(p)])
    with pytest.raises(SystemExit, match="named twice"):
        main(["--mode", "hs", "--out", out, str(members[0]), str(members[0])])
    copy = tmp_path / "copy" / "candidates" / "hs-drl-ppo1.onnx"
    copy.parent.mkdir(parents=True)
    copy.write_bytes(members[0].read_bytes())
    with pytest.raises(SystemExit, match="or a copy of it"):
        main(["--mode", "hs", "--out", out, str(members[0]), str(copy)])
    with pytest.raises(SystemExit, match="no such model file"):
        main(["--mode", "hs", "--out", out, str(tmp_path / "a" / "candidates" / "hs-drl-ppo5.onnx")])
    with pytest.raises(SystemExit, match="random:N:SEED"):
        main(["--mode", "hs", "--out", out, "--validation", "C", str(members[0])])
    (tmp_path / "a" / "state.pt").unlink()
    with pytest.raises(SystemExit, match="no state.pt"):
        main(["--mode", "hs", "--out", out, str(members[0])])
    assert not (tmp_path / "e.onnx").exists(), "nothing written for a refused ensemble"


def test_the_leading_candidates_of_a_selection_csv(tmp_path):
    members = fake_run(tmp_path / "a", 8, labels=("ppo1", "ppo2", "ppo3"))
    sel = tmp_path / "sel.csv"
    # select_runs' CSV, best first: ppo3, a copy of ppo3 (a run's --init start), ppo1, ppo2
    copy = tmp_path / "b" / "candidates" / "hs-drl-init.onnx"
    copy.parent.mkdir(parents=True)
    copy.write_bytes(members[2].read_bytes())
    rows = [(members[2], 60.0), (copy, 60.0), (members[0], 61.0), (members[1], 62.0)]
    sel.write_text("model,trials,success_rate,median_completion_s,mean_completion_s\n" + "".join(f"{m},4,1.0,{v},{v}\n" for m, v in rows))
    card = main(["--mode", "hs", "--out", str(tmp_path / "e.onnx"), "--selection", str(sel), "--top", "2"])
    assert [m["label"] for m in card["training"]["members"]] == ["ppo3", "ppo1"]
    assert card["training"]["from_selection"] == {"csv": str(sel), "top": 2}
    with pytest.raises(SystemExit, match="3 distinct candidates, fewer than --top 4"):
        main(["--mode", "hs", "--out", str(tmp_path / "f.onnx"), "--selection", str(sel), "--top", "4"])
    with pytest.raises(SystemExit, match="go together"):
        main(["--mode", "hs", "--out", str(tmp_path / "f.onnx"), "--top", "2", str(members[0])])
    with pytest.raises(SystemExit, match="no members"):
        main(["--mode", "hs", "--out", str(tmp_path / "f.onnx")])


def test_the_decision_budget_is_the_servers():
    import re
    from pathlib import Path

    from corral.train.ensemble import MAX_DECISION_US

    rust = (Path(__file__).resolve().parents[2] / "server" / "src" / "core" / "policies.rs").read_text()
    (value,) = re.findall(r"pub const MAX_DECISION_US: f64 = ([\d_.]+);", rust)
    assert float(value.replace("_", "")) == MAX_DECISION_US


def test_a_model_outside_a_run_joins_from_its_own_weights(tmp_path):
    """A shipped or distilled MLP (its card beside it, no state.pt) is rebuilt from the
    file: the ensemble with it is still the mean of the members' logits in tract."""
    (cand,) = fake_run(tmp_path / "a", 9, labels=("ppo4",))
    torch.manual_seed(10)
    net = Net(hidden=12, layers=2)
    with torch.no_grad():
        net.actor[-1].weight.normal_(0, 1.0)
    shipped = tmp_path / "models" / "hs-drl.onnx"
    export(net, shipped, "hs-drl", "hs", {"algorithm": "distilled"})
    out = tmp_path / "ens.onnx"
    card = main(["--mode", "hs", "--out", str(out), str(shipped), str(cand)])
    obs = np.random.default_rng(5).normal(0, 0.7, size=(150, OBS_DIM_V2)).astype(np.float32)
    mean = np.mean([OnnxPolicy(str(m)).logits(obs) for m in (shipped, cand)], axis=0)
    np.testing.assert_allclose(OnnxPolicy(str(out)).logits(obs), mean, atol=1e-4)
    first = card["training"]["members"][0]
    assert first["run"] is None and first["hidden"] == 12 and first["layers"] == 2 and first["algorithm"] == "distilled"
    assert first["sha256"] == hashlib.sha256(shipped.read_bytes()).hexdigest()
    # An ensemble model named as a member joins with each of its own members: here the mean
    # of three MLPs (the two in `out` and `cand` again), rebuilt from `out`'s file.
    card = main(["--mode", "hs", "--out", str(tmp_path / "e2.onnx"), str(out), str(cand)])
    three = np.mean([OnnxPolicy(str(m)).logits(obs) for m in (shipped, cand, cand)], axis=0)
    np.testing.assert_allclose(OnnxPolicy(str(tmp_path / "e2.onnx")).logits(obs), three, atol=1e-4)
    assert card["training"]["policy"].startswith("3 MLPs (1x16, 2x12 tanh)")
    assert card["training"]["members"][0]["members"] == 2
    rebuilt = ensemble_from_onnx(out)
    assert rebuilt.member_shapes() == [(12, 2), (16, 1)]
    with torch.no_grad():
        np.testing.assert_allclose(rebuilt(torch.from_numpy(obs)).numpy(), mean, atol=1e-4)
    with pytest.raises(SystemExit, match="not a corral.train.ensemble model"):
        ensemble_from_onnx(shipped)
    bare = tmp_path / "bare" / "hs-drl.onnx"
    bare.parent.mkdir()
    bare.write_bytes(shipped.read_bytes())
    with pytest.raises(SystemExit, match="nor a model with its card"):
        main(["--mode", "hs", "--out", str(tmp_path / "e3.onnx"), str(bare)])
