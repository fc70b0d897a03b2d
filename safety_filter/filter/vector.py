"""The safety filter on the batched environment: one :class:`RabbitSafetyFilter` per robot.

:class:`SafetyFilterVectorWrapper` is the vector twin of
:class:`~safety_filter.filter.wrapper.SafetyFilterWrapper` for
:class:`~stepstone_gym.envs.vector.RabbitStonesVectorEnv`
(``gymnasium.make_vec(ENV_ID, num_envs=N, physics="hybrid")``): robot ``k``'s actions
pass through its own filter, which sees only robot ``k``'s observation and stones, so
robot ``k`` follows the trajectory of a single filtered environment reset with the same
seed (a test checks it). The filters run one after the other in Python (the filter's
per-tick path, backup planning included, is not compiled): the batch saves the
environment's per-robot cost, not the filter's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from safety_filter.filter.wrapper import FilterConfig, FilterResult, RabbitSafetyFilter
from safety_filter.rabbit.rows import RabbitUncertainty
from stepstone_gym import robot
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.observation import ObservationLayout

#: Per-robot entries of the batched ``info["filter"]`` (arrays over robots).
FILTER_INFO = ("action", "intervened", "delta_u_norm", "status", "certified",
               "fallback_used", "reference_gait", "V", "uncertified_reason", "solve_time_s",
               "plan_verified")


class SafetyFilterVectorWrapper(VectorWrapper):
    """A batched ``RabbitStones`` environment whose every action is filtered, per robot.

    ``step(actions)`` filters row ``k`` of ``actions`` on robot ``k``'s last observation
    and steps the batch with the safe actions. ``info["filter"]`` holds, per robot, the
    entries of :data:`FILTER_INFO` (as in the single wrapper's info; ``action`` (N, 4)),
    and ``info["_filter"]`` (N,) marks the robots the filter acted on this step: under
    next-step autoreset a robot whose episode ended is reset by this step and its
    action is ignored (its entries are blank). Each filter restarts with its robot's new
    stones whenever that robot starts an episode.

    Args:
        env: a :class:`~stepstone_gym.envs.vector.RabbitStonesVectorEnv` (possibly
            wrapped), with next-step or same-step autoreset.
        config: the filters' settings (shared); default :class:`FilterConfig()`.
        uncertainty: calibrated bounds (``bounds="calibrated"``, pointwise mode).

    Attributes:
        filters: one :class:`RabbitSafetyFilter` per robot.
        last_results: each robot's last :class:`FilterResult` (None before its first).

    Raises:
        ValueError: ``env`` is not a batched ``RabbitStones`` environment, or its
            autoreset is disabled (the wrapper could not tell when a robot restarts).
        CertificateMismatchError: the certificate does not cover the environment's settings
            and ``config.on_mismatch="raise"`` (as :class:`SafetyFilterWrapper`).
    """

    def __init__(self, env: VectorEnv, config: FilterConfig | None = None,
                 uncertainty: RabbitUncertainty | None = None) -> None:
        super().__init__(env)
        base = env.unwrapped
        layout = getattr(base, "layout", None)
        if not (isinstance(layout, ObservationLayout) and hasattr(base, "stones")
                and isinstance(getattr(base, "config", None), EnvConfig)):
            raise ValueError("SafetyFilterVectorWrapper needs a batched RabbitStones "
                             "environment (gymnasium.make_vec(stepstone_gym.ENV_ID, ...))")
        mode = AutoresetMode(base.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        if mode == AutoresetMode.DISABLED:
            raise ValueError("SafetyFilterVectorWrapper needs next-step or same-step autoreset")
        self._same_step = mode == AutoresetMode.SAME_STEP
        config = (config or FilterConfig()).for_physics(base.config.physics)
        self.filters = [RabbitSafetyFilter(config, uncertainty, layout=layout)
                        for _ in range(self.num_envs)]
        for filt in self.filters:
            filt.attach(base.config)
        self.last_results: list[FilterResult | None] = [None] * self.num_envs
        self._obs: np.ndarray | None = None
        self._ended = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every robot and restart every filter on its robot's stones."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        stones = self.env.unwrapped.stones
        for k, filt in enumerate(self.filters):
            filt.reset(stones[k])
        self._ended[:] = False
        return obs, info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Filter ``actions`` ((N, 4) normalized torques) per robot and step the batch.

        Raises:
            RuntimeError: before the first reset.
            ValueError: ``actions`` has the wrong shape, or a filtered row is not finite.
        """
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, robot.NU):
            raise ValueError(f"actions must have shape ({self.num_envs}, {robot.NU}), got "
                             f"{actions.shape}")
        n = self.num_envs
        stones = self.env.unwrapped.stones
        acted = ~self._ended
        safe = np.zeros((n, robot.NU))
        entries: dict[str, np.ndarray] = {
            "action": safe, "intervened": np.zeros(n, bool), "delta_u_norm": np.zeros(n),
            "status": np.full(n, None, object), "certified": np.zeros(n, bool),
            "fallback_used": np.full(n, None, object), "reference_gait": np.zeros(n, int),
            "V": np.full(n, np.nan), "uncertified_reason": np.full(n, None, object),
            "solve_time_s": np.zeros(n), "plan_verified": np.full(n, None, object)}
        for k in np.flatnonzero(acted):
            filt = self.filters[k]
            filt.stones = stones[k]  # an unbounded sequence grows during the episode
            result = filt.filter(self._obs[k], actions[k])
            self.last_results[k] = result
            safe[k] = result.action
            for key in FILTER_INFO[1:]:
                value = getattr(result, key)
                entries[key][k] = value.value if key == "status" else value
        obs, reward, terminated, truncated, info = self.env.step(safe)
        ended = np.logical_or(terminated, truncated)
        # A robot restarts this step (next-step autoreset: those that ended last step;
        # same-step: those that ended now): its filter starts the new episode.
        restarted = ended if self._same_step else self._ended
        if restarted.any():
            stones = self.env.unwrapped.stones
            for k in np.flatnonzero(restarted):
                self.filters[k].reset(stones[k])
        self._ended = np.zeros(n, bool) if self._same_step else ended
        self._obs = obs
        info = dict(info, filter=entries, _filter=acted)
        return obs, reward, terminated, truncated, info
