"""A trained policy as an agent: the HZD agent's interface on raw 1 kHz observations.

:class:`LearnedAgent` holds a policy's output for ``repeat`` ticks (the policy acts at
1 kHz / repeat, as under :class:`~agents.training.wrappers.ActionRepeat` in training)
and, in residual mode, composes it with the base agent's torque of every tick
(:func:`compose_residual`; the base of the training configuration, the HZD agent or the
gait library agent, built by :func:`agents.training.base.make_base`), so that
evaluations run HZD and learned agents through the same loop. Loading a saved policy:
:func:`agents.training.loading.load_agent`.

torch and stable-baselines3 are not imported here: the agent takes any object with
SB3's ``predict(obs, deterministic=...)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from agents.training.base import make_base
from stepstone_gym.observation import ObservationLayout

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
    mode each tick's torque is :func:`compose_residual` of the base agent's torque for
    the current observation and the held output. It keeps per-episode state (the held
    output; the library base's gait choices): pass ``episode_start=True`` on an
    episode's first observation (or call :meth:`reset`).

    Args:
        model: the SB3 model (anything with ``predict(obs, deterministic=...)``).
        config: the training configuration (repeat, mode, residual scale, base, HZD kind).
    """

    def __init__(self, model: Any, config: TrainConfig) -> None:
        self.model = model
        self.config = config
        self.base = None
        # The policy (and its base) read the observation of the training preview: a
        # prefix of the environment's (the layout puts the preview last, stone by stone).
        self._n_obs = ObservationLayout(preview=config.preview).size
        self._held: np.ndarray | None = None
        self._age = 0
        self.reset()

    def reset(self) -> None:
        """Forget the held policy output and start a fresh base agent (a new episode)."""
        self._held = None
        if self.config.mode == "residual":
            self.base = make_base(self.config.base, self.config.hzd, self.config.preview)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Normalized torques for one observation (the environment's, at least the policy's length).

        ``state`` is unused (SB3 signature); a true ``episode_start`` calls :meth:`reset`.

        Returns:
            (action, None): action (4,) float32 in [-1, 1] (x 150 N m).

        Raises:
            ValueError: for a batch (the held output is per episode), or an observation
                shorter than the policy's.
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim != 1:
            raise ValueError(f"LearnedAgent takes one observation at a time, got {obs.shape}")
        if obs.shape[0] < self._n_obs:
            raise ValueError(f"the policy reads observations of {self._n_obs} entries "
                             f"(preview={self.config.preview}), got {obs.shape[0]}: make "
                             f"the environment with preview >= {self.config.preview}")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        if self._held is None or self._age >= self.config.repeat:
            self._held, _ = self.model.predict(obs[:self._n_obs], deterministic=deterministic)
            self._age = 0
        self._age += 1
        if self.base is None:
            return np.clip(self._held, -1.0, 1.0).astype(np.float32), None
        u_base, _ = self.base.predict(obs[:self._n_obs])
        return compose_residual(u_base, self._held, self.config.residual_scale), None
