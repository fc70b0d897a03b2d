"""Gymnasium wrappers of the training stack: the residual on a base agent, action repeat.

The training stack, innermost first::

    RabbitStonesEnv (1 kHz ticks, TimeLimit)
      -> SafetyFilterWrapper   (filter on: replaces every 1 kHz action by the robust-QP one)
      -> Residual              (residual mode: u = u_base(obs) + scale * a, each tick;
                                the base: the HZD agent or the gait library agent)
      -> ActionRepeat          (the policy acts every ``repeat`` ticks: 1 kHz / repeat;
                                :mod:`stepstone_gym.wrappers`)
      -> Monitor               (SB3 episode statistics)

The filter sits right around the environment, so it acts at every 1 kHz tick even
under action repeat, and it filters the torque actually sent to the robot (the HZD
torque plus the residual). In ``direct`` mode there is no :class:`Residual`: the
policy's action is the normalized torque itself.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from agents.gait_library import share_plans
from agents.learned import compose_residual
from agents.training.base import make_base
from stepstone_gym import robot
from stepstone_gym.validation import check_number
from stepstone_gym.wrappers import ActionRepeat

__all__ = ["ActionRepeat", "Residual"]

class Residual(gymnasium.Wrapper):
    """The policy's action is a bounded correction of a base agent's torque.

    Every tick: ``u = clip(u_base(obs) + residual_scale * a, -1, 1)``
    (:func:`compose_residual`), with ``u_base`` the base agent's normalized torque for
    the current observation and ``a`` in [-1, 1]^4 the policy's action. A zero action
    reproduces the base agent exactly. The base is built afresh at every reset by
    ``new_base()``: the gait library agent keeps per-episode state (the gaits chosen so
    far and the stones it has observed).

    Args:
        env: the environment (1 kHz ticks; possibly already safety-filtered).
        residual_scale: largest correction, normalized torque (0.1 = 15 N m), in (0, 2].
        new_base: builds the base agent of an episode; default the robust HZD agent on
            the shipped gait, reading the environment's observation layout
            (:func:`~agents.training.base.make_base` with ``"hzd"``).
    """

    def __init__(self, env: gymnasium.Env, residual_scale: float = 0.1,
                 new_base: Callable[[], Any] | None = None) -> None:
        check_number("residual_scale", residual_scale, minimum=0.0, maximum=2.0, strict=True)
        super().__init__(env)
        self.residual_scale = float(residual_scale)
        self.new_base = new_base or partial(make_base, "hzd", "robust",
                                            env.unwrapped.layout.preview)
        self.base: Any = None
        self.action_space = spaces.Box(-1.0, 1.0, (robot.NU,), dtype=np.float32)
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment, build the episode's base agent, keep the observation."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.base = self.new_base()
        share_plans(self.base, self.env)  # a library base plans each step once with the filter
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One tick with the base agent's torque plus the scaled correction ``action``.

        Raises:
            RuntimeError: before the first reset.
        """
        if self.base is None:
            raise RuntimeError("call reset() before step()")
        u_base, _ = self.base.predict(self._obs)
        obs, reward, terminated, truncated, info = self.env.step(
            compose_residual(u_base, action, self.residual_scale))
        self._obs = obs
        return obs, reward, terminated, truncated, info
