"""The values the environment's options take, importable without the simulator.

Plain constants, no numpy, numba or MuJoCo: the ``stepstone`` command line builds its
parser (choices, defaults) from them and answers ``--help`` or a bad argument at once.
The modules that implement the options import them from here.
"""

#: The physics backends: MuJoCo, or the paper's rigid hybrid model.
PHYSICS = ("mujoco", "hybrid")
#: The stone scenarios (:mod:`stepstone_gym.scenarios`).
SCENARIOS = ("paper", "paper-jitter", "random", "static", "wide", "wide-static")
#: The envelopes of the "random" scenario.
DIFFICULTIES = ("easy", "medium", "hard")
#: The environment's default number of previewed next stones.
DEFAULT_PREVIEW = 2
