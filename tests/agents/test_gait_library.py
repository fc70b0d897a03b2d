"""The gait library: shipped gaits and bounds, rollout selection, the 15 kg experiment."""

import numpy as np
import pytest

from agents.experiments.reproduce import ReproduceSettings, reproduce
from agents.gait_design.verify import start_state
from agents.gait_library import GaitLibraryAgent
from safety_filter.rabbit.controller import HZDConfig, HZDController
from safety_filter.rabbit.library import (
    FAMILY_PLANNER,
    UNCERTIFIED_PENALTY,
    GaitLibrary,
    RolloutPlanner,
    family_library,
    nominal_misfit,
    plan_by_rollout,
    shipped_library,
)
from safety_filter.rabbit.rows import calibrate
from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import RabbitModel
from stepstone_gym.stones import StoneSequence, static_stones


@pytest.fixture(scope="module")
def library():
    return shipped_library()


def test_shipped_library_gaits_and_their_bounds(library):
    lengths = [e.gait.info["verification"]["step_length_m"] for e in library]
    assert lengths == pytest.approx([0.425, 0.380, 0.360], abs=2e-3)
    for e in library:
        assert e.uncertainty.payload_range == (0.0, 15.0)
        assert e.gait.info["verification"]["poincare_eig_max"] < 1.0


@pytest.mark.parametrize("index", [0, 1, 2])
def test_library_bounds_are_the_calibration_of_their_gait(library, index):
    """The shipped files are exactly `stepstone calibrate --gait` (default settings)."""
    entry = library[index]
    fresh = calibrate(gait=entry.gait)
    np.testing.assert_array_equal(entry.uncertainty.s_edges, fresh.s_edges)
    for shipped_bin, fresh_bin in zip(entry.uncertainty.bins, fresh.bins, strict=True):
        assert set(shipped_bin) == set(fresh_bin)
        for name, b in shipped_bin.items():
            for field in ("Delta1_lo", "Delta1_hi", "Delta2_lo", "Delta2_hi"):
                np.testing.assert_allclose(getattr(b, field), getattr(fresh_bin[name], field),
                                           rtol=1e-9, atol=1e-9, err_msg=f"{name} {field}")


def test_planner_keeps_the_shipped_gait_where_it_lands(library):
    """Stones at the gait's own step length: gait 0's first plan lands, nothing else
    is simulated."""
    config = HZDConfig(footstep=True, contact=True, robust=True)
    ctrls = [HZDController(config, gait=e.gait, uncertainty=e.uncertainty) for e in library]
    sims = []
    for mass in (0.0, 15.0):
        model = RabbitModel()
        model.set_payload(mass)
        sims.append(HybridSimulator(model))
    q, qd, stance, _ = start_state(library[0].gait, RabbitModel())
    stones = static_stones(3, 0.425)
    choice, score = plan_by_rollout([ctrls, ctrls], sims, stones, 0, q, qd, stance,
                                    RolloutPlanner(certified=False))
    assert choice == 0
    assert score[0, 0] > 0.0 and np.isnan(score[1:]).all() and np.isnan(score[0, 1:]).all()
    # Certified plans only: gait 0 is still kept (one of its plans lands without any
    # relaxed tick); a plan whose rollout relaxed a row scores below every clean one.
    choice, score = plan_by_rollout([ctrls, ctrls], sims, stones, 0, q, qd, stance,
                                    RolloutPlanner())
    assert choice == 0 and np.nanmax(score[0]) > 0.0 and np.isnan(score[1:]).all()
    ran = score[0][~np.isnan(score[0])]
    assert np.all((ran > 0.0) | (ran < 0.05 - UNCERTIFIED_PENALTY)), score


def test_concurrent_planning_makes_the_sequential_plans(library):
    """Threads over the planning models: the same choice and best score.

    Short stones make the shipped gait miss, so the search runs the other gaits' plans
    (and abandons some). Every rollout starts its QP cold: the plans are those of the
    sequential search whatever ran before (the second search reuses the controllers).
    """
    from safety_filter.rabbit.fastpath import CompiledHZDController
    from safety_filter.rabbit.library import rollout_pool

    config = HZDConfig.paper()
    sims = []
    for mass in (0.0, 15.0):
        model = RabbitModel()
        model.set_payload(mass)
        sims.append(HybridSimulator(model))
    per_model = [[CompiledHZDController(config, gait=e.gait, uncertainty=e.uncertainty)
                  for e in library] for _ in sims]
    q, qd, stance, _ = start_state(library[0].gait, RabbitModel())
    stones = static_stones(3, 0.36, 0.02)
    planner = RolloutPlanner()
    sequential = plan_by_rollout(per_model, sims, stones, 0, q, qd, stance, planner)
    assert sequential[0] != 0 and np.isfinite(sequential[1][1:]).any()
    with pytest.raises(ValueError, match="own controllers"):
        plan_by_rollout([per_model[0], per_model[0]], sims, stones, 0, q, qd, stance, planner,
                        rollout_pool())
    with pytest.raises(ValueError, match="one sequence per planning model"):
        plan_by_rollout(per_model[:1], sims, stones, 0, q, qd, stance, planner)
    concurrent = plan_by_rollout(per_model, sims, stones, 0, q, qd, stance, planner,
                                 rollout_pool())
    # The chosen plan's score to the bit (abandoned plans hold bounds below it).
    assert concurrent[0] == sequential[0]
    assert np.nanmax(concurrent[1]) == np.nanmax(sequential[1])
    np.testing.assert_array_equal(np.isnan(concurrent[1]), np.isnan(sequential[1]))


def test_candidates_are_the_gaits_whose_nominal_step_meets_each_window(library):
    """Stones at 0.36 m then 0.425 m: the short gait is nearest now, the shipped one after,
    and the search scores plans among those candidates only."""
    from stepstone_gym.stones import ConstantProfile

    stones = StoneSequence(steps=(ConstantProfile(0.36), ConstantProfile(0.425),
                                  ConstantProfile(0.425)), half_widths=(0.025,) * 3)
    gaits = [e.gait for e in library]
    misfit = nominal_misfit(gaits, stones, 0)
    assert np.argmin(misfit) == 2 and misfit[2] < 2e-3
    assert np.argmin(nominal_misfit(gaits, stones, 1)) == 0
    lib = GaitLibrary([replace_bounds(e) for e in library], planner=RolloutPlanner(candidates=1))
    q, qd, stance, _ = start_state(library[0].gait, RabbitModel())
    choice = lib.start_step(stones, q, qd, stance)
    score = lib.scores[-1]
    assert choice == 2
    assert np.isfinite(score[2, 0]) and np.isnan(np.delete(score.ravel(), 2 * 3)).all()
    with pytest.raises(ValueError, match="candidates"):
        RolloutPlanner(candidates=0)
    with pytest.raises(ValueError, match="verified gaits"):
        nominal_misfit([type(gaits[0])(alpha=gaits[0].alpha, theta_plus=gaits[0].theta_plus,
                                       theta_minus=gaits[0].theta_minus)], stones, 0)


def test_a_step_no_candidate_verifies_is_searched_again_over_more_entries(library):
    """A stone out of every gait's reach: the one-candidate search finds no verified
    plan, so the two nearest are searched before the step is declared unverified."""
    from stepstone_gym.stones import ConstantProfile

    stones = StoneSequence(steps=(ConstantProfile(0.80),) + (ConstantProfile(0.425),) * 2,
                           half_widths=(0.025,) * 3)
    lib = GaitLibrary([replace_bounds(e) for e in library],
                      planner=RolloutPlanner(candidates=1, widen=2))
    q, qd, stance, _ = start_state(library[0].gait, RabbitModel())
    lib.start_step(stones, q, qd, stance)
    tried = np.flatnonzero(~np.isnan(lib.scores[-1]).all(axis=1))
    assert len(tried) == 2 and lib.plan_verified is False
    with pytest.raises(ValueError, match="widen"):
        RolloutPlanner(candidates=3, widen=3)
    with pytest.raises(ValueError, match="widen"):
        RolloutPlanner(widen=3)


def replace_bounds(entry):
    """The entry with certified bounds (no calibration), as the default backup's."""
    return type(entry)(entry.gait, None)


def test_the_family_library_starts_on_the_shipped_gait_and_plans_few_candidates():
    entries = family_library()
    assert entries[0].gait.info == shipped_library(robust=False)[0].gait.info
    assert len(entries) > 10 and all(e.uncertainty is None for e in entries)
    assert FAMILY_PLANNER.candidates == 3 and FAMILY_PLANNER.widen == 6


def test_planner_settings_and_agent_arguments(library):
    with pytest.raises(ValueError):
        RolloutPlanner(horizon=0)
    with pytest.raises(ValueError):
        RolloutPlanner(payloads=(-1.0,))
    with pytest.raises(ValueError):
        GaitLibraryAgent([])
    with pytest.raises(ValueError):
        GaitLibraryAgent(library, HZDConfig(footstep=False))
    # The planner looks two stones past the target: a preview of one is too short.
    with pytest.raises(ValueError, match="must preview at least 2, got preview=1"):
        GaitLibraryAgent(library, preview=1)
    agent = GaitLibraryAgent(library)
    short = RabbitStonesEnv(physics="hybrid", preview=0).reset(seed=0)[0]
    with pytest.raises(ValueError, match="observations of 67 entries.*preview=2"):
        agent.predict(short)


def test_agent_plans_on_the_stones_the_observation_shows(library):
    """It rebuilds the environment's stones from the preview, step by step, exactly."""
    env = RabbitStonesEnv(physics="hybrid", scenario="random", n_stones=4,
                          payload_range=(0.0, 0.0), reset_noise_scale=0.0)
    agent = GaitLibraryAgent(library)
    obs, info = env.reset(seed=2)
    for _ in range(4000):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        if terminated or truncated:
            break
    k = len(agent.choices)
    assert k >= 2 and agent.stones.steps[:k] == env.stones.steps[:k]
    assert agent.stones == StoneSequence(steps=env.stones.steps[:len(agent.stones)],
                                         half_widths=env.stones.half_widths[:len(agent.stones)])


@pytest.mark.parametrize("payload", [0.0, 15.0])
def test_gait_library_carries_the_paper_load_over_the_paper_stones(payload):
    """The paper's experiment at 15 kg (and unloaded): ten landings, zero violations."""
    _, rep = reproduce(ReproduceSettings(controller="robust", payload_kg=payload))
    assert rep["steps_completed"] == 10 and rep["failure"] is None
    assert rep["landings_inside"] == 10
    assert rep["violations"] == {"normal_force": 0, "friction": 0, "torque": 0, "footstep": 0}
    assert len(rep["gait_choices"]) == 10 and rep["gait_choices"][0] == 0


def test_nominal_gait_library_fails_with_the_paper_load():
    """The paper's comparison holds with gait switching too: without the bounds the
    15 kg robot violates a constraint or falls short of the ten stones."""
    _, rep = reproduce(ReproduceSettings(controller="nominal", payload_kg=15.0))
    assert rep["violating_ticks"] > 0 or rep["failure"] is not None
    assert rep["steps_completed"] < 10


def test_plan_memo_keeps_the_last_plans_and_copies_them():
    from safety_filter.rabbit.library import PlanMemo

    memo = PlanMemo(size=2)
    scores = np.arange(9.0).reshape(3, 3)
    memo.put("a", 1, scores)
    scores[0, 0] = -5.0  # the memo holds its own copy
    choice, got = memo.get("a")
    assert choice == 1 and got[0, 0] == 0.0
    got[0, 0] = 7.0
    assert memo.get("a")[1][0, 0] == 0.0
    memo.put("b", 0, scores)
    memo.put("c", 2, scores)  # drops the oldest
    assert memo.get("a") is None and memo.get("c")[0] == 2
    assert (memo.hits, memo.misses) == (3, 1)
    with pytest.raises(ValueError, match="size"):
        PlanMemo(size=0)


def test_only_libraries_of_one_definition_share_plans(library):
    from safety_filter.rabbit.library import GaitLibrary

    a, b = GaitLibrary(library), GaitLibrary(shipped_library())
    assert a.share_plans(b) and a.memo is b.memo
    assert not GaitLibrary(library[:2]).share_plans(a)
    assert not GaitLibrary(library, planner=RolloutPlanner(horizon=2)).share_plans(a)


def test_a_library_residual_plans_each_step_once_with_the_filter(monkeypatch):
    """The training stack's base and the filter's backup share plans; same actions."""
    import agents.training.wrappers as wrappers
    from agents.training.config import TrainConfig
    from agents.training.sb3 import make_training_env

    config = TrainConfig(base="library", mode="residual", scenario="random")

    def actions(share):
        env = make_training_env(config, seed=0)
        rng = np.random.default_rng(0)
        out = [env.step(rng.uniform(-1.0, 1.0, 4))[4]["filter"]["action"] for _ in range(150)]
        while not hasattr(env, "filter"):
            env = env.env
        return np.array(out), env.filter.library.memo

    shared, memo = actions(True)
    assert memo is not None and memo.hits >= 3 and memo.hits == memo.misses
    monkeypatch.setattr(wrappers, "share_plans", lambda agent, env: False)
    alone, none = actions(False)
    assert none is None
    np.testing.assert_array_equal(shared, alone)


def test_the_default_library_agent_is_the_hzd_library_spec_and_walks():
    """``GaitLibraryAgent()``: the robust QP over the shipped gaits, as "hzd-library"."""
    from agents import make_agent
    from safety_filter.filter.wrapper import SafetyFilterWrapper

    agent = GaitLibraryAgent()
    assert agent.library.definition == make_agent("hzd-library").library.definition
    assert len(agent.entries) == 3 and all(e.uncertainty is None for e in agent.entries)
    assert agent.controller.config.robust and agent.controller.certified
    env = RabbitStonesEnv(physics="hybrid", scenario="random", payload_range=(0.0, 15.0))
    obs, info = env.reset(seed=5)
    landed = []
    for _ in range(2000):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        assert not (terminated or truncated), info["termination"]
        if info["touchdown"]:
            landed.append(info["landing_margin"])
        if len(landed) == 3:
            break
    assert len(landed) == 3 and min(landed) > 0.0  # three steps, each inside its window
    assert len(agent.choices) >= 3
    # The filter's default backup is the same library: the two share plans.
    backup = SafetyFilterWrapper(RabbitStonesEnv(physics="hybrid")).filter.library
    assert agent.library.share_plans(backup)


def test_a_default_library_agent_with_calibrated_bounds_loads_them():
    agent = GaitLibraryAgent(config=HZDConfig.paper(bounds="calibrated"))
    assert [e.uncertainty.to_dict() for e in agent.entries] == [
        e.uncertainty.to_dict() for e in shipped_library()]
    assert not agent.controller.certified


def test_every_plans_model_scores_bound_the_planners_search(library):
    """model_plan_scores scores every plan in full on every model: the planner's best plan
    scores their minimum over the models, and an abandoned plan's entry (an upper bound
    of its score) is never below it."""
    from safety_filter.rabbit.library import model_plan_scores

    stones = static_stones(4, 0.40)
    lib = GaitLibrary(library, concurrent=False)
    q, qd, stance, _ = start_state(library[0].gait, RabbitModel())
    lib.start_step(stones, q, qd, stance)
    S = model_plan_scores(lib.plan_controllers, lib.simulators, stones, 0, q, qd, stance,
                          lib.planner)
    assert S.shape == (len(lib.simulators), 3, 3)
    worst = S.min(axis=0)
    searched = lib.scores[-1]
    best = np.unravel_index(np.nanargmax(searched), searched.shape)
    assert worst[best] == pytest.approx(searched[best], abs=1e-9)
    done = ~np.isnan(searched)
    assert np.all(worst[done] <= searched[done] + 1e-9)
