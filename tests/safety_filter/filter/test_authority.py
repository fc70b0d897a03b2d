"""The filter's authority strategies (safety_filter.filter.authority): one interface."""

import math
from dataclasses import dataclass, replace

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from safety_filter import PAPER_BACKUP, FilterConfig, RabbitSafetyFilter, SafetyFilterWrapper
from safety_filter.filter.authority import (
    Authority,
    AuthorityConfig,
    Pointwise,
    PointwiseConfig,
    Predictive,
    PredictiveConfig,
    Tube,
    TubeConfig,
)


def make_env():
    return gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid", scenario="paper",
                          disable_env_checker=True)


def _episode(flt, env, seed, ticks):
    """The safe actions of ``ticks`` filtered ticks of seeded random torques."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    flt.reset(env.unwrapped.stones)
    actions = []
    for _ in range(ticks):
        res = flt.filter(obs, rng.uniform(-1.0, 1.0, 4))
        actions.append(res.action)
        obs, _, terminated, truncated, _ = env.step(res.action)
        if terminated or truncated:
            break
    return np.array(actions)


def _state(authority):
    """A strategy's own attributes (the filter it decides for left out)."""
    return {k: v for k, v in vars(authority).items() if k != "filter"}


@pytest.mark.parametrize(("rule", "strategy", "ticks"), [
    (PointwiseConfig(), Pointwise, 300), (TubeConfig(), Tube, 300),
    (PredictiveConfig(), Predictive, 200),
], ids=["pointwise", "tube", "predictive"])
def test_reset_makes_a_second_episode_a_fresh_filters(rule, strategy, ticks):
    """After an episode, reset() returns the strategy's state to a new one's, and the next
    episode's actions are a fresh filter's, bit for bit."""
    config = FilterConfig(authority=rule)
    env = make_env()
    used = RabbitSafetyFilter(config, layout=env.unwrapped.layout)
    assert isinstance(used.authority, strategy)
    _episode(used, env, 1, ticks)
    fresh = RabbitSafetyFilter(config, layout=env.unwrapped.layout)
    used.authority.reset()
    for (key, a), (key_f, b) in zip(_state(used.authority).items(),
                                    _state(fresh.authority).items(), strict=True):
        assert key == key_f
        if isinstance(a, (np.ndarray, float, int)):
            np.testing.assert_array_equal(a, b, err_msg=key)
    after = _episode(used, env, 2, ticks)
    np.testing.assert_array_equal(after, _episode(fresh, env, 2, ticks))


class AlwaysBackup(Authority):
    """A strategy from outside the package: the backup's torque on every tick."""

    def __init__(self, flt):
        super().__init__(flt)
        self.resets = 0

    def reset(self):
        self.resets += 1

    def decide(self, d, u_des_nm, start):
        backup = self.filter.library.controller.control(d.q, d.qd, d.stance, d.window)
        return self._result(backup.qp, backup.u, u_des_nm, "backup", backup.barriers,
                            backup.V, start)


@dataclass(frozen=True)
class AlwaysBackupConfig(AuthorityConfig):
    def strategy(self, flt):
        return AlwaysBackup(flt)


def test_a_strategy_from_outside_plugs_in_through_the_interface():
    env = SafetyFilterWrapper(make_env(), FilterConfig(authority=AlwaysBackupConfig()))
    flt = env.filter
    assert isinstance(flt.authority, AlwaysBackup)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    assert flt.authority.resets == 1
    for _ in range(200):
        d = flt.layout.decode(obs)  # the tick's state, before the step
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 4))
        res = env.last_result
        u_b = flt.library.controller.control(d.q, d.qd, d.stance, d.window).u
        np.testing.assert_allclose(res.u, u_b, rtol=0.0, atol=1e-9)
        assert res.fallback_used == "backup" and info["filter"]["intervened"]
        if terminated or truncated:
            break


@pytest.mark.parametrize(("rule", "kwargs"), [
    (PointwiseConfig, {"stability": "hard"}), (PointwiseConfig, {"clf_penalty": math.inf}),
    (PointwiseConfig, {"infeasible_policy": "ignore"}),
    (TubeConfig, {"level": 0.0}), (TubeConfig, {"torque": -1.0}),
    (TubeConfig, {"level": math.nan}), (TubeConfig, {"torque": True}),
    (PredictiveConfig, {"verify_ticks": 0}), (PredictiveConfig, {"verify_ticks": True}),
    (PredictiveConfig, {"verify_stones": 0}), (PredictiveConfig, {"verify_stones": 1.5}),
    (PredictiveConfig, {"accept": "always"}), (PredictiveConfig, {"hold": "torque"}),
    (PredictiveConfig, {"hold_tol": 0.0}),
])
def test_configs_refuse_bad_values_in_one_line(rule, kwargs):
    with pytest.raises(ValueError) as err:
        rule(**kwargs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kwargs", [
    {"authority": TubeConfig(), "backup": replace(PAPER_BACKUP, footstep=False)},
    {"authority": PredictiveConfig(), "compiled": False},
    {"authority": PredictiveConfig(), "fallback": "passthrough"},
    {"authority": "always"}, {"authority": TubeConfig}, {"authority": None},
])
def test_the_filter_config_refuses_what_a_strategy_cannot_run(kwargs):
    with pytest.raises(ValueError) as err:
        FilterConfig(**kwargs)
    assert "\n" not in str(err.value)


def test_a_strategy_is_picked_by_name_for_its_defaults():
    assert FilterConfig().authority == TubeConfig()
    for name, rule in (("pointwise", PointwiseConfig()), ("tube", TubeConfig()),
                       ("predictive", PredictiveConfig())):
        assert FilterConfig(authority=name).authority == rule
    rule = PredictiveConfig(accept="lands", verify_stones=2)
    assert FilterConfig(authority=rule).authority is rule
