"""Hybrid simulator: integration accuracy, touchdown location, failure detection."""

import numpy as np
import pytest

from agents.gait_design.verify import start_state, walk
from agents.hzd import HZDController
from stepstone_gym.gait import load_gait
from stepstone_gym.hybrid import Failure, HybridConfig, HybridSimulator
from stepstone_gym.model import RabbitModel


@pytest.fixture(scope="module")
def setup():
    gait = load_gait()
    return gait, RabbitModel(), HZDController(gait=gait)


def test_touchdown_located_on_the_ground(setup):
    gait, model, ctrl = setup
    sim = HybridSimulator(model)
    sim.reset(*start_state(gait, model))
    res = walk(ctrl, sim, 2)
    assert len(res.trajectory.steps) == 2
    for ev in res.trajectory.steps:
        feet = model.foot_positions(ev.q_minus)
        assert abs(feet[ev.new_stance, 1]) < 1e-7  # swing foot exactly at ground level
        assert ev.step_length > 0.3


def test_rk4_converges_with_substeps(setup):
    """One RK4 step per 1 ms tick agrees with 8 substeps over 0.2 s (accuracy)."""
    gait, model, ctrl = setup
    q, qd, stance, fx = start_state(gait, model)
    finals = []
    for n in (1, 8):
        cfg = HybridConfig(substeps=n, scuff_tolerance=1.0, friction_coefficient=1e6,
                           min_step_time=1.0)
        sim = HybridSimulator(model, cfg)
        sim.reset(q, qd, stance, fx)
        u = np.zeros(4)
        for _ in range(200):
            sim.step(u)
        finals.append(np.concatenate([sim.q, sim.qd]))
    np.testing.assert_allclose(finals[0], finals[1], atol=1e-6)


def test_failures_are_named(setup):
    gait, model, _ = setup
    q, qd, stance, fx = start_state(gait, model)
    sim = HybridSimulator(model)
    sim.reset(q, qd, stance, fx)
    ticks = 0
    while ticks < 3000:  # passive: the swing leg drops, its foot hits the ground
        r = sim.step(np.zeros(4))
        ticks += 1
        if r.failure:
            break
    # Deterministic: the unactuated swing foot strikes the ground mid-step (tick 175).
    assert r.failure is Failure.SCUFF and 100 < ticks < 300, (r.failure, ticks)
    with pytest.raises(RuntimeError):
        sim.step(np.zeros(4))
    # A large hip torque pair, then its reverse, yanks the stance foot off the ground.
    sim.reset(q, qd, stance, fx)
    assert sim.step(np.array([150.0, 150.0, -150.0, -150.0])).failure is None
    assert sim.step(np.array([-150.0, -150.0, 150.0, 150.0])).failure is Failure.LIFTOFF


def test_bad_inputs(setup):
    gait, model, _ = setup
    sim = HybridSimulator(model)
    with pytest.raises(ValueError):
        sim.reset(np.zeros(6), np.zeros(7), 0)
    sim.reset(*start_state(gait, model))
    with pytest.raises(ValueError):
        sim.step(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError):
        sim.step(np.zeros(3))
    with pytest.raises(ValueError):
        HybridConfig(dt=0.0)
