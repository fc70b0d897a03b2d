"""stable-baselines3's ``VecEnv`` API over the batched ``RabbitStones-v1``.

stable-baselines3 (the optional ``rl`` extra, imported here) trains on its own
``VecEnv`` interface, not on Gymnasium's vector environments::

    from stable_baselines3 import PPO
    from stepstone_gym.envs.sb3 import make_sb3_vec_env

    model = PPO("MlpPolicy", make_sb3_vec_env(64, scenario="random"))
    model.learn(100_000)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from stepstone_gym.envs.vector import RabbitStonesVectorEnv


class SB3VecEnv(VecEnv):
    """A Gymnasium vector environment seen through stable-baselines3's ``VecEnv`` API.

    stable-baselines3 resets an environment in the step that ends its episode: the
    returned observation is the next episode's first, the last one is in
    ``infos[k]["terminal_observation"]``, ``dones = terminated | truncated`` and
    ``infos[k]["TimeLimit.truncated"]`` marks a truncation (what its ``DummyVecEnv``
    returns). That is Gymnasium's ``AutoresetMode.SAME_STEP``, which the wrapped
    environment must use. ``infos`` is one dict per environment with the batched
    info's keys (None where its mask is off); for an ended episode it is the step's
    (``final_info``), its reset info is in ``reset_infos``.

    The robots of a batched environment are one Python object: :meth:`get_attr`,
    :meth:`set_attr` and :meth:`env_method` act on the wrapped environment and give its
    answer once per requested index.

    Args:
        env: a Gymnasium vector environment with ``metadata["autoreset_mode"] ==
            AutoresetMode.SAME_STEP``.

    Raises:
        ValueError: for another autoreset mode.
    """

    def __init__(self, env: VectorEnv) -> None:
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"stable-baselines3 needs AutoresetMode.SAME_STEP, the environment "
                             f"uses {mode!r}")
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        """Reset every environment (with the seeds and options set by ``seed()``).

        Returns:
            The observations, (num_envs, size).
        """
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options[0] else None
        obs, info = self.env.reset(seed=seeds, options=options)
        self.reset_infos = _split(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of the next :meth:`step_wait`, (num_envs, 4)."""
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every environment (see the class docstring for the returned infos)."""
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos = _split(info, self.num_envs)
        if dones.any():
            final = _split(info["final_info"], self.num_envs)
            for k in np.flatnonzero(dones):
                self.reset_infos[k] = infos[k]
                infos[k] = final[k]
                infos[k]["terminal_observation"] = info["final_obs"][k]
        for k, timeout in enumerate((truncated & ~terminated).tolist()):
            infos[k]["TimeLimit.truncated"] = timeout
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the wrapped environment."""
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The wrapped environment's attribute, once per index."""
        value = getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the wrapped environment (shared by every index)."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the wrapped environment once; its result once per index."""
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """False for every index: the batched environment has no per-robot wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No images: the batched environment does not render."""
        return [None for _ in range(self.num_envs)]


def make_sb3_vec_env(num_envs: int, max_episode_steps: int | None = 20000,
                     **kwargs: Any) -> SB3VecEnv:
    """A :class:`RabbitStonesVectorEnv` (hybrid physics, same-step autoreset) for SB3.

    Args:
        num_envs: number of robots.
        max_episode_steps: time limit in ticks (the registered 20000 by default).
        **kwargs: further arguments of the environment (``physics`` is "hybrid").
    """
    kwargs.setdefault("physics", "hybrid")
    return SB3VecEnv(RabbitStonesVectorEnv(num_envs, max_episode_steps=max_episode_steps,
                                           autoreset_mode=AutoresetMode.SAME_STEP, **kwargs))


def _split(info: dict[str, Any], n: int, skip: Iterable[str] = ("final_obs", "final_info")
           ) -> list[dict[str, Any]]:
    """A batched info as n per-environment dicts (None where a mask is off)."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_") or key in skip:
            continue
        mask = info["_" + key].tolist()
        values = (_split(value, n) if isinstance(value, dict) else
                  list(value) if value.ndim > 1 or value.dtype == object else value.tolist())
        for k in range(n):
            out[k][key] = values[k] if mask[k] else None
    return out
