"""stepstone_gym: RABBIT, the five-link planar biped, on moving stepping stones.

Modules: :mod:`~stepstone_gym.robot` (names and indices), :mod:`~stepstone_gym.model`
(rigid-body model from the MJCF), :mod:`~stepstone_gym.hybrid` (the paper's rigid
hybrid simulator), :mod:`~stepstone_gym.gait` (HZD virtual constraints),
:mod:`~stepstone_gym.stones` (stone profiles).
"""

import os

# MuJoCo picks its OpenGL backend when it is first imported, and its default (GLFW)
# needs a display: on a headless machine, offscreen EGL instead. Every module of the
# package imports mujoco after this line; a user's own setting is never overridden.
if ("MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.2.0"

ENV_ID = "stepstone_gym/RabbitStones-v1"


def register_envs() -> None:
    """Register ``"stepstone_gym/RabbitStones-v1"`` with Gymnasium (idempotent).

    ``gymnasium.make`` builds :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv`;
    ``gymnasium.make_vec`` with ``vectorization_mode="vector_entry_point"`` (the default
    when none is given) the batched
    :class:`~stepstone_gym.envs.vector.RabbitStonesVectorEnv`, hybrid physics only (for
    MuJoCo: ``vectorization_mode="sync"`` or ``"async"``).

    Called on ``import stepstone_gym``. Without that import, ``gymnasium.make(
    "stepstone_gym:stepstone_gym/RabbitStones-v1")`` imports the package itself
    (Gymnasium 1.x loads no plugin entry points).
    """
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="stepstone_gym.envs.rabbit_stones:RabbitStonesEnv",
        # gymnasium.make_vec(..., physics="hybrid"): N robots in one compiled call.
        vector_entry_point="stepstone_gym.envs.vector:RabbitStonesVectorEnv",
        max_episode_steps=20000,
    )


register_envs()
