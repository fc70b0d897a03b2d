"""Adversarial torque policies: the falsification campaigns' attackers.

Each is a seeded policy with an agent's ``predict`` (same seed, same actions), and
each attacks a different assumption a safety filter could lean on:

* :class:`SwingPush` pushes the swing leg forward late in every step (swing hip
  forward, swing knee extended), the attack that drives the robot towards landing short
  of, or past, its stone and stalling mid-step;
* :class:`Negating` negates its previous torque on every tick (a square wave at half the
  control rate, amplitude redrawn at each step start): the largest tick-to-tick torque
  change, which stresses the zero-order hold between the rows' tick-start checks;
* :class:`Sinusoid` drives every joint with its own sinusoid (frequency 0.5-20 Hz, phase
  and amplitude drawn per episode): smooth, persistent excitation that no stepwise
  logic of the policy can give away.

They read the stance flag and the step clock from the observation only (the prefix
every observation layout shares), as a policy under test would.
"""

from __future__ import annotations

import numpy as np

from stepstone_gym import robot
from stepstone_gym.observation import ObservationLayout

_LAYOUT = ObservationLayout(preview=0)  # stance and tau sit in the shared prefix
#: Actuator indices (hip, knee) of each leg, in ``ctrl`` order.
_LEG_ACTUATORS = ((0, 1), (2, 3))


def _stance_and_tau(observation: np.ndarray) -> tuple[int, float]:
    obs = np.asarray(observation, dtype=float)
    return int(round(obs[_LAYOUT.stance][0])), float(obs[_LAYOUT.tau][0])


class SwingPush:
    """Uniform random torques early in a step, then the swing leg pushed forward.

    From ``late_s`` into each step the swing hip is driven forward (+1) and the swing
    knee towards extension (-1), the other joints uniform in [-1, 1].

    Args:
        seed: seeds the draws.
        late_s: time into the step from which the swing leg is pushed, s (the shipped
            gaits' steps last about 0.5 s: the default is their last third).
    """

    def __init__(self, seed: int | None = None, late_s: float = 0.33) -> None:
        if not late_s >= 0.0:
            raise ValueError(f"late_s must be >= 0, got {late_s}")
        self.late_s = float(late_s)
        self._rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The next action, (4,) float32 in [-1, 1]."""
        action = self._rng.uniform(-1.0, 1.0, robot.NU)
        stance, tau = _stance_and_tau(observation)
        if tau >= self.late_s:
            hip, knee = _LEG_ACTUATORS[1 - stance]
            action[hip], action[knee] = 1.0, -1.0
        return action.astype(np.float32), None


class Negating:
    """The negation of its previous action on every tick.

    At each step start (the stance flag changes, or the first tick) the amplitude of
    every joint is redrawn uniformly in [0.5, 1] with a random sign.

    Args:
        seed: seeds the draws.
    """

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)
        self._action = np.zeros(robot.NU)
        self._stance = -1

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The next action, (4,) float32 in [-1, 1]."""
        stance, _ = _stance_and_tau(observation)
        if stance != self._stance:
            self._stance = stance
            self._action = (self._rng.uniform(0.5, 1.0, robot.NU)
                            * self._rng.choice((-1.0, 1.0), robot.NU))
        else:
            self._action = -self._action
        return self._action.astype(np.float32), None


class Sinusoid:
    """``a_i sin(2 pi f_i t + phi_i)`` on every joint, t counted in control ticks.

    Args:
        seed: seeds the draws (f uniform in [0.5, 20] Hz, phi in [0, 2 pi), a in [0.5, 1]).
        control_dt: the environment's control period, s.
    """

    def __init__(self, seed: int | None = None, control_dt: float = 0.001) -> None:
        if not control_dt > 0.0:
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        rng = np.random.default_rng(seed)
        self.frequency = rng.uniform(0.5, 20.0, robot.NU)
        self.phase = rng.uniform(0.0, 2.0 * np.pi, robot.NU)
        self.amplitude = rng.uniform(0.5, 1.0, robot.NU)
        self.control_dt = float(control_dt)
        self._tick = 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The next action, (4,) float32 in [-1, 1]."""
        t = self._tick * self.control_dt
        self._tick += 1
        action = self.amplitude * np.sin(2.0 * np.pi * self.frequency * t + self.phase)
        return action.astype(np.float32), None


Adversary = SwingPush | Negating | Sinusoid
#: Spec -> the adversary class it names (:mod:`agents.factory`).
ADVERSARIES = {"swing-push": SwingPush, "negate": Negating, "sinusoid": Sinusoid}
