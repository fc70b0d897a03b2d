"""The gait library: shipped gaits and bounds, rollout selection, the 15 kg experiment."""

import numpy as np
import pytest

from agents.experiments.reproduce import ReproduceSettings, reproduce
from agents.gait_design.verify import start_state
from agents.gait_library import GaitLibraryAgent
from safety_filter.controller import HZDConfig, HZDController
from safety_filter.library import (
    UNCERTIFIED_PENALTY,
    RolloutPlanner,
    plan_by_rollout,
    shipped_library,
)
from safety_filter.rabbit import calibrate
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
    choice, score = plan_by_rollout(ctrls, sims, stones, 0, q, qd, stance,
                                    RolloutPlanner(certified=False))
    assert choice == 0
    assert score[0, 0] > 0.0 and np.isnan(score[1:]).all() and np.isnan(score[0, 1:]).all()
    # Certified plans only: gait 0 is still kept (one of its plans lands without any
    # relaxed tick); a plan whose rollout relaxed a row scores below every clean one.
    choice, score = plan_by_rollout(ctrls, sims, stones, 0, q, qd, stance, RolloutPlanner())
    assert choice == 0 and np.nanmax(score[0]) > 0.0 and np.isnan(score[1:]).all()
    ran = score[0][~np.isnan(score[0])]
    assert np.all((ran > 0.0) | (ran < 0.05 - UNCERTIFIED_PENALTY)), score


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
