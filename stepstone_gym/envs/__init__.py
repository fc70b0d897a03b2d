"""Gymnasium environments of stepstone_gym.

* :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`, registered as
  ``"stepstone_gym/RabbitStones-v0"`` by :func:`stepstone_gym.register_envs`, configured
  by :class:`~stepstone_gym.envs.config.EnvConfig`.
"""

from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv

__all__ = ["EnvConfig", "RabbitStonesEnv"]
