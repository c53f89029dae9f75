"""Ray RLlib (corral.rllib, the `[rllib]` extra): the environment as an RLlib multi-agent
env, PPO with the action mask on a local Ray instance with 2 env runners, both modes
through `python -m corral.train --backend rllib`, and the exported ONNX checked
torch = onnxruntime = tract and loaded by the simulator like any other model.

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
from corral import rllib
from corral import train as train_cli
from corral.envs import HerdingEnv, HerdingParallelEnv
from corral.export import masked_argmax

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


def test_env_runners_only_take_allowed_actions_and_their_throughput_is_measured(local_ray):
    # Two remote env runners sample with the (untrained, near-uniform) PPO module: without
    # the mask on the logits it would pick absent or contained TAs all the time.
    config = rllib.ppo_config("sp", num_env_runners=2, conditions=[COND], time_limit_s=20.0, train_batch=256, minibatch=128, epochs=1)
    algo = config.build_algo()
    try:
        def check(runner):
            taken = forbidden = masked = 0
            for ep in runner.sample(num_timesteps=200, random_actions=False):
                for agent, sa in ep.agent_episodes.items():
                    acts = np.asarray(sa.get_actions())
                    obs = sa.get_observations()  # one more than actions: the last is after the last action
                    masks = np.asarray(obs["action_mask"] if isinstance(obs, dict) else [o["action_mask"] for o in obs])[: len(acts)]
                    taken += len(acts)
                    forbidden += int((masks[np.arange(len(acts)), acts] == 0).sum())
                    masked += int((masks == 0).sum())
            return taken, forbidden, masked

        counts = algo.env_runner_group.foreach_env_runner(check, local_env_runner=False)
        # The same runners, measured as `python -m corral.throughput --backend rllib` does.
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
    card = train_cli.main([
        "--backend", "rllib", "--num-env-runners", "2", "--mode", mode, "--out", str(out), "--seed", "5",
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
