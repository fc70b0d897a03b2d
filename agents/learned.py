"""A trained policy as an agent: the HZD agent's interface on raw 1 kHz observations.

:class:`LearnedAgent` holds a policy's output for ``repeat`` ticks (the policy acts at
1 kHz / repeat, as under :class:`~agents.training.wrappers.ActionRepeat` in training)
and, in residual mode, composes it with a base agent's torque of every tick
(:func:`compose_residual`; the single-gait HZD agent it was trained with, or any agent
with the same ``predict``, such as the gait library agent), so that evaluations run
HZD and learned agents through the same loop. Loading a saved policy:
:func:`agents.training.loading.load_agent`.

torch and stable-baselines3 are not imported here: the agent takes any object with
SB3's ``predict(obs, deterministic=...)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from agents.hzd import HZDAgent

if TYPE_CHECKING:
    from agents.training.config import TrainConfig


def compose_residual(u_hzd: np.ndarray, action: np.ndarray, residual_scale: float) -> np.ndarray:
    """Normalized torque ``clip(u_hzd + residual_scale * clip(action, -1, 1), -1, 1)``.

    Args:
        u_hzd: the HZD agent's normalized torque, (4,), in [-1, 1] (x 150 N m).
        action: the policy's correction, (4,).
        residual_scale: largest correction, in normalized torque (x 150 N m).

    Returns:
        (4,) float32 in [-1, 1].
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.clip(u_hzd + residual_scale * a, -1.0, 1.0).astype(np.float32)


class LearnedAgent:
    """A trained policy as an agent on raw 1 kHz observations (HZD agent interface).

    The policy runs every ``config.repeat`` ticks on that tick's observation and its
    output is held in between, as under :class:`ActionRepeat` in training; in residual
    mode each tick's torque is :func:`compose_residual` of the HZD agent's torque for
    the base agent for the current observation and the held output. It keeps
    per-episode state: pass ``episode_start=True`` on an episode's first observation
    (or call :meth:`reset`; a new agent per episode for a stateful base such as the
    gait library).

    Args:
        model: the SB3 model (anything with ``predict(obs, deterministic=...)``).
        config: the training configuration (repeat, mode, residual scale, HZD kind).
        base: the residual's base agent (``predict(obs) -> (action, state)``,
            normalized torques); default ``HZDAgent.paper(config.hzd)``, the one the
            policy was trained on. Residual mode only.

    Raises:
        ValueError: for a base under a direct-mode policy.
    """

    def __init__(self, model: Any, config: TrainConfig, base: Any = None) -> None:
        if base is not None and config.mode != "residual":
            raise ValueError(f"a {config.mode} policy takes no base agent")
        self.model = model
        self.config = config
        if config.mode == "residual" and base is None:
            base = HZDAgent.paper(config.hzd)
        self.base = base
        self._held: np.ndarray | None = None
        self._age = 0

    def reset(self) -> None:
        """Forget the held policy output (a new episode starts)."""
        self._held = None

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Normalized torques for one observation (24,).

        ``state`` is unused (SB3 signature); a true ``episode_start`` calls :meth:`reset`.

        Returns:
            (action, None): action (4,) float32 in [-1, 1] (x 150 N m).

        Raises:
            ValueError: for a batch (the held output is per episode).
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim != 1:
            raise ValueError(f"LearnedAgent takes one observation at a time, got {obs.shape}")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        if self._held is None or self._age >= self.config.repeat:
            self._held, _ = self.model.predict(obs, deterministic=deterministic)
            self._age = 0
        self._age += 1
        if self.base is None:
            return np.clip(self._held, -1.0, 1.0).astype(np.float32), None
        u_hzd, _ = self.base.predict(obs)
        return compose_residual(u_hzd, self._held, self.config.residual_scale), None
