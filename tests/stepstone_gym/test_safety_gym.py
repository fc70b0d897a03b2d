"""The Safety-Gymnasium adapter: its 6-tuple against the environment's own step."""

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from stepstone_gym.envs.safety_gym import SafetyGymnasiumAdapter, make_safe


def _pair(**kwargs):
    """The adapter and a plain environment of the same arguments."""
    return (make_safe(stepstone_gym.ENV_ID, physics="hybrid", **kwargs),
            gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid", **kwargs))


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_six_tuple_matches_the_environment(weight):
    safe, plain = _pair(constraint_cost_weight=weight)
    obs, info = safe.reset(seed=4)
    obs_p, info_p = plain.reset(seed=4)
    np.testing.assert_array_equal(obs, obs_p)
    assert info.keys() == info_p.keys()
    rng = np.random.default_rng(0)
    costs = 0.0
    for _ in range(300):
        # Out-of-range torques: the torque row is violated, so the cost is non-zero.
        action = rng.uniform(-1.3, 1.3, 4)
        out = safe.step(action)
        obs_p, reward_p, terminated_p, truncated_p, info_p = plain.step(action)
        assert len(out) == 6
        obs, reward, cost, terminated, truncated, info = out
        assert isinstance(reward, float) and isinstance(cost, float)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        np.testing.assert_array_equal(obs, obs_p)
        assert (terminated, truncated) == (terminated_p, truncated_p)
        assert cost == info_p["cost"] >= 0.0 and info["cost_breakdown"] == info_p["cost_breakdown"]
        # Safety-Gymnasium's reward excludes the cost, whatever the weight.
        assert reward == pytest.approx(reward_p + weight * cost, abs=1e-15)
        assert reward == pytest.approx(sum(info[k] for k in (
            "reward_forward", "reward_landing", "reward_alive", "reward_torque")), abs=1e-12)
        costs += cost
        if terminated or truncated:
            break
    assert costs > 0.0


def test_the_reward_is_the_same_whatever_the_cost_weight():
    rewards = []
    for weight in (0.0, 2.0):
        safe, _ = _pair(constraint_cost_weight=weight)
        safe.reset(seed=1)
        steps = []
        for _ in range(20):
            _, reward, cost, terminated, truncated, _ = safe.step(np.array([1.05, 0.0, 0.0, 0.0]))
            steps.append((reward, cost))
            if terminated or truncated:
                break
        rewards.append(steps)
    assert len(rewards[0]) == len(rewards[1]) == 20
    assert np.allclose(rewards[0], rewards[1], rtol=0.0, atol=1e-12)
    assert all(cost == 1.0 for _, cost in rewards[0])


def test_make_safe_wraps_an_environment_and_refuses_stray_arguments():
    env = gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid")
    safe = make_safe(env)
    assert isinstance(safe, SafetyGymnasiumAdapter) and safe.env is env
    assert safe.observation_space == env.observation_space
    with pytest.raises(ValueError, match="only with an environment id"):
        make_safe(env, physics="hybrid")
