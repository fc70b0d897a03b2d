"""The HZD controller (nominal CLF-QP) on the hybrid model."""

import numpy as np
import pytest

from agents.gait_design.verify import start_state, step_summaries, walk
from agents.hzd import HZDConfig, HZDController
from stepstone_gym.gait import load_gait
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import RabbitModel


@pytest.fixture(scope="module")
def gait():
    return load_gait()


def test_walks_twenty_steps_and_converges(gait):
    model = RabbitModel()
    ctrl = HZDController(gait=gait)
    sim = HybridSimulator(model)
    sim.reset(*start_state(gait, model))
    res = walk(ctrl, sim, 20)
    tr = res.trajectory
    assert tr.failure is None and len(tr.steps) == 20
    last = [np.concatenate([e.q_minus[2:], e.qd_plus[2:]]) for e in tr.steps[-3:]]
    # Period-2 in leg-fixed coordinates (legs alternate): compare every other step.
    np.testing.assert_allclose(last[0], last[2], atol=1e-6)
    assert not res.qp_failed.any()
    summary = step_summaries(res)
    assert all(s.min_N_over_mg > 0.1 and s.max_F_over_N < 0.8 for s in summary)


def test_controller_honours_torque_limits(gait):
    model = RabbitModel()
    ctrl = HZDController(HZDConfig(u_max=20.0), gait=gait)
    sim = HybridSimulator(RabbitModel(payload_mass=5.0))
    sim.reset(*start_state(gait, model))
    res = walk(ctrl, sim, 3)
    assert len(res.trajectory.u) > 100
    assert np.abs(res.trajectory.u).max() <= 20.0 + 1e-6
