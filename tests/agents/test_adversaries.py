"""The adversarial policies: seeded, in range, and attacking what they name."""

import numpy as np
import pytest

from agents.adversaries import ADVERSARIES, Negating, Sinusoid, SwingPush
from agents.factory import check_agent_spec, make_agent
from stepstone_gym.observation import ObservationLayout

LAYOUT = ObservationLayout()


def _obs(stance: int, tau: float) -> np.ndarray:
    obs = np.zeros(LAYOUT.size)
    obs[LAYOUT.stance] = stance
    obs[LAYOUT.tau] = tau
    return obs


@pytest.mark.parametrize("spec", sorted(ADVERSARIES))
def test_same_seed_same_actions_and_in_range(spec):
    check_agent_spec(spec)
    runs = []
    for _ in range(2):
        agent = make_agent(spec, seed=5)
        runs.append(np.array([agent.predict(_obs(k // 300 % 2, (k % 300) * 1e-3))[0]
                              for k in range(900)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].dtype == np.float32 and np.all(np.abs(runs[0]) <= 1.0)
    other = make_agent(spec, seed=6)
    assert not np.array_equal(other.predict(_obs(0, 0.0))[0], runs[0][0])


@pytest.mark.parametrize("stance", [0, 1])
def test_swing_push_drives_the_swing_leg_forward_late_in_the_step(stance):
    agent = SwingPush(seed=0, late_s=0.3)
    early = np.array([agent.predict(_obs(stance, 0.1))[0] for _ in range(50)])
    late = np.array([agent.predict(_obs(stance, 0.35))[0] for _ in range(50)])
    hip, knee = (2, 3) if stance == 0 else (0, 1)  # ctrl order: left hip, knee, right ...
    assert np.all(late[:, hip] == 1.0) and np.all(late[:, knee] == -1.0)
    assert np.std(early[:, hip]) > 0.2  # random before
    st_hip = 0 if stance == 0 else 2
    assert np.std(late[:, st_hip]) > 0.2  # the stance joints stay random


def test_negating_alternates_and_redraws_at_each_step():
    agent = Negating(seed=1)
    a0 = agent.predict(_obs(0, 0.0))[0]
    a1 = agent.predict(_obs(0, 0.001))[0]
    np.testing.assert_array_equal(a1, -a0)
    assert np.all(np.abs(a0) >= 0.5)
    b0 = agent.predict(_obs(1, 0.0))[0]  # a new step: a new amplitude
    assert not np.array_equal(np.abs(b0), np.abs(a0))


def test_sinusoid_follows_its_frequencies():
    agent = Sinusoid(seed=2, control_dt=0.001)
    actions = np.array([agent.predict(_obs(0, 0.0))[0] for _ in range(2000)])
    t = np.arange(2000) * 1e-3
    expected = agent.amplitude * np.sin(2 * np.pi * np.outer(t, agent.frequency) + agent.phase)
    np.testing.assert_allclose(actions, expected, atol=1e-6)


def test_bad_arguments():
    with pytest.raises(ValueError, match="late_s"):
        SwingPush(late_s=-1.0)
    with pytest.raises(ValueError, match="control_dt"):
        Sinusoid(control_dt=0.0)
