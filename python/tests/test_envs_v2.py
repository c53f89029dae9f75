"""The v2 environments (decisions at events, `corral-obs-v2`) over the Rust `EventVecEnv`:
the standard checkers, own spaces, the end of an episode, and the same episodes as
`EventVecEnv` itself played with the same actions."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import corral
from corral.envs import ENV_ID_V2, EventHerdingEnv, EventHerdingParallelEnv, mask_v2

COND = "random:100:3"


def test_gymnasium_env_passes_the_checker():
    env = EventHerdingEnv(conditions=COND, seed=0)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (corral.OBS_DIM_V2,) and env.observation_space.contains(obs)
    assert info["dt_s"] == 0.0 and info["action_mask"].dtype == np.int8


def test_pettingzoo_env_passes_the_parallel_api_test():
    parallel_api_test(EventHerdingParallelEnv(conditions=COND, seed=0), num_cycles=300)
    # Short episodes: the test also sees both agents end (and leave `agents`) twice.
    parallel_api_test(EventHerdingParallelEnv(conditions=COND, seed=0, time_limit_s=10.0), num_cycles=300)


def test_pettingzoo_env_passes_the_parallel_seed_test():
    parallel_seed_test(lambda: EventHerdingParallelEnv(conditions=COND, seed=0), num_cycles=100)
    parallel_seed_test(lambda: EventHerdingParallelEnv(conditions=COND, seed=0, time_limit_s=10.0), num_cycles=100)


def test_spaces_are_not_shared_between_envs_or_agents():
    a, b = EventHerdingEnv(), EventHerdingEnv()
    assert a.observation_space is not b.observation_space and a.action_space is not b.action_space
    assert a.observation_space == b.observation_space and a.observation_space.shape == (corral.OBS_DIM_V2,)
    a.action_space.seed(1)
    b.action_space.seed(1)
    first = [a.action_space.sample() for _ in range(20)]
    EventHerdingEnv().action_space.seed(2)
    assert [b.action_space.sample() for _ in range(20)] == first
    p, q = EventHerdingParallelEnv(), EventHerdingParallelEnv()
    spaces = [env.action_space(x) for env in (p, q) for x in env.possible_agents]
    spaces += [env.observation_space(x) for env in (p, q) for x in env.possible_agents]
    assert len({id(s) for s in spaces}) == 8
    assert all(p.observation_space(x) is p.observation_space(x) for x in p.possible_agents)


@pytest.mark.filterwarnings("ignore:.*render_mode='human' that is not in the possible render_modes")
def test_gymnasium_make_builds_the_registered_v2_env():
    assert ENV_ID_V2 in gym.registry
    env = gym.make(ENV_ID_V2, conditions=COND, partner="sca", time_limit_s=20.0, seed=3)
    assert isinstance(env.unwrapped, EventHerdingEnv) and env.spec.id == ENV_ID_V2
    obs, _ = env.reset(seed=4)
    direct = EventHerdingEnv(conditions=COND, time_limit_s=20.0, seed=3)
    assert np.array_equal(direct.reset(seed=4)[0], obs)
    for _ in range(100):
        step = env.step(1)
        assert np.array_equal(direct.step(1)[0], step[0])
        if step[2] or step[3]:
            break
    assert step[2] or step[3]
    with pytest.raises(ValueError, match="does not render"):
        gym.make(ENV_ID_V2, render_mode="human")


def test_the_final_mask_is_the_envs_rule():
    # `mask_v2` (used on the last observation, which the Rust env reports without a mask)
    # agrees with every mask the Rust env gives.
    env = corral.EventVecEnv("sp", 4, [COND], seed=2)
    d = env.observe()
    for _ in range(300):
        assert np.array_equal(mask_v2(d["obs"][d["deciding"]]), d["masks"][d["deciding"]])
        d = env.step(env.teacher_actions("sca"))


def test_gymnasium_env_refuses_to_step_after_the_episode_ended_and_plays_like_event_vec_env():
    env = EventHerdingEnv(conditions=COND, time_limit_s=300.0, seed=0)
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step(0)
    raw = corral.EventVecEnv("hs", 1, [COND], seed=0, time_limit_s=300.0)
    obs, _ = env.reset(seed=7)
    d = raw.reset(7)
    assert np.array_equal(obs, d["obs"][0])
    ret = 0.0
    for steps in range(1, 1000):
        a = env.teacher_action("sca")
        assert a == int(raw.teacher_actions("sca")[0])
        obs, reward, terminated, truncated, info = env.step(a)
        d = raw.step(np.array([a], dtype=np.int64))
        assert reward == float(d["rewards"][0]) and info["dt_s"] == float(d["dt_s"][0]) > 0
        ret += reward
        if terminated or truncated:
            break
        assert np.array_equal(obs, d["obs"][0]) and np.array_equal(info["action_mask"], d["masks"][0])
    # SCA beside SCA contains; the episode's last observation, not the next one's first.
    assert terminated and not truncated and np.array_equal(obs, d["final_obs"][0])
    assert info["episode"] == d["episodes"][0] and info["episode"]["steps"] == steps
    assert abs(info["episode"]["return"] - ret) < 1e-4
    assert info["action_mask"].tolist() == [1, 0, 0, 0, 0, 0], "every TA contained: only 'none'"
    for _ in range(2):
        with pytest.raises(ResetNeeded, match="after the episode ended.*call reset"):
            env.step(0)
    obs, _ = env.reset(seed=8)
    assert np.array_equal(obs, EventHerdingEnv(conditions=COND).reset(seed=8)[0])


def test_pettingzoo_env_gives_each_herder_its_own_transitions_like_event_vec_env():
    # Both herders act by SCA's choice; the raw env is played alike, and each herder's
    # reward and dt_s (reported at its next decision) are the sums of the raw steps since
    # its previous one.
    env = EventHerdingParallelEnv(conditions=COND, seed=0)
    raw = corral.EventVecEnv("sp", 1, [COND], seed=0)
    obs, infos = env.reset(seed=11)
    d = raw.reset(11)
    assert [infos[x]["deciding"] for x in env.possible_agents] == [True, False], "slot 0 first"
    acc_r, acc_dt = np.zeros(2), np.zeros(2)
    decisions = np.zeros(2, dtype=int)
    ret = {x: 0.0 for x in env.possible_agents}
    for _ in range(2000):
        deciding = [x for x in env.possible_agents if infos[x]["deciding"]]
        assert len(deciding) == 1, "one herder per step"
        actions = env.teacher_actions("sca")
        assert list(actions) == deciding
        t = raw.teacher_actions("sca")
        assert actions[deciding[0]] == int(t[env.possible_agents.index(deciding[0])])
        decisions[env.possible_agents.index(deciding[0])] += 1
        # The waiting herder's action is ignored: anything may be sent for it.
        obs, rew, terms, truncs, infos = env.step({**{x: 5 for x in env.possible_agents}, **actions})
        d = raw.step(t)
        acc_r += d["rewards"]
        acc_dt += d["dt_s"]
        done = any(terms.values()) or any(truncs.values())
        for i, x in enumerate(env.possible_agents):
            ret[x] += rew[x]
            if done or d["deciding"][i]:
                assert rew[x] == pytest.approx(acc_r[i], abs=1e-6) and infos[x]["dt_s"] == pytest.approx(acc_dt[i], abs=1e-5)
                acc_r[i] = acc_dt[i] = 0.0
            else:
                assert rew[x] == 0.0 and infos[x]["dt_s"] == 0.0
            if not done:
                assert infos[x]["deciding"] == bool(d["deciding"][i])
                assert np.array_equal(obs[x], d["obs"][i]) and np.array_equal(infos[x]["action_mask"], d["masks"][i])
        if done:
            break
    assert all(terms.values()) and env.agents == []
    assert all(np.array_equal(obs[x], d["final_obs"][i]) for i, x in enumerate(env.possible_agents))
    ep = d["episodes"][0]
    assert all(infos[x]["episode"] == ep for x in env.possible_agents) and ep["steps"] == decisions[0]
    # Every herder's rewards sum to the team's return.
    assert all(abs(r - ep["return"]) < 1e-4 for r in ret.values())
    assert decisions.min() >= 10
    with pytest.raises(ResetNeeded, match="after the episode ended.*call reset"):
        env.step({})
    obs, infos = env.reset(seed=11)
    with pytest.raises(ValueError, match="no action for herder_0"):
        env.step({"herder_1": 0})


def test_same_seed_same_episodes():
    def run(seed):
        env = EventHerdingParallelEnv(conditions=COND, seed=seed, time_limit_s=60.0)
        obs, infos = env.reset()
        out = []
        while env.agents:
            obs, rew, *_ = env.step(env.teacher_actions("sca"))
            out.append((obs["herder_0"].copy(), rew["herder_0"]))
        return out

    def same(a, b):
        return len(a) == len(b) and all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b))

    a = run(5)
    assert same(a, run(5)) and not same(a, run(6))


def test_the_event_envs_throughput_is_measured_in_decisions():
    from corral.train.throughput import main, measure_v2

    r = measure_v2("sp", 2, 0.2)
    # Self-play: one herder of each world decides per step.
    assert r["agents"] == 4 and r["layout"] == "v2" and r["simulated_s_per_wall_s"] > 0
    assert 0.8 * 2 * r["env_steps_per_s"] <= r["decisions_per_s"] <= 2 * r["env_steps_per_s"] + 1
    assert main(["--layout", "v2", "--mode", "hs", "--worlds", "2", "--seconds", "0.2"])["decisions_per_s"] > 0
