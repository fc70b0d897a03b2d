"""stepstone_gym: RABBIT, the five-link planar biped, on moving stepping stones.

Modules: :mod:`~stepstone_gym.robot` (names and indices), :mod:`~stepstone_gym.model`
(rigid-body model from the MJCF), :mod:`~stepstone_gym.hybrid` (the paper's rigid
hybrid simulator), :mod:`~stepstone_gym.gait` (HZD virtual constraints),
:mod:`~stepstone_gym.stones` (stone profiles).
"""

__version__ = "0.1.0"
