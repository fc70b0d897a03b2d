"""The rules of ``RabbitStones-v1`` that do not depend on the physics or on batching.

:class:`StoneTask` holds what :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`
and the batched :class:`~stepstone_gym.envs.vector.RabbitStonesVectorEnv` share, so
that both draw, score and start their episodes by the same code (their meaning is in
the environment's docstring):

* the starting state (the gait's post-impact fixed point), the observation layout and
  the stone preview of a step (:meth:`StoneTask.preview`);
* the episode draw from the environment's generator, in this order: payload mass,
  payload offset, stones (:meth:`StoneTask.draw_episode`), then the reset noise
  (:meth:`StoneTask.noisy_starts`, for one robot or a batch);
  an unbounded stone sequence grows from the same generator
  (:meth:`StoneTask.extended`) whenever the preview would reach past its end
  (:meth:`StoneTask.needs_more`);
* the landing check at a touchdown (:meth:`StoneTask.landing`) and the five reward
  terms (:meth:`StoneTask.rewards`, for one robot or a batch alike).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from gymnasium import spaces
from numba import njit

from stepstone_gym import planar, robot
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.observation import JOINT_QPOS, ObservationLayout
from stepstone_gym.robot import Leg
from stepstone_gym.scenarios import make_stones
from stepstone_gym.stones import StoneSequence

START_STONE_HALF_WIDTH = 0.025  # m, the (drawn) stone the robot starts on
STONE_CHUNK = 16  # an unbounded stone sequence grows by this many stones at a time
START_STANCE = Leg.LEFT
# The five angles that reset noise perturbs: torso pitch and the four joints (contiguous
# in qpos).
_NOISY_QPOS = (robot.PITCH, *JOINT_QPOS)
_FIRST_NOISY, _N_NOISY = robot.PITCH, len(_NOISY_QPOS)
assert _NOISY_QPOS == tuple(range(_FIRST_NOISY, _FIRST_NOISY + _N_NOISY))
_START = int(START_STANCE)  # for the compiled settle_starts
MAX_RESET_DRAWS = 1000
#: The scenarios whose stones :func:`~stepstone_gym.scenarios.make_stones` draws nothing
#: for: the same sequence every episode, built (and validated) once, not at each reset.
DRAWLESS_SCENARIOS = ("paper", "static")
#: The weights of the reward terms that scale a quantity (``reward_landing`` comes
#: weighted from the landing check), in the order :func:`reward_terms` reads them.
REWARD_WEIGHTS = ("forward_reward_weight", "alive_reward_weight", "torque_cost_weight",
                  "constraint_cost_weight")
# Lowest accepted start height of the swing foot, m: without noise it is on the ground
# up to rounding.
START_CLEARANCE = -1e-9


Array = float | np.ndarray
"""A float for one robot, an (n,) array for a batch."""


class Episode(NamedTuple):
    """The draws that define an episode, besides the reset noise.

    Attributes:
        payload_kg: payload mass, kg.
        payload_offset_m: payload x offset in the torso frame, m.
        stones: the stone sequence.
    """

    payload_kg: float
    payload_offset_m: float
    stones: StoneSequence


class StoneTask:
    """Starting state, episode draws, landing check and rewards of one configuration.

    Args:
        config: the environment's validated arguments.

    Attributes:
        config: the arguments.
        gait: the gait whose post-impact fixed point starts each episode.
        nominal: the payload-free model (reset pinning).
        q0, qd0: the fixed point, left leg in stance, foot at x = 0, (7,) each.
        gait_step_length: the gait's step length at impact, m.
        theta_plus, inv_dtheta: phase ``s = (theta - theta_plus) * inv_dtheta``.
        phase_rows: ``theta = phase_rows[stance] @ q``, (2, 7).
        layout: the observation layout.
        step_duration: the gait's nominal step duration, s: the tau at which the
            observation previews the next stones' windows (with a preview).
        observation_space, action_space: one robot's spaces.
        weights: reward weight name -> value, in the order of the reward terms.
        reward_weights: the weights :func:`reward_terms` reads, four floats in the
            order of :data:`REWARD_WEIGHTS`.
        unbounded: the stone sequence grows without end.
    """

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.gait: Gait = config.gait if config.gait is not None else load_gait()
        self.nominal = RabbitModel()
        self.q0, self.qd0, self.gait_step_length = post_impact_fixed_point(self.gait,
                                                                           self.nominal)
        self.theta_plus = self.gait.theta_plus
        self.inv_dtheta = 1.0 / self.gait.dtheta
        self.phase_rows = np.array([robot.phase_row(leg) for leg in Leg])
        self.layout = ObservationLayout(config.observe_payload, config.payload_range,
                                        config.preview)
        self.step_duration = nominal_step_duration(self.gait) if config.preview else math.nan
        self.observation_space = spaces.Box(self.layout.low, self.layout.high,
                                            dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (robot.NU,), dtype=np.float32)
        self.weights = config.weights
        self.reward_weights = tuple(float(self.weights[name]) for name in REWARD_WEIGHTS)
        self.unbounded = config.unbounded
        self._fixed = config.stones
        if self._fixed is not None:  # a profile too long for the preview fails here
            for index in range(len(self._fixed)):
                self.preview(self._fixed, index)

    # ------------------------------------------------------------------ draws
    def draw_episode(self, rng: np.random.Generator) -> Episode:
        """Payload mass, payload offset and stones, drawn from ``rng`` in that order."""
        payload_kg = float(rng.uniform(*self.config.payload_range))
        payload_offset_m = float(rng.uniform(*self.config.payload_offset_range))
        return Episode(payload_kg, payload_offset_m, self._draw_stones(rng, first=True))

    def extended(self, rng: np.random.Generator, stones: StoneSequence) -> StoneSequence:
        """An unbounded sequence with :data:`STONE_CHUNK` more stones drawn from ``rng``."""
        more = self._draw_stones(rng, first=False)
        return StoneSequence(steps=stones.steps + more.steps,
                             half_widths=stones.half_widths + more.half_widths)

    def _draw_stones(self, rng: np.random.Generator, first: bool) -> StoneSequence:
        """The first stones of an episode, or the next chunk of an unbounded one."""
        if self._fixed is not None:  # given stones are never unbounded: first only
            return self._fixed
        config = self.config
        n = config.n_stones if first and not self.unbounded else STONE_CHUNK
        stones = make_stones(config.scenario, rng, n, step_length=self.gait_step_length,
                             difficulty=config.difficulty,
                             random_config=config.random_stone_config)
        if not self.unbounded and config.scenario in DRAWLESS_SCENARIOS:
            self._fixed = stones  # drawn from nothing: every episode's, built once
        return stones

    def needs_more(self, stones: StoneSequence, step_index: int) -> bool:
        """Whether an unbounded sequence must grow before stone ``step_index`` is observed.

        It grows while the target stone or a previewed one lies past its end.
        """
        return self.unbounded and step_index + self.config.preview >= len(stones)

    def preview(self, stones: StoneSequence, step_index: int) -> np.ndarray:
        """The observation's preview block during step ``step_index`` (constant in the step).

        The target stone is ``min(step_index, len(stones) - 1)`` (the last one after
        the goal), previewed with the next ones by :meth:`ObservationLayout.preview_entries`
        at the gait's nominal step duration.

        Raises:
            ValueError: if a previewed profile is too long for the preview.
        """
        return self.layout.preview_entries(stones, min(step_index, len(stones) - 1),
                                           self.step_duration)

    def noisy_starts(self, rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        """The fixed point plus reset noise, one start per generator, pinned.

        Each generator draws uniform noise in ``[-reset_noise_scale,
        reset_noise_scale]`` on the torso pitch and the four joint angles, then on their
        rates (rad, rad/s), until the pinned start keeps the swing foot at or above the
        ground (:func:`settle_starts`).

        Returns:
            q, qd, (len(rngs), 7) each, on the start stance with its foot at x = 0.

        Raises:
            RuntimeError: if a generator needs more than :data:`MAX_RESET_DRAWS` draws.
        """
        n, scale = len(rngs), self.config.reset_noise_scale
        q, qd = np.empty((n, robot.NQ)), np.empty((n, robot.NQ))
        noise = np.empty((n, 2 * _N_NOISY))
        todo = np.ones(n, bool)
        ip, fp = self.nominal.packed
        for _ in range(MAX_RESET_DRAWS):
            for i in np.flatnonzero(todo):
                # The angles' noise, then the rates': one call draws both in that order.
                noise[i] = rngs[i].uniform(-scale, scale, 2 * _N_NOISY)
            todo &= ~settle_starts(self.q0, self.qd0, noise, todo, q, qd, ip, fp)
            if not todo.any():
                return q, qd
        raise RuntimeError(f"no reset noise in {MAX_RESET_DRAWS} draws kept the swing foot "
                           "above the ground: lower reset_noise_scale")

    # ------------------------------------------------------------------ scoring
    def landing(self, landing: float, center: float, half_width: float
                ) -> tuple[float, bool, float]:
        """The landing check of a touchdown at ``landing`` on a window ``center +/- half_width``.

        Returns:
            The margin (min distance to a window edge, m, negative outside), whether
            the landing missed the window, and ``reward_landing``.
        """
        return landing_terms(landing, center, half_width, self.weights["landing_reward_weight"])

    def rewards(self, dx: Array, landing_reward: Array, terminated: bool | np.ndarray,
                action_sq: Array, cost: Array) -> tuple[Array, Array, Array, Array, Array]:
        """The five reward terms (their sum is the reward), for floats or (n,) arrays.

        Args:
            dx: hip x after minus before the tick, m.
            landing_reward: ``reward_landing`` (0 without a touchdown).
            terminated: the tick ends the episode in a failure (bool; reaching the goal
                is no failure and keeps ``reward_alive``).
            action_sq: squared norm of the clipped action.
            cost: the tick's constraint cost (0 or 1).

        Returns:
            ``(reward_forward, reward_landing, reward_alive, reward_torque,
            reward_constraint)``.
        """
        return reward_terms(self.reward_weights, dx, landing_reward, terminated, action_sq, cost)


# The landing check and the reward terms as plain functions of numbers: the single
# environment calls them through StoneTask, the batched one compiles them (numba), so
# both score by the same source.
def landing_terms(landing: float, center: float, half_width: float, weight: float
                  ) -> tuple[float, bool, float]:
    """:meth:`StoneTask.landing` with its weight given: ``(margin, missed, reward_landing)``.

    Args:
        landing: landing position (swing minus stance foot x at impact), m.
        center: the window's centre at the touchdown, m.
        half_width: its half width, m.
        weight: ``landing_reward_weight``.
    """
    left, right = landing - (center - half_width), center + half_width - landing
    margin = right if right < left else left  # min(left, right), as Python's min picks
    reward = weight * (1.0 - abs(landing - center) / half_width)
    return margin, margin < 0.0, reward


def reward_terms(weights: tuple[float, float, float, float], dx: Array, landing_reward: Array,
                 terminated: bool | np.ndarray, action_sq: Array, cost: Array
                 ) -> tuple[Array, Array, Array, Array, Array]:
    """:meth:`StoneTask.rewards` with the weights given, for floats or (n,) arrays.

    Args:
        weights: the weights of :data:`REWARD_WEIGHTS`, in that order
            (:attr:`StoneTask.reward_weights`, or those four numbers as a (4,) array).
        dx: hip x after minus before the tick, m.
        landing_reward: ``reward_landing`` (0 without a touchdown).
        terminated: the tick ends the episode in a failure.
        action_sq: squared norm of the clipped action.
        cost: the tick's constraint cost (0 or 1).
    """
    return (
        weights[0] * dx,
        landing_reward,
        # w * 1 or w * 0, exactly: the one expression for a bool and a bool array.
        weights[1] * (1.0 - terminated),
        -weights[2] * action_sq,
        -weights[3] * cost,
    )


def nominal_step_duration(gait: Gait) -> float:
    """The gait's step duration on its periodic orbit, s (its closed-loop verification).

    Raises:
        ValueError: if the gait carries no verified step duration
            (``gait.info["verification"]["step_duration_s"]``, written by ``stepstone
            gait verify --store``).
    """
    duration = gait.info.get("verification", {}).get("step_duration_s")
    if duration is None:
        raise ValueError("a stone preview (preview > 0) needs the gait's nominal step duration, "
                         "gait.info['verification']['step_duration_s'] (stepstone gait verify "
                         "--store writes it); or use preview=0")
    return float(duration)


def post_impact_fixed_point(gait: Gait, model: RabbitModel
                            ) -> tuple[np.ndarray, np.ndarray, float]:
    """The gait's post-impact state, left leg in stance at x = 0, and its step length.

    The pre-impact state is the orbit's at ``theta_minus`` with the right leg in
    stance; the left foot strikes.

    Returns:
        q (7,), qd (7,) and the step length at impact, m.
    """
    theta_dot = math.sqrt(2.0 * gait.info["zeta_minus"])
    pre = START_STANCE.other
    q = gait.configuration(gait.theta_minus, pre)
    qd = gait.velocity(gait.theta_minus, theta_dot, pre)
    q, qd = model.pin(q, qd, pre, (0.0, 0.0))
    feet = model.foot_positions(q)
    step_length = float(feet[START_STANCE, 0] - feet[pre, 0])
    impact = model.impact(q, qd, START_STANCE)
    q0, qd0 = model.pin(q, impact.qd_plus, START_STANCE, (0.0, 0.0))
    return q0, qd0, step_length


@njit(cache=True)
def settle_starts(q0, qd0, noise, todo, q, qd, ip, fp):
    """Perturbed starts, pinned to the start stance; accept those with the swing foot up.

    Args:
        q0: the fixed point's qpos, (7,).
        qd0: its qvel, (7,).
        noise: per row the noise on the five noisy angles, then on their rates, (n, 10).
        todo: which rows to settle, (n,) bool.
        q: out, the pinned qpos, (n, 7) (rows of ``todo``).
        qd: out, the pinned qvel, (n, 7).
        ip: the packed nominal model's integers (:attr:`RabbitModel.packed`).
        fp: its floats.

    Returns:
        (n,) bool: settled rows whose swing foot is at least :data:`START_CLEARANCE`
        high (False for the rows not settled).
    """
    ok = np.zeros(q.shape[0], np.bool_)
    for i in range(q.shape[0]):
        if todo[i]:
            q_i, qd_i = q0.copy(), qd0.copy()
            for j in range(_N_NOISY):
                q_i[_FIRST_NOISY + j] += noise[i, j]
                qd_i[_FIRST_NOISY + j] += noise[i, _N_NOISY + j]
            q_i, qd_i = planar.pin(q_i, qd_i, _START, 0.0, 0.0, ip, fp)
            q[i], qd[i] = q_i, qd_i
            pos, _ = planar.sites(q_i, np.zeros_like(qd_i), ip, fp)
            ok[i] = pos[1 - _START, 1] >= START_CLEARANCE
    return ok
