"""StoneTask's shared rules: drawless scenarios built once, the landing and reward kernels."""

import numpy as np
import pytest
from numba import njit

from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.task import (
    DRAWLESS_SCENARIOS,
    StoneTask,
    landing_terms,
    reward_terms,
)
from stepstone_gym.scenarios import SCENARIOS, make_stones


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_drawless_scenarios_are_exactly_those_that_draw_nothing(scenario):
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    make_stones(scenario, rng, 5, step_length=0.4)
    assert (rng.bit_generator.state == state) == (scenario in DRAWLESS_SCENARIOS)


@pytest.mark.parametrize("scenario", DRAWLESS_SCENARIOS)
def test_drawless_stones_are_built_once(scenario):
    task = StoneTask(EnvConfig(scenario=scenario, n_stones=4))
    first, second = (task.draw_episode(np.random.default_rng(seed)) for seed in (0, 1))
    assert first.stones is second.stones and len(first.stones) == 4
    assert first.payload_kg != second.payload_kg  # the payload is still drawn


def test_unbounded_static_stones_are_not_cached():
    task = StoneTask(EnvConfig(scenario="static", n_stones=None))
    rng = np.random.default_rng(0)
    assert task.draw_episode(rng).stones is not task.draw_episode(rng).stones


@pytest.mark.parametrize("landing, center", [(0.40, 0.41), (0.43, 0.40), (0.375, 0.40),
                                             (0.40, 0.40)])
def test_landing_and_reward_kernels_compile_to_the_same_bits(landing, center):
    task = StoneTask(EnvConfig())
    margin, missed, reward = task.landing(landing, center, 0.025)
    assert margin == min(landing - (center - 0.025), center + 0.025 - landing)
    assert missed == (margin < 0.0)
    assert njit(landing_terms)(landing, center, 0.025, 1.0) == (margin, missed, reward)
    python = task.rewards(0.0123, reward, True, 0.37, 1.0)
    compiled = njit(reward_terms)(np.array(task.reward_weights), 0.0123, reward, True, 0.37,
                                  1.0)
    assert compiled == python and python[2] == 0.0
