"""The gait library's feasibility tag: the search, and the FeasibilityTag wrapper."""

import numpy as np
import pytest

from agents.envs import make_env
from safety_filter.rabbit.feasibility import (
    FeasibilityChecker,
    FeasibilityConfig,
    FeasibilityTag,
    feasibility_checker,
)
from safety_filter.rabbit.library import nominal_misfit
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.task import START_STANCE, StoneTask
from stepstone_gym.stones import ConstantProfile, StoneSequence, paper_stones

IMPOSSIBLE_AT = 3  # the stone placed 0.8 m ahead, twice the robot's step


@pytest.fixture(scope="module")
def checker():
    return FeasibilityChecker()


@pytest.fixture(scope="module")
def start():
    task = StoneTask(EnvConfig(physics="hybrid"))
    return task.q0, task.qd0, START_STANCE


def _impossible(n: int = 6) -> StoneSequence:
    steps = [ConstantProfile(0.425)] * n
    steps[IMPOSSIBLE_AT] = ConstantProfile(0.8)
    return StoneSequence(steps=tuple(steps), half_widths=(0.025,) * n)


def test_the_paper_stones_are_feasible_for_the_library_at_0_and_15_kg(checker, start):
    assert [sim.model.payload_mass for sim in checker.library.simulators] == [0.0, 15.0]
    result = checker.check(paper_stones(), *start)
    assert result.feasible and result.reached == 10 and len(result.plan) == 10
    assert result.margin >= 0.0
    assert set(result.plan) != {0}  # the shipped gait alone does not carry 15 kg there


def test_a_stone_twice_the_step_away_is_infeasible(checker, start):
    stones = _impossible()
    result = checker.check(stones, *start)
    assert not result.feasible
    assert result.reached == IMPOSSIBLE_AT  # every stone before it was landed
    gaits, models, width = 3, 2, checker.settings.width
    assert result.rollouts <= len(stones) * width * gaits * models


def test_the_plan_found_lands_every_stone_on_both_models(checker, start):
    """Replaying the returned plan with the library's rollouts lands each stone."""
    from safety_filter.rabbit.library import step_rollout

    stones = paper_stones()
    plan = checker.check(stones, *start).plan
    rollout = step_rollout(checker.library.controllers)
    for sim in checker.library.simulators:
        q, qd, stance = start
        sim.reset(q, sim.model.impact(q, qd, stance).qd_plus, stance)
        for step, gait in enumerate(plan):
            margin = rollout(checker.library.controllers[gait], sim, stones, step,
                             checker.planner)
            assert margin >= 0.0, (sim.model.payload_mass, step)
            sim.reset(sim.q.copy(), sim.qd.copy(), sim.stance)


def test_a_smaller_budget_costs_fewer_rollouts(start):
    narrow = FeasibilityChecker(settings=FeasibilityConfig(width=1))
    stones = _impossible()
    assert narrow.check(stones, *start).rollouts <= len(stones) * 1 * 3 * 2


def test_the_family_tag_searches_the_members_nearest_each_window(start):
    """Stones walking over 0.30-0.55 m: the shipped three gaits (0.36-0.425 m) cannot
    land them all, the family's members nearest each window do, and the search tried
    no member farther than the six nearest."""
    lengths = (0.30, 0.36, 0.42, 0.48, 0.55, 0.55)
    stones = StoneSequence(steps=tuple(ConstantProfile(x) for x in lengths),
                           half_widths=(0.025,) * len(lengths))
    family = feasibility_checker("family")
    assert family.settings.candidates == 6 and len(family.library.entries) > 10
    result = family.check(stones, *start)
    assert result.feasible and result.margin >= 0.0
    gaits = [e.gait for e in family.library.entries]
    for step, member in enumerate(result.plan):
        nearest = np.argsort(nominal_misfit(gaits, stones, step), kind="stable")[:6]
        assert member in nearest, (step, member)
    assert not feasibility_checker("library").check(stones, *start).feasible
    with pytest.raises(ValueError, match="gaits"):
        feasibility_checker("three")


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"width": 0}, "width must be >= 1"),
    ({"candidates": 0}, "candidates must be >= 1"),
    ({"max_step_time": 0.0}, "max_step_time must be > 0"),
    ({"certified": 1}, "certified must be a bool"),
    ({"payloads": ()}, "payloads must not be empty"),
    ({"payloads": (0.0, -1.0)}, r"payloads\[1\] must be >= 0"),
])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeasibilityConfig(**kwargs)


def _zero_step(env):
    return env.step(np.zeros(4, dtype=np.float32))


def test_the_tag_is_in_the_reset_and_step_infos(checker):
    env = FeasibilityTag(make_env("hybrid", scenario="paper", n_stones=3), checker=checker)
    _, info = env.reset(seed=0)
    assert info["feasible"] is True and info["feasibility_draws"] == 1
    assert info["feasibility"]["reached"] == 3 and info["feasibility_seconds"] > 0.0
    *_, info = _zero_step(env)
    assert info["feasible"] is True


def test_the_tag_says_false_without_rejecting(checker):
    env = FeasibilityTag(make_env("hybrid", stones=_impossible()), checker=checker)
    _, info = env.reset(seed=0)
    assert info["feasible"] is False and info["feasibility_draws"] == 1
    *_, info = _zero_step(env)
    assert info["feasible"] is False


def test_rejection_gives_up_after_max_draws(checker):
    env = FeasibilityTag(make_env("hybrid", stones=_impossible()), reject_infeasible=True,
                         max_draws=2, checker=checker)
    with pytest.raises(RuntimeError, match="no feasible stone sequence in 2 draws"):
        env.reset(seed=0)


# Seed 3 of random-hard: its first draw is infeasible, its second feasible (measured).
HARD_SEED = 3


def test_rejection_redraws_deterministically(checker):
    def episode(reject: bool):
        env = FeasibilityTag(make_env("hybrid", scenario="random", difficulty="hard"),
                             reject_infeasible=reject, checker=checker)
        _, info = env.reset(seed=HARD_SEED)
        return env.unwrapped.stones, info

    tagged, tag_info = episode(reject=False)
    first, info = episode(reject=True)
    again, info_again = episode(reject=True)
    assert not tag_info["feasible"]
    assert info["feasible"] and info["feasibility_draws"] == 2
    assert first == again and info_again["feasibility_draws"] == 2
    assert first != tagged


def test_make_env_wires_the_tag_and_checks_its_setting():
    env = make_env("hybrid", scenario="static", n_stones=2, feasibility="reject")
    assert isinstance(env, FeasibilityTag) and env.reject_infeasible
    with pytest.raises(ValueError, match="feasibility must be one of"):
        make_env("hybrid", feasibility="maybe")
    with pytest.raises(ValueError, match="max_draws must be >= 1"):
        FeasibilityTag(env.env, max_draws=0)
