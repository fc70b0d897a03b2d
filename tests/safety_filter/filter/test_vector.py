"""The filter on the batched env: each robot as a single filtered env with the same seed."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import TimeLimit

import stepstone_gym
from safety_filter import CertificateMismatchError, FilterConfig, SafetyFilterWrapper
from safety_filter.filter.vector import FILTER_INFO, SafetyFilterVectorWrapper
from stepstone_gym.envs import RabbitStonesEnv, RabbitStonesVectorEnv

KWARGS = {"physics": "hybrid", "n_stones": 3}


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_each_robot_follows_its_single_filtered_env(mode):
    n, max_steps, ticks = 2, 250, 600  # episodes truncate: two restarts per robot
    vec = SafetyFilterVectorWrapper(RabbitStonesVectorEnv(
        n, max_episode_steps=max_steps, autoreset_mode=mode, **KWARGS))
    singles = [SafetyFilterWrapper(TimeLimit(RabbitStonesEnv(**KWARGS), max_steps))
               for _ in range(n)]
    obs, _ = vec.reset(seed=5)
    for k, env in enumerate(singles):
        np.testing.assert_array_equal(obs[k], env.reset(seed=5 + k)[0])
    rng = np.random.default_rng(0)
    ended = np.zeros(n, bool)
    restarts = 0
    for tick in range(ticks):
        actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        obs, rewards, terminated, truncated, info = vec.step(actions)
        for k, env in enumerate(singles):
            where = f"tick {tick}, robot {k}"
            if mode == AutoresetMode.NEXT_STEP and ended[k]:
                o, _ = env.reset()
                assert not info["_filter"][k], where
                ended[k] = False
                restarts += 1
            else:
                o, r, te, tr, single = env.step(actions[k])
                assert (rewards[k], terminated[k], truncated[k]) == (r, te, tr), where
                assert info["_filter"][k], where
                for key in set(FILTER_INFO) - {"solve_time_s"}:  # a wall time
                    np.testing.assert_array_equal(info["filter"][key][k],
                                                  single["filter"][key], err_msg=where)
                if mode == AutoresetMode.SAME_STEP and (te or tr):
                    o, _ = env.reset()
                    restarts += 1
                ended[k] = te or tr
            np.testing.assert_array_equal(obs[k], o, err_msg=where)
    assert restarts >= 2 * n


def test_refuses_other_envs_and_bad_actions():
    sync = gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=2, vectorization_mode="sync",
                              physics="hybrid")
    with pytest.raises(ValueError, match="batched RabbitStones"):
        SafetyFilterVectorWrapper(sync)
    with pytest.raises(ValueError, match="autoreset"):
        SafetyFilterVectorWrapper(RabbitStonesVectorEnv(
            2, autoreset_mode=AutoresetMode.DISABLED, **KWARGS))
    vec = SafetyFilterVectorWrapper(RabbitStonesVectorEnv(2, **KWARGS))
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 4)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(4))
    actions = np.zeros((2, 4))
    actions[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        vec.step(actions)


def test_refuses_an_env_its_certificate_does_not_cover_or_runs_it_uncertified():
    with pytest.raises(CertificateMismatchError, match="friction"):
        SafetyFilterVectorWrapper(RabbitStonesVectorEnv(2, friction=0.6, **KWARGS))
    vec = SafetyFilterVectorWrapper(RabbitStonesVectorEnv(2, friction=0.6, **KWARGS),
                                    FilterConfig(on_mismatch="uncertified"))
    vec.reset(seed=0)
    info = vec.step(np.zeros((2, 4)))[-1]["filter"]
    assert not info["certified"].any()
    assert all("friction 0.6" in reason for reason in info["uncertified_reason"])
