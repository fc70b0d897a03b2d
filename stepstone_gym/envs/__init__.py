"""Gymnasium environments of stepstone_gym.

* :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`, registered as
  ``"stepstone_gym/RabbitStones-v0"`` by :func:`stepstone_gym.register_envs`.
* :func:`~stepstone_gym.envs.speed.measure_env_speed` and
  :func:`~stepstone_gym.envs.speed.measure_walker2d_speed`: throughput figures.
"""

from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.envs.speed import measure_env_speed, measure_walker2d_speed

__all__ = ["RabbitStonesEnv", "measure_env_speed", "measure_walker2d_speed"]
