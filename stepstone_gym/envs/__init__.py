"""Gymnasium environments of stepstone_gym.

* :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`, registered as
  ``"stepstone_gym/RabbitStones-v1"`` by :func:`stepstone_gym.register_envs`, configured
  by :class:`~stepstone_gym.envs.config.EnvConfig`;
* :class:`~stepstone_gym.envs.vector.RabbitStonesVectorEnv`, its batched form on the
  hybrid physics (``gymnasium.make_vec``); :mod:`stepstone_gym.envs.sb3` adapts it to
  stable-baselines3;
* :class:`~stepstone_gym.envs.task.StoneTask`, the rules both share;
* :func:`~stepstone_gym.envs.safety_gym.make_safe`: Safety-Gymnasium's step signature
  ``(obs, reward, cost, terminated, truncated, info)``.
"""

from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.envs.safety_gym import SafetyGymnasiumAdapter, make_safe
from stepstone_gym.envs.task import StoneTask
from stepstone_gym.envs.vector import RabbitStonesVectorEnv

__all__ = ["EnvConfig", "RabbitStonesEnv", "RabbitStonesVectorEnv", "SafetyGymnasiumAdapter",
           "StoneTask", "make_safe"]
