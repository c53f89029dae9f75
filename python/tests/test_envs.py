"""The environments over the Rust simulator: shapes, masks, determinism, the standard checkers."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import corral
from corral.envs import HerdingEnv, HerdingParallelEnv
from corral.train.sb3 import Sb3VecEnv


def test_vec_env_shapes_and_masks():
    env = corral.VecEnv("sp", 4, ["C"], seed=1)
    assert (env.n_agents, env.agents_per_world, env.obs_dim, env.n_actions) == (8, 2, 45, 6)
    obs, masks = env.observe()
    assert obs.shape == (8, 45) and obs.dtype == np.float32
    assert masks.shape == (8, 6) and masks[:, 0].all()
    o, m, r, te, tr, fo, eps = env.step(np.zeros(8, dtype=np.int64))
    assert r.shape == (8,) and np.allclose(r, -0.0001)
    with pytest.raises(ValueError, match="out of range"):
        env.step(np.full(8, 6, dtype=np.int64))
    with pytest.raises(ValueError, match="8 agents"):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="unknown mode"):
        corral.VecEnv("xx", 1)
    with pytest.raises(ValueError, match="unknown policy"):
        corral.VecEnv("hs", 1, partner="nope")


def run_sca(env, steps):
    out = []
    for _ in range(steps):
        o, m, r, te, tr, fo, eps = env.step(env.reference_actions())
        out.append((o.copy(), r.copy()))
    return out


def test_same_seed_same_trajectories():
    a = run_sca(corral.VecEnv("hs", 3, ["B", "C"], seed=9), 400)
    b = run_sca(corral.VecEnv("hs", 3, ["B", "C"], seed=9), 400)
    c = run_sca(corral.VecEnv("hs", 3, ["B", "C"], seed=10), 400)
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a, b))
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, c))


def test_sca_through_the_env_contains_and_earns_the_containment_reward():
    env = corral.VecEnv("hs", 8, ["C"], seed=2)
    episodes = []
    while len(episodes) < 8:
        *_, eps = env.step(env.reference_actions())
        episodes += eps
    assert sum(e["contained"] for e in episodes) >= 7
    for e in episodes:
        if e["contained"]:
            assert 0 < e["return"] <= 0.6 - 0.0001 * e["steps"] + 1e-9


def test_gymnasium_env_passes_the_checker():
    env = HerdingEnv(seed=0)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert info["action_mask"][0]


def test_pettingzoo_env_passes_the_parallel_api_test():
    parallel_api_test(HerdingParallelEnv(seed=0), num_cycles=200)
    # Short episodes, so the test also sees both agents end (and leave `agents`) twice.
    parallel_api_test(HerdingParallelEnv(seed=0, time_limit_s=10.0), num_cycles=200)


def test_pettingzoo_env_passes_the_parallel_seed_test():
    # Two envs seeded alike run alike: needs a space per env and per agent (a shared
    # module-level space was re-seeded by the second env and by the second agent).
    parallel_seed_test(lambda: HerdingParallelEnv(seed=0), num_cycles=100)
    parallel_seed_test(lambda: HerdingParallelEnv(seed=0, time_limit_s=10.0), num_cycles=100)


def test_spaces_are_not_shared_between_envs_or_agents():
    a, b = HerdingEnv(seed=0), HerdingEnv(seed=0)
    assert a.observation_space is not b.observation_space and a.action_space is not b.action_space
    assert a.observation_space == b.observation_space and a.action_space == b.action_space == gym.spaces.Discrete(corral.N_ACTIONS)
    a.action_space.seed(1)
    b.action_space.seed(1)
    first = [a.action_space.sample() for _ in range(20)]
    HerdingEnv(seed=0).action_space.seed(2)  # a third env's seeding moves neither sampler
    assert [b.action_space.sample() for _ in range(20)] == first
    p, q = HerdingParallelEnv(), HerdingParallelEnv()
    spaces = [env.action_space(x) for env in (p, q) for x in env.possible_agents]
    spaces += [env.observation_space(x) for env in (p, q) for x in env.possible_agents]
    assert len({id(s) for s in spaces}) == 8
    assert all(p.action_space(x) is p.action_space(x) for x in p.possible_agents), "the same object on every call"


@pytest.mark.filterwarnings("ignore:.*render_mode='human' that is not in the possible render_modes")
def test_gymnasium_make_builds_the_registered_env():
    assert "corral/Herding-v0" in gym.registry
    env = gym.make("corral/Herding-v0", conditions="random:100:5", partner="sca", time_limit_s=5.0, seed=3)
    assert isinstance(env.unwrapped, HerdingEnv) and env.spec.id == "corral/Herding-v0"
    assert env.unwrapped._args == {"conditions": ["random:100:5"], "time_limit_s": 5.0, "partner": "sca"}
    obs, info = env.reset(seed=4)
    assert obs.shape == (corral.OBS_DIM,) and env.observation_space.contains(obs)
    # The same trajectory as the class built directly.
    direct = HerdingEnv(conditions="random:100:5", time_limit_s=5.0, seed=3)
    assert np.array_equal(direct.reset(seed=4)[0], obs)
    for _ in range(30):
        step = env.step(0)
        assert np.array_equal(direct.step(0)[0], step[0])
        if step[2] or step[3]:
            break
    assert step[3] and "episode" in step[4], "a 5 s episode is truncated within 30 decisions"
    with pytest.raises(ValueError, match="does not render"):
        gym.make("corral/Herding-v0", render_mode="human")


def test_gymnasium_env_refuses_to_step_after_the_episode_ended():
    env = HerdingEnv(time_limit_s=5.0, seed=0)
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step(0)
    raw = corral.VecEnv("hs", 1, ["C"], seed=0, time_limit_s=5.0)
    obs, _ = env.reset(seed=7)
    assert np.array_equal(obs, raw.reset(7)[0][0])
    for steps in range(1, 100):
        obs, reward, terminated, truncated, info = env.step(0)
        o, m, r, te, tr, final, eps = raw.step(np.zeros(1, dtype=np.int64))
        if terminated or truncated:
            break
        assert np.array_equal(obs, o[0]) and reward == r[0]
    assert truncated and not terminated and steps == 20, "5 s = 20 decisions of 0.25 s"
    # The episode's last observation, not the next episode's first.
    assert np.array_equal(obs, final[0]) and not np.array_equal(obs, o[0])
    assert info["episode"]["steps"] == 20 and "next_episode_obs" not in info
    for _ in range(2):
        with pytest.raises(ResetNeeded, match="after the episode ended.*call reset"):
            env.step(0)
    # reset() starts the next episode, exactly as a fresh env seeded alike would.
    obs, info = env.reset(seed=8)
    assert np.array_equal(obs, HerdingEnv(time_limit_s=5.0).reset(seed=8)[0])
    assert not any(env.step(0)[2:4])


def test_pettingzoo_env_refuses_to_step_after_the_episode_ended():
    env = HerdingParallelEnv(time_limit_s=5.0, seed=0)
    noop = {x: 0 for x in env.possible_agents}
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step(noop)
    obs, infos = env.reset(seed=5)
    with pytest.raises(ValueError, match="no action for herder_1"):
        env.step({"herder_0": 0})
    for steps in range(1, 100):
        obs, rew, terms, truncs, infos = env.step(noop)
        if any(terms.values()) or any(truncs.values()):
            break
    assert steps == 20 and all(truncs.values()) and env.agents == []
    assert all("episode" in infos[x] for x in env.possible_agents)
    with pytest.raises(ResetNeeded, match="after the episode ended.*call reset"):
        env.step(noop)
    obs, infos = env.reset(seed=5)
    assert env.agents == env.possible_agents
    fresh, _ = HerdingParallelEnv(time_limit_s=5.0).reset(seed=5)
    assert all(np.array_equal(obs[x], fresh[x]) for x in env.possible_agents)
    env.step(noop)


def test_sb3_vec_env_reports_episodes_and_terminal_observations():
    env = Sb3VecEnv("hs", 4, ["C"], seed=0, time_limit_s=5.0)
    env.reset()
    infos_done = []
    for _ in range(25):
        env.step_async(np.zeros(4, dtype=np.int64))
        obs, rew, dones, infos = env.step_wait()
        infos_done += [i for i, d in zip(infos, dones) if d]
    assert infos_done, "5 s episodes end within 25 decisions"
    # The vectorised env keeps resetting finished worlds itself (SB3 and training rely on it).
    assert len(infos_done) == 4 and not dones.any() and obs.shape == (4, 45)
    i = infos_done[0]
    assert i["terminal_observation"].shape == (45,) and i["TimeLimit.truncated"] and "episode" in i
    assert np.stack(env.env_method("action_masks")).shape == (4, 6)


def test_throughput_is_measured():
    from corral.train.throughput import measure

    r = measure("sp", 2, 0.2)
    assert r["agents"] == 4 and r["steps_per_s"] > 0 and r["simulated_s_per_wall_s"] > 0


def test_random_starts_are_a_condition_source():
    env = corral.VecEnv("hs", 2, ["random:100:5"], seed=0)
    assert env.n_agents == 2
    rows = corral.run_trials(["sca", "sca"], conditions="random:4:5", time_limit_s=5.0)
    assert [r["trial_id"] for r in rows] == [1, 2, 3, 4]
    assert rows == corral.run_trials(["sca", "sca"], conditions="random:4:5", time_limit_s=5.0)
    with pytest.raises(ValueError, match="random:N"):
        corral.VecEnv("hs", 1, ["random:lots"])
