"""The environments over the Rust simulator: shapes, masks, determinism, the standard checkers."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import corral
from corral.envs import HerdingEnv, HerdingParallelEnv, Sb3VecEnv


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


def test_sb3_vec_env_reports_episodes_and_terminal_observations():
    env = Sb3VecEnv("hs", 4, ["C"], seed=0, time_limit_s=5.0)
    env.reset()
    infos_done = []
    for _ in range(25):
        env.step_async(np.zeros(4, dtype=np.int64))
        obs, rew, dones, infos = env.step_wait()
        infos_done += [i for i, d in zip(infos, dones) if d]
    assert infos_done, "5 s episodes end within 25 decisions"
    i = infos_done[0]
    assert i["terminal_observation"].shape == (45,) and i["TimeLimit.truncated"] and "episode" in i
    assert np.stack(env.env_method("action_masks")).shape == (4, 6)


def test_throughput_is_measured():
    from corral.throughput import measure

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
