"""Ray RLlib (corral.train.rllib, the `[rllib]` extra): the environment as an RLlib multi-agent
env, PPO with the action mask on a local Ray instance with 2 env runners, both modes
and both layouts through `python -m corral.train rllib [--layout v2]`, and the
exported ONNX checked torch = onnxruntime = tract and loaded by the simulator like any
other model. v2: one herder observes per step, GAE discounts each transition by
`gamma ** dt_s`, a dagger network can start the module (`--init`).

CI installs ray (python/requirements.txt): without it this module fails, it never skips.
"""

import json
import shutil
import sys
import tempfile

import numpy as np
import onnxruntime as ort
import pytest
import ray  # noqa: F401  (an ImportError here is a failure: CI installs the [rllib] extra)
from gymnasium.error import ResetNeeded

import corral
from corral.train import rllib
from corral.train.__main__ import main as train_main
from corral.envs import EventHerdingParallelEnv, HerdingEnv, HerdingParallelEnv
from corral.export import masked_argmax

# Training smoke runs: left out by `scripts/test --quick`. One Ray instance for the module:
# its tests go to one pytest-xdist worker (scripts/test runs with --dist loadgroup).
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

COND = "random:100:3"
# Functions defined here run on the env runners: ship them by value (the workers cannot
# import this test module).
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def local_ray():
    tmp = tempfile.mkdtemp(prefix="corral-ray-", dir="/tmp")
    assert rllib.init_ray(num_cpus=2, object_store_mb=200, temp_dir=tmp), "Ray was already running"
    yield
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)


def test_the_multi_agent_env_is_the_pettingzoo_env_with_the_mask_in_the_observation():
    env = rllib.HerdingMultiAgentEnv({"mode": "sp", "conditions": [COND], "time_limit_s": 5.0, "seed": 4})
    ref = HerdingParallelEnv(conditions=COND, time_limit_s=5.0, seed=4)
    assert env.possible_agents == ref.possible_agents
    for a in env.possible_agents:
        space = env.observation_spaces[a]
        # The sizes are the env's own (whatever observation layout it has), never hard-coded.
        assert space["observations"] == ref.observation_space(a) and space["action_mask"].shape == (ref.action_space(a).n,)
    obs, infos = env.reset(seed=9)
    robs, rinfos = ref.reset(seed=9)
    for a in env.possible_agents:
        assert np.array_equal(obs[a]["observations"], robs[a]) and np.array_equal(obs[a]["action_mask"], rinfos[a]["action_mask"])
        assert env.observation_spaces[a].contains(obs[a])
    for steps in range(1, 100):
        acts = {a: int(np.flatnonzero(obs[a]["action_mask"])[-1]) for a in env.possible_agents}
        obs, rew, terms, truncs, infos = env.step(acts)
        robs, rrew, rterms, rtruncs, rinfos = ref.step(acts)
        assert rew == rrew and all(np.array_equal(obs[a]["observations"], robs[a]) for a in obs)
        if terms["__all__"] or truncs["__all__"]:
            break
    assert steps == 20 and truncs["__all__"] and not terms["__all__"], "5 s = 20 decisions, truncated together"
    assert all("episode" in infos[a] for a in env.possible_agents) and env.agents == []
    with pytest.raises(ResetNeeded):
        env.step({a: 0 for a in env.possible_agents})


def test_the_multi_agent_env_in_hs_mode_is_the_gymnasium_env_beside_sca():
    env = rllib.HerdingMultiAgentEnv({"mode": "hs", "conditions": [COND], "time_limit_s": 5.0, "seed": 2})
    ref = HerdingEnv(conditions=COND, time_limit_s=5.0, seed=2)
    assert env.possible_agents == ["herder_0"]
    obs, _ = env.reset(seed=3)
    robs, rinfo = ref.reset(seed=3)
    assert np.array_equal(obs["herder_0"]["observations"], robs) and np.array_equal(obs["herder_0"]["action_mask"], rinfo["action_mask"])
    obs, rew, terms, truncs, infos = env.step({"herder_0": 1 if obs["herder_0"]["action_mask"][1] else 0})
    assert set(terms) == {"herder_0", "__all__"} and np.isfinite(rew["herder_0"])
    with pytest.raises(ValueError, match="unknown mode"):
        rllib.HerdingMultiAgentEnv({"mode": "xx"})


def sampled_actions(runner, timesteps: int) -> tuple[int, int, int]:
    """On an env runner: actions taken, of them forbidden by their mask, masked actions seen."""
    taken = forbidden = masked = 0
    for ep in runner.sample(num_timesteps=timesteps, random_actions=False):
        for agent, sa in ep.agent_episodes.items():
            acts = np.asarray(sa.get_actions())
            obs = sa.get_observations()  # one more than actions: the last is after the last action
            masks = np.asarray(obs["action_mask"] if isinstance(obs, dict) else [o["action_mask"] for o in obs])[: len(acts)]
            taken += len(acts)
            forbidden += int((masks[np.arange(len(acts)), acts] == 0).sum())
            masked += int((masks == 0).sum())
    return taken, forbidden, masked


def test_env_runners_only_take_allowed_actions_and_their_throughput_is_measured(local_ray):
    # Two remote env runners sample with the (untrained, near-uniform) PPO module: without
    # the mask on the logits it would pick absent or contained TAs all the time.
    config = rllib.ppo_config("sp", num_env_runners=2, conditions=[COND], time_limit_s=20.0, train_batch=256, minibatch=128, epochs=1)
    algo = config.build_algo()
    try:
        counts = algo.env_runner_group.foreach_env_runner(lambda r: sampled_actions(r, 200), local_env_runner=False)
        # The same runners, measured as `python -m corral.train throughput --backend rllib` does.
        speed = rllib.measure_throughput("sp", num_env_runners=2, envs_per_runner=1, seconds=0.5, algo=algo)
    finally:
        algo.stop()
    assert speed["env_runners"] == 2 and speed["env_steps_per_s"] > 0 and speed["agent_steps"] == 2 * speed["env_steps"] >= 2 * 2 * 500
    assert len(counts) == 2
    taken, forbidden, masked = map(sum, zip(*counts))
    # Random starts of 3-5 TAs in 5 slots: about one forbidden action per decision, so a
    # near-uniform module without the mask would take ~1/6 of them.
    assert taken >= 2 * 200 and masked >= taken // 2
    assert forbidden == 0


# Two PPO iterations of 512 world steps each: 1 learned agent per world in hs, 2 in sp.
@pytest.mark.parametrize("mode, steps", [("hs", 1024), ("sp", 2048)])
def test_train_with_the_rllib_backend_exports_a_model_like_the_others(local_ray, tmp_path, mode, steps):
    out = tmp_path / mode
    card = train_main([
        "rllib", "--num-env-runners", "2", "--mode", mode, "--out", str(out), "--seed", "5",
        "--steps", str(steps), "--envs", "2", "--n-steps", "256", "--batch-size", "128", "--epochs", "2",
        "--conditions", COND, "--time-limit", "30",
    ])
    onnx_path = out / f"{mode}-drl.onnx"
    assert json.loads((out / f"{mode}-drl.card.json").read_text()) == card
    assert card["format"] == corral.CARD_FORMAT and card["mode"] == mode and card["observation"] == corral.layout()
    t = card["training"]
    assert t["backend"] == "rllib" and t["env_runners"] == 2 and t["steps"] >= steps and "RLlib" in t["algorithm"]
    assert len(t["curve"]) == 2 and t["curve"][-1]["env_steps"] == 1024, "two training iterations"
    assert (out / "curve.csv").read_text().count("\n") == len(t["curve"]) + 1
    assert (out / "rllib-checkpoint").is_dir()
    # The server's format: obs [batch, OBS_DIM] -> logits [batch, N_ACTIONS], the mask outside.
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape[1]) for i in sess.get_inputs()] == [("obs", corral.OBS_DIM)]
    assert [(o.name, o.shape[1]) for o in sess.get_outputs()] == [("logits", corral.N_ACTIONS)]
    obs, masks = rllib.probe_observations(mode, [COND], seed=1, n_steps=40)
    logits = sess.run(["logits"], {"obs": obs})[0]
    tract = corral.OnnxPolicy(str(onnx_path))
    assert np.array_equal(masked_argmax(logits, masks), tract.act(obs, masks))
    assert np.abs(logits - tract.logits(obs)).max() < 1e-4
    # The simulator (the server's loader: card format, layout, SHA-256) runs it as a policy.
    rows = corral.run_trials([f"onnx:{onnx_path}", "sca"], conditions="random:2:7", time_limit_s=5.0)
    assert len(rows) == 2 and rows[0]["policies"][0] == f"onnx:{mode}-drl@{card['sha256'][:12]}"


# ---------------------------------------------------------------- v2: decisions at events


def test_the_v2_multi_agent_env_gives_each_herder_only_its_own_decisions():
    # Self-play on the event env: one herder observes (and acts) per step, each gets its
    # reward and dt_s summed since its previous decision, both get the last observation.
    env = rllib.HerdingMultiAgentEnv({"mode": "sp", "layout": "v2", "conditions": [COND], "time_limit_s": 300.0, "seed": 4})
    ref = EventHerdingParallelEnv(conditions=COND, seed=4)
    for a in env.possible_agents:
        assert env.observation_spaces[a]["observations"] == ref.observation_space(a)
        assert env.observation_spaces[a]["observations"].shape == (corral.OBS_DIM_V2,)
    obs, infos = env.reset(seed=9)
    robs, rinfos = ref.reset(seed=9)
    assert list(obs) == ["herder_0"] and np.array_equal(obs["herder_0"]["observations"], robs["herder_0"])
    returns = {a: 0.0 for a in env.possible_agents}
    for _ in range(2000):
        acts = env.env.teacher_actions("sca")
        assert list(acts) == list(obs), "the deciding herder is the one observed"
        obs, rew, terms, truncs, infos = env.step(acts)
        robs, rrew, *_ = ref.step(acts)
        if terms["__all__"] or truncs["__all__"]:
            break
        assert len(obs) == 1 and set(rew) <= set(obs) and set(infos) == set(obs) and set(terms) == set(obs) | {"__all__"}
        for a in obs:
            assert env.observation_spaces[a].contains(obs[a]) and infos[a]["deciding"]
            assert np.array_equal(obs[a]["observations"], robs[a]) and rew.get(a, 0.0) == rrew[a]
        for a, r in rew.items():
            returns[a] += r
    assert terms["__all__"] and set(obs) == set(env.possible_agents) == set(rew)
    ep = infos["herder_0"]["episode"]
    for a in env.possible_agents:
        returns[a] += rew[a]
        assert abs(returns[a] - ep["return"]) < 1e-4, "each herder's rewards sum to the team's return"
    with pytest.raises(ValueError, match="unknown layout"):
        rllib.HerdingMultiAgentEnv({"mode": "sp", "layout": "v3"})


@pytest.mark.parametrize("mode", ["hs", "sp"])
def test_the_v2_multi_agent_env_checks_at_the_period_its_config_names(mode):
    env = rllib.HerdingMultiAgentEnv({"mode": mode, "layout": "v2", "conditions": [COND], "seed": 4, "decision_period_s": 1.0})
    obs, infos = env.reset(seed=9)
    gaps = []
    while len(gaps) < 150:
        obs, rew, terms, truncs, infos = env.step(env.env.teacher_actions("sca") if mode == "sp" else {"herder_0": env.env.teacher_action("sca")})
        gaps += [infos[a]["dt_s"] for a in obs if "episode" not in infos[a]]
        if terms["__all__"] or truncs["__all__"]:
            obs, infos = env.reset()
    assert abs(np.percentile(gaps, 90) - 1.0) < 0.02, np.percentile(gaps, [50, 90, 99])
    with pytest.raises(ValueError, match="0.25 to 30 s"):
        rllib.HerdingMultiAgentEnv({"mode": mode, "layout": "v2", "decision_period_s": 0.1})
    with pytest.raises(ValueError, match="the v2 layout's"):
        rllib.HerdingMultiAgentEnv({"mode": mode, "layout": "v1", "decision_period_s": 1.0})
    with pytest.raises(ValueError, match="the v2 layout's"):
        rllib.ppo_config(mode, layout="v1", decision_period_s=1.0)
    with pytest.raises(ValueError, match="0.25 to 30 s"):
        rllib.ppo_config(mode, layout="v2", decision_period_s=40.0)


def test_a_decision_period_is_refused_where_it_means_nothing_before_ray_starts(tmp_path):
    with pytest.raises(SystemExit):
        rllib.main(["--mode", "hs", "--out", str(tmp_path / "v1"), "--decision-period", "1", "--steps", "256"])
    with pytest.raises(SystemExit, match="0.25 to 30 s"):
        rllib.main(["--layout", "v2", "--mode", "hs", "--out", str(tmp_path / "v2"), "--decision-period", "0.1",
                        "--steps", "256", "--conditions", COND])
    assert not (tmp_path / "v1").exists() and not (tmp_path / "v2").exists()


def test_per_second_value_targets_are_daggers_advantages():
    # One herder's chain of 12 transitions: RLlib's layout (values with the bootstrap
    # step appended, terminal / truncated flags on the last real step) against dagger's.
    from corral.train.dagger import advantages

    rng = np.random.default_rng(0)
    n = 12
    values = rng.normal(size=n + 1).astype(np.float32)
    rewards = np.append(rng.normal(size=n), 0.0).astype(np.float32)
    dt = np.append(rng.choice([0.0, 0.25, 1.3, 2.0], size=n), 0.0).astype(np.float32)
    for terminal in (True, False):
        flags = np.zeros(n + 1, dtype=np.float32)
        flags[n - 1] = 1.0
        zero = np.zeros(n + 1, dtype=np.float32)
        got = rllib.per_second_value_targets(values, rewards, flags if terminal else zero, zero if terminal else flags, 0.99 ** dt, 0.95)
        b = {"rew": rewards[:n].astype(np.float64), "dt": dt[:n].astype(np.float64), "val": values[:n].astype(np.float64),
             "next_val": np.append(values[1:n], 0.0 if terminal else values[n]).astype(np.float64),
             "term": np.arange(n) == n - 1 if terminal else np.zeros(n, dtype=bool),
             "succ": np.append(np.arange(1, n), -1)}
        _, ret = advantages(b, 0.99, 0.95)
        assert np.allclose(got[:n], ret, atol=1e-5), terminal
    # A fixed gamma (every dt_s = 1 s) is RLlib's own GAE.
    from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets

    flags = np.zeros(n + 1, dtype=np.float32)
    flags[n - 1] = 1.0
    ones = np.full(n + 1, 0.99, dtype=np.float32)
    assert np.allclose(rllib.per_second_value_targets(values, rewards, flags, 0 * flags, ones, 0.95),
                       compute_value_targets(values, rewards, flags, 0 * flags, 0.99, 0.95), atol=1e-5)


def _shaping_values():
    # What a transition's reward may hold beyond -dt_s/60: containments and escapes.
    return np.unique([(0.1 * c - 0.2 * e) / n for n in range(1, 6) for c in range(6) for e in range(4)])


def test_the_v2_learner_discounts_each_transition_by_its_own_seconds_and_starts_from_a_dagger_run(local_ray, tmp_path, monkeypatch):
    import torch

    from corral.train.nets import Net

    config = rllib.ppo_config("sp", layout="v2", num_env_runners=2, conditions=[COND], time_limit_s=60.0, train_batch=512, minibatch=256, epochs=1)
    algo = config.build_algo()
    seen = []
    real = rllib.per_second_value_targets

    def spy(values, rewards, terminateds, truncateds, discounts, lambda_):
        seen.append((rewards.copy(), discounts.copy()))
        return real(values, rewards, terminateds, truncateds, discounts, lambda_)

    monkeypatch.setattr(rllib, "per_second_value_targets", spy)
    try:
        learner = algo.learner_group._learner
        names = [type(c).__name__ for c in learner._learner_connector.connectors]
        assert names[-1] == "PerSecondGAE" and "GeneralAdvantageEstimation" not in names
        algo.train()
        # --init: a dagger network (state.pt) becomes the module, on the learner and the runners.
        torch.manual_seed(3)
        net = Net(128)
        torch.save({"net": net.state_dict(), "hidden": 128, "phase": "done", "ppo_steps": 7, "dagger": [{}, {}]}, tmp_path / "state.pt")
        summary = rllib.load_dagger_state(algo, tmp_path / "state.pt")
        probe, _ = rllib.probe_observations("sp", [COND], seed=2, n_steps=20, layout_version="v2")
        with torch.no_grad():
            want = net.actor(torch.as_tensor(probe)).numpy()
            want_v = net.critic(torch.as_tensor(probe)).squeeze(1).numpy()
            lm = learner.module[rllib.POLICY_ID]
            got_v = lm.compute_values({"obs": {"observations": torch.as_tensor(probe), "action_mask": torch.ones(len(probe), 6)}}).numpy()
        remote = algo.env_runner_group.foreach_env_runner(
            lambda r: rllib.ActorLogits(r.module[rllib.POLICY_ID])(torch.as_tensor(probe)).detach().numpy(), local_env_runner=False)
        # v2 masks forbid "none" while a TA is left: the runners never take a forbidden action.
        taken, forbidden, masked = map(sum, zip(*algo.env_runner_group.foreach_env_runner(lambda r: sampled_actions(r, 100), local_env_runner=False)))
    finally:
        algo.stop()
    assert summary["dagger_rounds"] == 2 and summary["ppo_steps"] == 7
    assert taken >= 2 * 100 and masked >= taken and forbidden == 0
    assert np.abs(got_v - want_v).max() < 1e-5 and len(remote) == 2
    assert all(np.abs(r - want).max() < 1e-5 for r in remote)
    assert len(seen) == 1
    rewards, discounts = seen[0]
    dt = np.log(discounts) / np.log(0.99)
    # At most a few seconds: the 2 s check (a little more where the partner's events interleave).
    assert len(rewards) >= 512 and dt.min() > -1e-4 and dt.max() < 5.0
    assert len(np.unique(np.round(dt, 3))) > 3, "the discount differs with each transition's length"
    # The reward (from the batch) and the seconds (from the infos) are the same
    # transition's: -1/60 per second plus containment/escape shaping, nothing else.
    residual = rewards + dt / 60.0
    near = np.abs(residual[:, None] - _shaping_values()[None, :]).min(axis=1)
    assert near.max() < 2e-4, residual[near >= 2e-4]
    assert (np.abs(residual) < 2e-4).mean() > 0.8


# Two PPO iterations of 512 decisions each, on the v2 envs (self-play at a 1 s check).
@pytest.mark.parametrize("mode,period", [("hs", None), ("sp", 1.0)])
def test_the_rllib_command_on_the_v2_layout_exports_a_v2_model(local_ray, tmp_path, mode, period):
    out = tmp_path / mode
    card = train_main([
        "rllib", "--layout", "v2", "--num-env-runners", "2", "--mode", mode, "--out", str(out), "--seed", "5",
        "--steps", "1024", "--envs", "2", "--n-steps", "256", "--batch-size", "256", "--epochs", "1",
        "--conditions", COND, "--time-limit", "60", *(["--decision-period", str(period)] if period else []),
    ])
    onnx_path = out / f"{mode}-drl.onnx"
    assert json.loads((out / f"{mode}-drl.card.json").read_text()) == card
    want = period or corral.DECISION_PERIOD_S
    assert card["observation"] == {**corral.layout(corral.LAYOUT_VERSION_V2), "decision_period_s": want} and card["mode"] == mode
    assert card["training"]["decision_period_s"] == want and f"{want:g} s check" in card["training"]["environment"]
    assert corral.OnnxPolicy(str(onnx_path)).decision_period_s == want, "the simulator plays it at the period it was trained at"
    t = card["training"]
    assert t["backend"] == "rllib" and t["layout"] == "v2" and "PerSecondGAE" in t["algorithm"]
    assert t["hyperparameters"]["gamma"] == 0.99 and t["hyperparameters"]["entropy_coeff"] == 0.0
    assert t["reward"]["per_second"] == pytest.approx(-1 / 60)
    assert len(t["curve"]) == 2 and t["steps"] >= 1024 and t["export_check"]["onnxruntime_vs_tract"] < 1e-4
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape[1]) for i in sess.get_inputs()] == [("obs", corral.OBS_DIM_V2)]
    obs, masks = rllib.probe_observations(mode, [COND], seed=1, n_steps=40, layout_version="v2")
    logits = sess.run(["logits"], {"obs": obs})[0]
    tract = corral.OnnxPolicy(str(onnx_path))
    assert np.array_equal(masked_argmax(logits, masks), tract.act(obs, masks))
    # The simulator plays it as a v2 model (decisions at events) beside SCA and beside itself.
    m = f"onnx:{onnx_path}"
    rows = corral.run_trials([m, "sca"], conditions="random:2:7", time_limit_s=20.0)
    rows += corral.run_trials([m, m], conditions="random:2:7", time_limit_s=20.0)
    assert len(rows) == 4 and rows[0]["policies"][0] == f"onnx:{mode}-drl@{card['sha256'][:12]}"


def test_an_ensemble_run_is_refused_as_rllib_init_with_a_message(tmp_path):
    """A dagger run started from an ensemble has an ensemble actor; RLlib's module is one
    MLP: refused before Ray starts, and nothing is written."""
    torch = pytest.importorskip("torch")
    torch.save({"net": {}, "hidden": 16, "layers": 1, "members": [(16, 1), (16, 1)], "phase": "done"}, tmp_path / "state.pt")
    with pytest.raises(SystemExit, match="ensemble of 2 MLPs"):
        rllib.main(["--layout", "v2", "--mode", "hs", "--out", str(tmp_path / "out"),
                        "--init", str(tmp_path / "state.pt"), "--steps", "256", "--conditions", COND])
    assert not (tmp_path / "out").exists()
