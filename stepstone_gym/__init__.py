"""stepstone_gym: RABBIT, the five-link planar biped, on moving stepping stones.

Modules: :mod:`~stepstone_gym.robot` (names and indices), :mod:`~stepstone_gym.model`
(rigid-body model from the MJCF), :mod:`~stepstone_gym.hybrid` (the paper's rigid
hybrid simulator), :mod:`~stepstone_gym.gait` (HZD virtual constraints),
:mod:`~stepstone_gym.stones` (stone profiles).
"""

__version__ = "0.1.0"

ENV_ID = "stepstone_gym/RabbitStones-v0"


def register_envs() -> None:
    """Register ``"stepstone_gym/RabbitStones-v0"`` with Gymnasium (idempotent).

    Called on ``import stepstone_gym`` and by Gymnasium's ``gymnasium.envs`` entry point.
    """
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="stepstone_gym.envs.rabbit_stones:RabbitStonesEnv",
        max_episode_steps=20000,
    )


register_envs()
