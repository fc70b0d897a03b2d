"""``RabbitStones-v1`` with Safety-Gymnasium's step signature: cost beside the reward.

Safety-Gymnasium's environments (and the safe-RL libraries built on it, e.g. OmniSafe)
step as ``obs, reward, cost, terminated, truncated, info = env.step(action)`` and reset
as ``obs, info = env.reset(seed=...)``. :class:`SafetyGymnasiumAdapter` gives any
``RabbitStones-v1`` stack (time limit, safety filter and other wrappers included) that
signature, without depending on ``safety_gymnasium``. Conventions, as Safety-Gymnasium's:

* ``cost`` is the tick's constraint cost, a float >= 0: ``info["cost"]`` of the
  environment (1.0 when any row of ``info["cost_breakdown"]`` is violated, else 0.0);
  summing it over an episode gives the episode cost that a cost limit constrains.
* ``reward`` never includes the cost: the adapter returns the environment's reward
  minus its ``reward_constraint`` term (``-constraint_cost_weight * cost``), so the
  reward is the same whatever ``constraint_cost_weight`` is (with the default weight
  0 it is the environment's reward unchanged).
* ``terminated`` and ``truncated`` are the environment's (the goal and failures
  terminate, only the time limit truncates); ``info`` is the environment's dict,
  unchanged.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np


class SafetyGymnasiumAdapter(gymnasium.Wrapper):
    """Safety-Gymnasium's 6-tuple ``step`` over a ``RabbitStones-v1`` environment.

    Args:
        env: the environment or wrapper stack; its infos must carry ``"cost"`` and
            ``"reward_constraint"`` (``RabbitStones-v1``'s do).
    """

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment: ``(obs, info)``, as the environment's."""
        return self.env.reset(seed=seed, options=options)

    def step(self, action: np.ndarray
             ) -> tuple[np.ndarray, float, float, bool, bool, dict[str, Any]]:
        """One tick: ``(obs, reward, cost, terminated, truncated, info)``.

        Args:
            action: the environment's action, (4,) (torques / 150 N m).

        Returns:
            The observation; the reward without the cost penalty, float; the cost
            ``info["cost"]``, float >= 0; the environment's flags and info.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = float(info["cost"])
        return (obs, float(reward) - float(info["reward_constraint"]), cost,
                bool(terminated), bool(truncated), info)


def make_safe(env: str | gymnasium.Env = "stepstone_gym/RabbitStones-v1",
              **kwargs: Any) -> SafetyGymnasiumAdapter:
    """A Safety-Gymnasium-style environment: ``env`` (an id or an environment) adapted.

    Args:
        env: an environment id, made by ``gymnasium.make(env, **kwargs)`` (the
            registered time limit included), or an environment or wrapper stack.
        **kwargs: ``gymnasium.make``'s arguments (only with an id).

    Raises:
        ValueError: for keyword arguments given with an environment.
    """
    if isinstance(env, str):
        env = gymnasium.make(env, **kwargs)
    elif kwargs:
        raise ValueError(f"make_safe takes keyword arguments only with an environment id, got "
                         f"{sorted(kwargs)} with an environment")
    return SafetyGymnasiumAdapter(env)
