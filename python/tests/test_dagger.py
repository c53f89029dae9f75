"""The v2 problem (issue 16): the event-driven environment, the teacher labels, and a
short DAgger + PPO run that exports a v2 model (checked torch = onnxruntime = tract)
and resumes from its state."""

import json

import numpy as np
import pytest
import torch

import corral
from corral.train.dagger import REGRET_CAP_S, fit_actor, main, regret_table, soft_targets
from corral.train.nets import Net, export

# Training smoke runs: left out by `scripts/test --quick`.
pytestmark = pytest.mark.slow


def test_event_env_decides_at_events_and_reports_time():
    env = corral.EventVecEnv("sp", 4, ["C"], seed=5)
    d = env.observe()
    assert d["obs"].shape == (8, corral.OBS_DIM_V2)
    assert d["deciding"].tolist() == [True, False] * 4, "slot 0 of each world first"
    total_dt, steps, episodes = 0.0, 0, []
    while len(episodes) < 4:
        a = env.teacher_actions("plan")
        dec = d["deciding"]
        assert (a[~dec] == 0).all()
        assert d["masks"][np.flatnonzero(dec), a[dec]].all(), "plan's labels are allowed actions"
        d = env.step(a)
        assert (d["dt_s"] >= 0).all() and (d["dt_s"] <= 2.0 + 1e-3).all()
        # Reward in time: -dt/60 plus shaping.
        shaping = d["rewards"] + d["dt_s"] / 60.0
        assert np.all(np.isclose(shaping, 0, atol=1e-5) | (np.abs(shaping) > 1e-3))
        total_dt += float(d["dt_s"][0])
        steps += 1
        episodes += d["episodes"]
    assert all(e["contained"] for e in episodes)
    # Far fewer decisions than one per 0.25 s.
    assert all(e["steps"] < e["duration_s"] / 0.25 / 2 for e in episodes), episodes


def test_plan_labels_carry_costs_and_soft_targets_follow_them():
    env = corral.EventVecEnv("hs", 3, ["C"], seed=2)
    seen = 0
    for _ in range(10):
        d = env.observe()
        a, c = env.teacher_labels("plan")
        assert c.shape == (3, corral.N_ACTIONS) and c.dtype == np.float32
        assert (a == env.teacher_actions("plan")).all()
        dec = d["deciding"]
        assert np.isinf(c[~dec]).all()
        assert (np.isfinite(c[dec]) == d["masks"][dec]).all(), "a cost exactly where the mask allows"
        q = soft_targets(c[dec], 1.0)
        assert np.allclose(q.sum(1), 1.0) and (q[~d["masks"][dec]] == 0).all()
        rows = np.flatnonzero(dec)
        # The teacher's pick is (up to ties) the cheapest, so the most likely soft target.
        assert (c[rows, a[rows]] <= c[rows].min(1) + 1e-3).all()
        assert (q[np.arange(len(rows)), a[rows]] >= q.max(1) - 1e-6).all()
        # A near-zero temperature is the teacher's choice alone.
        assert (soft_targets(c[dec], 1e-4).argmax(1) == np.where(np.isclose(c[dec], c[dec].min(1, keepdims=True)), 1, 0).argmax(1)).all()
        seen += int(dec.sum())
        env.step(a)
    assert seen >= 6
    try:
        env.teacher_labels("nobody")
    except ValueError as e:
        assert "expected plan or sca" in str(e)
    else:
        raise AssertionError("an unknown teacher was accepted")


def test_a_short_v2_run_exports_a_checked_model_and_resumes(tmp_path):
    args = ["--mode", "hs", "--hidden", "32", "--dagger-loss", "soft", "--out", str(tmp_path), "--envs", "4", "--dagger-rounds", "1", "--dagger-labels", "300",
            "--dagger-epochs", "2", "--critic-warmup", "300", "--ppo-steps", "600", "--rollout", "300", "--minibatch", "128",
            "--validate-every", "600", "--validation", "random:4:9"]
    card = main(args)
    assert card["observation"]["version"] == corral.LAYOUT_VERSION_V2 and card["observation"]["dim"] == corral.OBS_DIM_V2
    on_disk = json.loads((tmp_path / "hs-drl.card.json").read_text())
    assert on_disk["sha256"] == card["sha256"]
    assert on_disk["training"]["export_check"]["actions_equal"]
    assert on_disk["training"]["dagger"]["rounds"][0]["labels"] >= 300
    labels = [c["label"] for c in on_disk["training"]["selection"]["candidates"]]
    assert labels[0] == "dagger" and on_disk["training"]["selection"]["chosen"] in labels
    assert on_disk["training"]["selection"]["validation"] == "random:4:9"
    assert on_disk["training"]["policy"].startswith("MLP 2x32 ")
    assert on_disk["training"]["dagger"]["loss"] == "soft" and on_disk["training"]["dagger"]["temperature_s"] == 1.0
    trials = corral.run_trials([f"onnx:{tmp_path / 'hs-drl.onnx'}", "sca"], conditions="C", time_limit_s=60.0)
    assert len(trials) == 24 and all(len(t["sca_agreement_events"]) == 2 for t in trials)
    first = on_disk["training"]["ppo_decisions"]
    # Resume: the state is picked up (no DAgger again), PPO goes on to the new total.
    # The network keeps its size whatever --hidden says now.
    again = main([*args[:-6], "--ppo-steps", "1200", "--validate-every", "600", "--validation", "random:4:9", "--resume", "--hidden", "64"])
    assert again["training"]["ppo_decisions"] >= 1200 > first
    assert again["training"]["policy"].startswith("MLP 2x32 ")
    assert len(again["training"]["dagger"]["rounds"]) == 1


def test_init_starts_from_another_runs_chosen_candidate(tmp_path):
    src = tmp_path / "sp"
    main(["--mode", "sp", "--hidden", "32", "--out", str(src), "--envs", "4", "--dagger-rounds", "1", "--dagger-labels", "200",
          "--dagger-epochs", "1", "--critic-warmup", "0", "--ppo-steps", "300", "--rollout", "300", "--minibatch", "128",
          "--validate-every", "300", "--validation", "random:2:9"])
    state = torch.load(src / "state.pt", weights_only=False)
    chosen = min(state["candidates"], key=lambda c: (c["mean_completion_s"], -c["ppo_steps"]))
    out = tmp_path / "hs"
    card = main(["--mode", "hs", "--out", str(out), "--envs", "4", "--init", str(src / "state.pt"), "--critic-warmup", "0",
                 "--ppo-steps", "300", "--rollout", "300", "--minibatch", "128", "--validate-every", "300", "--validation", "random:2:9"])
    t = card["training"]
    # No distillation; the network is the source's (its size too), from the candidate its selection chose.
    assert t["dagger"]["rounds"] == [] and t["init"] == {"state": str(src / "state.pt"), "candidate": chosen["label"]}
    assert t["policy"].startswith("MLP 2x32 ") and t["algorithm"].startswith("PPO") and "another run" in t["algorithm"]
    first = json.loads((out / "hs-drl.card.json").read_text())["training"]["selection"]["candidates"][0]
    assert first["label"] == "init"
    cand = torch.load(out / "state.pt", weights_only=False)["candidates"][0]["state"]
    assert all(torch.equal(cand[k], chosen["state"][k]) for k in chosen["state"])


def test_a_runs_dagger_labels_are_written_and_a_later_run_aggregates_them(tmp_path):
    """DAgger aggregates: a run writes its own labels (DIR/dagger-data.npz) and a later run
    of the same problem starts its aggregate with them; labels of another problem, a
    broken file or the same file twice are refused before anything is trained."""
    base = ["--mode", "hs", "--hidden", "16", "--envs", "3", "--dagger-rounds", "1", "--dagger-labels", "150", "--dagger-epochs", "1",
            "--critic-warmup", "0", "--ppo-steps", "0", "--validation", "random:2:9"]
    first = main([*base, "--out", str(tmp_path / "a"), "--seed", "1"])
    with np.load(tmp_path / "a" / "dagger-data.npz") as z:
        n_a = len(z["obs"])
        meta = json.loads(str(z["meta"]))
        assert z["obs"].shape == (n_a, corral.OBS_DIM_V2) and z["costs"].shape == (n_a, corral.N_ACTIONS)
        assert z["masks"][np.arange(n_a), z["labels"]].all(), "the teacher's choices are allowed actions"
    assert n_a == first["training"]["dagger"]["rounds"][0]["labels"] >= 150
    assert meta["mode"] == "hs" and meta["teacher"] == "plan" and meta["layout"] == corral.LAYOUT_VERSION_V2 and meta["labels"] == n_a

    card = main([*base, "--out", str(tmp_path / "b"), "--seed", "2", "--dagger-data", str(tmp_path / "a")])
    d = card["training"]["dagger"]
    assert d["data_from"] == [{"file": str(tmp_path / "a" / "dagger-data.npz"), "sha256": d["data_from"][0]["sha256"], "labels": n_a, "run": str(tmp_path / "a")}]
    own = d["rounds"][0]["labels"] - n_a
    assert own >= 150, "the round fitted the loaded labels and its own"
    with np.load(tmp_path / "b" / "dagger-data.npz") as z:
        assert len(z["obs"]) == own, "a run writes only its own labels (a third run names both files)"
    third = main([*base, "--out", str(tmp_path / "c"), "--seed", "3", "--dagger-data", str(tmp_path / "a"), str(tmp_path / "b" / "dagger-data.npz")])
    assert [x["labels"] for x in third["training"]["dagger"]["data_from"]] == [n_a, own]

    def refused(extra, match):
        with pytest.raises(SystemExit, match=match):
            main([*base, "--out", str(tmp_path / "refused"), *extra])
        assert not (tmp_path / "refused" / "state.pt").exists(), "nothing was trained"

    refused(["--mode", "sp", "--dagger-data", str(tmp_path / "a")], "labels of another problem")
    refused(["--teacher", "sca", "--dagger-data", str(tmp_path / "a")], "labels of another problem")
    refused(["--teacher-plan", '{"samples": 2, "rollout_noise": 0.02}', "--dagger-data", str(tmp_path / "a")], "labels of another problem")
    refused(["--dagger-data", str(tmp_path / "a"), str(tmp_path / "a" / "dagger-data.npz")], "named twice")
    refused(["--dagger-data", str(tmp_path / "nowhere")], "no such file")
    refused(["--dagger-rounds", "0", "--dagger-data", str(tmp_path / "a")], "needs --dagger-rounds 1 or more")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    refused(["--dagger-data", str(tmp_path / "junk.npz")], "not a dagger run's dagger-data.npz")
    with np.load(tmp_path / "a" / "dagger-data.npz") as z:
        good = {k: z[k] for k in z.files}
    np.savez(tmp_path / "narrow.npz", **{**good, "obs": good["obs"][:, :10]})
    refused(["--dagger-data", str(tmp_path / "narrow.npz")], "malformed arrays")
    wrong = good["labels"].copy()
    wrong[0] = int(np.flatnonzero(~good["masks"][0])[0])
    np.savez(tmp_path / "forbidden.npz", **{**good, "labels": wrong})
    refused(["--dagger-data", str(tmp_path / "forbidden.npz")], "a label the mask forbids")


def test_init_from_a_model_file_starts_from_its_actor_and_its_dagger_rounds_are_on_policy(tmp_path):
    import onnxruntime as ort

    from corral.export import card_path

    # A plain-MLP model with its card, as a distilled network or a run's export is.
    torch.manual_seed(3)
    net = Net(256, 2)
    with torch.no_grad():
        net.actor[-1].weight.normal_(0, 1.0)
    model = tmp_path / "models" / "hs-drl.onnx"
    export(net, model, "hs-drl", "hs", {"algorithm": "distilled", "seed": 3})
    base = ["--mode", "hs", "--envs", "4", "--init", str(model), "--critic-warmup", "0", "--ppo-steps", "0", "--validation", "random:2:9"]
    # No rounds: the exported start is the model itself (same logits, any observation).
    card = main([*base, "--out", str(tmp_path / "same")])
    t = card["training"]
    assert t["init"]["model"] == str(model) and len(t["init"]["sha256"]) == 64 and t["dagger"]["rounds"] == []
    assert t["init"]["training"] == json.loads(card_path(model).read_text())["training"], "the start's lineage"
    assert t["policy"].startswith("MLP 2x256 ") and "model's weights" in t["algorithm"]
    obs = np.random.default_rng(1).normal(0, 0.5, size=(64, corral.OBS_DIM_V2)).astype(np.float32)
    logits = [ort.InferenceSession(str(p)).run(None, {"obs": obs})[0] for p in (model, tmp_path / "same" / "hs-drl.onnx")]
    np.testing.assert_allclose(logits[0], logits[1], atol=1e-5)
    # With rounds: every one rolls in with the learner (beta 0), at the given learning rate.
    card = main([*base, "--out", str(tmp_path / "tuned"), "--dagger-rounds", "1", "--dagger-labels", "60", "--dagger-epochs", "1",
                 "--dagger-lr", "3e-4", "--dagger-loss", "regret"])
    t = card["training"]
    assert [r["beta"] for r in t["dagger"]["rounds"]] == [0.0] and t["dagger"]["lr"] == 3e-4
    assert t["algorithm"].startswith("DAgger of `plan` from another model's weights")
    # A file that is not a model with its card is refused with a message.
    (tmp_path / "bare.onnx").write_bytes(model.read_bytes())
    with pytest.raises(SystemExit, match="needs its card"):
        main([*base[:5], str(tmp_path / "bare.onnx"), "--out", str(tmp_path / "bare")])


def test_init_from_an_ensemble_fine_tunes_its_members_together_and_resumes(tmp_path):
    """The shipped HS-DRL is an ensemble (corral.train ensemble): `--init` it and DAgger rolls in
    with the ensemble and fits the mean of its members' logits; the run exports an ensemble
    of the same members, which resumes, and which nets.ensemble_from_onnx rebuilds from its file."""
    import onnxruntime as ort

    from corral.train.ensemble import main as ensemble_main
    from corral.train.nets import ensemble_from_onnx
    from corral.export import card_path

    members = []
    for seed, (hidden, layers) in enumerate([(16, 2), (16, 2), (8, 1)]):
        torch.manual_seed(seed)
        net = Net(hidden, layers)
        with torch.no_grad():
            net.actor[-1].weight.normal_(0, 1.0)
        members.append(tmp_path / "m" / f"{seed}" / "hs-drl.onnx")
        export(net, members[-1], "hs-drl", "hs", {"algorithm": "distilled", "seed": seed})
    start = tmp_path / "ens" / "hs-drl.onnx"
    ensemble_main(["--mode", "hs", "--out", str(start), *map(str, members)])
    base = ["--mode", "hs", "--envs", "4", "--init", str(start), "--critic-warmup", "0", "--ppo-steps", "0", "--validation", "random:2:9",
            "--dagger-labels", "60", "--dagger-epochs", "2", "--dagger-lr", "1e-2", "--dagger-loss", "regret"]
    card = main([*base, "--out", str(tmp_path / "tuned"), "--dagger-rounds", "1"])
    t = card["training"]
    assert t["policy"].startswith("ensemble of 3 MLPs (1x8, 2x16 tanh), logits averaged, fitted as one")
    assert t["init"]["model"] == str(start) and t["init"]["training"] == json.loads(card_path(start).read_text())["training"]
    assert [r["beta"] for r in t["dagger"]["rounds"]] == [0.0], "on-policy: the ensemble rolls in"
    out = tmp_path / "tuned" / "hs-drl.onnx"
    obs = np.random.default_rng(2).normal(0, 0.7, size=(128, corral.OBS_DIM_V2)).astype(np.float32)
    before, after = (ort.InferenceSession(str(p)).run(None, {"obs": obs})[0] for p in (start, out))
    assert np.abs(after - before).max() > 1e-3, "the members moved"
    rebuilt = ensemble_from_onnx(out)
    assert rebuilt.member_shapes() == [(16, 2), (16, 2), (8, 1)]
    with torch.no_grad():
        np.testing.assert_allclose(rebuilt(torch.from_numpy(obs)).numpy(), after, atol=1e-4)
    # Resumed (without --init: the state knows its members) for PPO on the ensemble actor.
    card = main(["--mode", "hs", "--envs", "4", "--validation", "random:2:9", "--out", str(tmp_path / "tuned"), "--resume",
                 "--critic-warmup", "0", "--ppo-steps", "300", "--rollout", "300", "--minibatch", "128", "--validate-every", "300"])
    t = card["training"]
    assert t["ppo_decisions"] >= 300 and len(t["dagger"]["rounds"]) == 1 and t["policy"].startswith("ensemble of 3 MLPs")
    assert ensemble_from_onnx(tmp_path / "tuned" / "hs-drl.onnx").member_shapes() == [(16, 2), (16, 2), (8, 1)]
    # A fine-tuned ensemble is an ensemble again: a further run starts from its file.
    card = main([*base[:5], str(tmp_path / "tuned" / "hs-drl.onnx"), *base[6:], "--out", str(tmp_path / "again"), "--dagger-rounds", "1"])
    assert card["training"]["policy"].startswith("ensemble of 3 MLPs") and card["training"]["init"]["model"] == str(tmp_path / "tuned" / "hs-drl.onnx")
    # Its candidate joins another ensemble as its three members (the run's state.pt has them).
    cand = tmp_path / "tuned" / "candidates" / "hs-drl-dagger.onnx"
    both = ensemble_main(["--mode", "hs", "--out", str(tmp_path / "both.onnx"), str(cand), str(members[0])])
    assert both["training"]["policy"].startswith("4 MLPs")


def test_an_ensembles_members_are_fitted_each_on_its_own_or_jointly():
    """Per member (--ensemble-fit members): every member alone learns the labels; jointly
    (the default) only their mean is fitted (a member may stay wrong where the others carry it)."""
    from corral.train.nets import build_net

    rng = np.random.default_rng(0)
    n = 1500
    x = rng.normal(size=(n, corral.OBS_DIM_V2)).astype(np.float32)
    m = np.ones((n, corral.N_ACTIONS), dtype=bool)
    y = np.where(x[:, 0] > 0, 1, 2)
    accs = {}
    for per_member in (True, False):
        torch.manual_seed(1)
        net = build_net(16, 1, [(16, 1), (16, 1), (8, 2)])
        with torch.no_grad():  # the third member starts wrong: it prefers action 3 everywhere
            net.actor.biases[-1][0, 0, 3] = 2.0
        acc = fit_actor(net, x, m, y, epochs=40, lr=1e-2, seed=0, per_member=per_member)
        with torch.no_grad():
            z = net.actor.member_logits(torch.as_tensor(x)).numpy()
        accs[per_member] = (acc, [(zk.argmax(1) == y).mean() for zk in z])
    acc, members = accs[True]
    assert acc > 0.95 and min(members) > 0.9, accs
    assert accs[False][0] > 0.9, "jointly the mean learns the labels too"
    assert min(accs[False][1]) < min(members), "but a member is left further from them"


def test_expected_regret_loss_weighs_decisions_by_what_they_cost():
    costs = np.array([[np.inf, 50.0, 50.5, 400.0], [np.inf, 20.0, 20.0, 20.0]], dtype=np.float32)
    r = regret_table(costs)
    assert r.tolist()[0] == [0.0, 0.0, 0.5, REGRET_CAP_S] and r[1].tolist() == [0.0, 0.0, 0.0, 0.0]
    # Two kinds of state: one where slot 1 is right by 10 s, one where every TA ties (the
    # teacher's label there is arbitrary). With the regret term the costly one is learned
    # at least as well and the policy's expected regret is lower than with soft targets alone.
    rng = np.random.default_rng(0)
    n = 2000
    x = rng.normal(size=(n, corral.OBS_DIM_V2)).astype(np.float32)
    m = np.zeros((n, corral.N_ACTIONS), dtype=bool)
    m[:, 1:3] = True
    stake = x[:, 0] > 0
    c = np.full((n, corral.N_ACTIONS), np.inf, dtype=np.float32)
    c[:, 1] = 30.0
    c[:, 2] = np.where(stake, 40.0, 30.0)
    # Where the stake is low, the teacher's pick follows an unrelated feature.
    flip = ~stake & (x[:, 1] > 0)
    c[flip, 1] = 30.01
    y = c.argmin(1)
    out = {}
    for er in (False, True):
        torch.manual_seed(0)
        net = Net(16, 1)
        fit_actor(net, x, m, y, epochs=3, lr=1e-3, seed=0, costs=c, temperature_s=1.0, expected_regret=er)
        with torch.no_grad():
            p = torch.softmax(Net.masked(net.actor(torch.as_tensor(x)), torch.as_tensor(m)), 1).numpy()
        out[er] = float((p * regret_table(c)).sum(1).mean())
    assert out[True] < out[False], out


def test_a_deeper_net_with_the_regret_loss_trains_exports_and_resumes(tmp_path):
    args = ["--mode", "hs", "--hidden", "16", "--layers", "3", "--dagger-loss", "regret", "--out", str(tmp_path), "--envs", "4",
            "--dagger-rounds", "1", "--dagger-labels", "200", "--dagger-epochs", "1", "--critic-warmup", "0", "--ppo-steps", "300",
            "--rollout", "300", "--minibatch", "128", "--validate-every", "300", "--validation", "random:2:9"]
    card = main(args)
    t = card["training"]
    assert t["policy"].startswith("MLP 3x16 ") and t["dagger"]["loss"] == "regret" and t["dagger"]["regret_cap_s"] == REGRET_CAP_S
    assert t["export_check"]["actions_equal"]
    again = main([*args[:-8], "--ppo-steps", "600", "--rollout", "300", "--minibatch", "128", "--validate-every", "300",
                  "--validation", "random:2:9", "--resume", "--layers", "2"])
    assert again["training"]["policy"].startswith("MLP 3x16 "), "a resumed run keeps its depth"


def test_the_teacher_plan_settings_are_set_checked_and_kept_across_reset():
    exact = corral.EventVecEnv("hs", 3, ["C"], seed=4)
    noisy = corral.EventVecEnv("hs", 3, ["C"], seed=4)
    assert json.loads(exact.teacher_plan)["samples"] == 1
    noisy.teacher_plan = json.dumps({"samples": 3, "rollout_noise": 0.05})
    twin = corral.EventVecEnv("hs", 3, ["C"], seed=4)
    twin.teacher_plan = noisy.teacher_plan
    p = json.loads(noisy.teacher_plan)
    assert p["samples"] == 3 and p["rollout_noise"] == 0.05 and p["others_yield"] is True, "others_yield stays the mode's"
    differ = 0
    for _ in range(6):
        (_, ce), (_, cn), (_, ct) = exact.teacher_labels("plan"), noisy.teacher_labels("plan"), twin.teacher_labels("plan")
        assert np.array_equal(cn, ct), "noisy rollouts are deterministic"
        differ += int(not np.array_equal(ce, cn))
        a = exact.teacher_actions("sca")
        for e in (exact, noisy, twin):
            e.step(a)
    assert differ > 0, "the noise changed no cost"
    for bad, msg in (('{"sample": 3}', "unknown field"), ('{"samples": 0}', "samples must be"), ('{"rollout_noise": 99}', "rollout_noise"), ("[", "teacher_plan")):
        try:
            noisy.teacher_plan = bad
        except ValueError as e:
            assert msg in str(e), str(e)
        else:
            raise AssertionError(f"{bad} was accepted")
    assert json.loads(noisy.teacher_plan)["samples"] == 3, "a refused setting changes nothing"
    noisy.reset(1)
    assert json.loads(noisy.teacher_plan)["samples"] == 3, "reset keeps the teacher"


def test_teacher_noise_compares_noisy_plans_with_the_exact_one():
    from corral.train.teacher_noise import measure

    same, noisy = measure([{"rollout_noise": 0.0}, {"rollout_noise": 0.1}], decisions=60, worlds=2, conditions="C", seed=3)
    assert same["decisions"] >= 60 and same["agreement"] == 1.0 and same["regret_s_per_decision"] == 0.0
    assert noisy["variant"]["rollout_noise"] == 0.1 and noisy["agreement"] < 1.0 and noisy["regret_s_per_decision"] > 0.0
