"""Agents by name: the one place that turns a spec into a controller or a policy.

Specs (``stepstone evaluate --agents``, :func:`make_agent`):

* ``"hzd"``: the paper's robust unified QP on the shipped gait (:class:`HZDAgent`);
* ``"hzd-nominal"``: the same QP without the uncertainty bounds;
* ``"hzd-library"``: the robust QP over the shipped gait library, switching gaits by
  rollouts at step starts (:class:`GaitLibraryAgent`, certified bounds);
  ``"hzd-library-nominal"``: the same without the uncertainty bounds;
* ``"hzd-family"``: the robust QP over the gait family's members
  (:func:`~safety_filter.rabbit.library.family_library`), the three nearest each
  window rolled out at step starts;
* ``"ppo"``: the shipped residual policy; ``"ppo:PATH"`` / ``"sac:PATH"``: a policy
  saved by ``stepstone train`` (:class:`~agents.learned.LearnedAgent`), its residual
  composed on the base it was trained on (its configuration's ``base``: one gait or the
  gait library);
* ``"ppo-residual-library"``: the shipped PPO residual on the gait library (``make
  train``); ``"ppo-residual-library:PATH"``, ``"sac-residual-library:PATH"``: a saved
  policy, which must be a residual trained on the gait library (a check of the name,
  not a different composition: a residual runs only on its own base);
* ``"random"``: uniformly random torques; ``"bang-bang"``: each joint at +-1, switching
  at random every 20-100 ms (:class:`RandomPolicy`; the safety filter's stress tests);
* ``"swing-push"``, ``"negate"``, ``"sinusoid"``: the adversaries of
  :mod:`agents.adversaries` (the falsification campaigns' attackers);
* ``"random-residual-library"``: a uniformly random residual on the gait library, held
  for 10 ticks, at the training runs' residual scale (:data:`RANDOM_RESIDUAL`: an
  untrained residual policy, the control of what a learned residual adds).

:func:`agents.controllers.hzd_agent` builds the paper's controllers with their options
(uncertainty file, QP backend, gait, or a gait library planning on the observation's
stone preview).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from agents.adversaries import ADVERSARIES, Adversary
from agents.gait_library import GaitLibraryAgent
from agents.hzd import HZDAgent
from agents.learned import LearnedAgent
from agents.training.base import make_base
from agents.training.config import ALGOS, TrainConfig
from agents.training.loading import SHIPPED_LIBRARY_POLICY, PolicyFiles, load_agent
from stepstone_gym import robot
from stepstone_gym.observation import DEFAULT_PREVIEW

#: Spec -> (the paper controller, the base: one gait or the gait library) it names.
HZD_SPECS = {"hzd": ("robust", "hzd"), "hzd-nominal": ("nominal", "hzd"),
             "hzd-library": ("robust", "library"),
             "hzd-library-nominal": ("nominal", "library"),
             "hzd-family": ("robust", "family")}
#: A learned spec's algorithm with this suffix names a residual on the library.
LIBRARY_SUFFIX = "-residual-library"
#: Spec -> the kind of :class:`RandomPolicy` it names.
RANDOM_SPECS = {"random": "uniform", "bang-bang": "bang_bang"}
#: The random residual's spec and its composition (a training run's defaults on the library).
RANDOM_RESIDUAL = "random-residual-library"
RANDOM_RESIDUAL_CONFIG = TrainConfig(mode="residual", base="library")


class RandomPolicy:
    """Random torques, ``predict`` like an agent: what a safety filter must survive.

    Args:
        kind: ``"uniform"`` (each tick uniform in [-1, 1]^4) or ``"bang_bang"`` (each
            joint at -1 or +1, all redrawn after a hold drawn uniformly in
            ``hold_ticks``).
        seed: seeds the draws (same seed, same actions).
        hold_ticks: (low, high) hold of the bang-bang pattern, ticks (1 ms), inclusive.
    """

    def __init__(self, kind: str = "uniform", seed: int | None = None,
                 hold_ticks: tuple[int, int] = (20, 100)) -> None:
        if kind not in RANDOM_SPECS.values():
            raise ValueError(f"kind must be one of {tuple(RANDOM_SPECS.values())}, got {kind!r}")
        self.kind = kind
        self.hold_ticks = hold_ticks
        self._rng = np.random.default_rng(seed)
        self._action = np.zeros(robot.NU, dtype=np.float32)
        self._hold = 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The next random action, (4,) float32 in [-1, 1]; the observation is ignored."""
        if self.kind == "uniform":
            return self._rng.uniform(-1.0, 1.0, robot.NU).astype(np.float32), None
        if self._hold <= 0:
            self._action = np.sign(self._rng.uniform(-1.0, 1.0, robot.NU)).astype(np.float32)
            self._hold = int(self._rng.integers(self.hold_ticks[0], self.hold_ticks[1] + 1))
        self._hold -= 1
        return self._action.copy(), None


def learned_spec(spec: str) -> tuple[str, str | None]:
    """A learned spec's policy files spec (``"ppo[:PATH]"``) and the base it names.

    Returns:
        (files spec for :func:`~agents.training.loading.read_policy`, "library" for a
        ``-residual-library`` spec, else None: any base).

    Raises:
        ValueError: when ``spec`` is not a learned spec.
    """
    name, sep, path = spec.partition(":")
    base = None
    if name.endswith(LIBRARY_SUFFIX):
        name, base = name[: -len(LIBRARY_SUFFIX)], "library"
        if not sep and name == "ppo":
            sep, path = ":", str(SHIPPED_LIBRARY_POLICY)
    if name not in ALGOS:
        raise ValueError(f"not a learned agent spec: {spec!r}")
    return name + sep + path, base


def is_learned(spec: str) -> bool:
    """Whether ``spec`` names a learned policy (see the module docstring)."""
    try:
        learned_spec(spec)
    except ValueError:
        return False
    return True


def check_agent_spec(spec: str) -> None:
    """Raise ValueError unless ``spec`` names an agent (see the module docstring)."""
    if (spec not in HZD_SPECS and spec not in RANDOM_SPECS and spec not in ADVERSARIES
            and spec != RANDOM_RESIDUAL and not is_learned(spec)):
        raise ValueError(f"unknown agent {spec!r}: expected one of "
                         f"{sorted(HZD_SPECS) + sorted(RANDOM_SPECS) + sorted(ADVERSARIES)}, "
                         f"'ppo', 'ppo:PATH', "
                         f"'sac:PATH' or 'ppo{LIBRARY_SUFFIX}[:PATH]'")


def make_agent(spec: str, seed: int | None = None, policy: PolicyFiles | None = None,
               preview: int = DEFAULT_PREVIEW, physics: str = "hybrid"
               ) -> HZDAgent | GaitLibraryAgent | LearnedAgent | RandomPolicy | Adversary:
    """The agent of a spec (see the module docstring).

    Args:
        spec: the agent's name.
        seed: seeds random policies.
        policy: a learned spec's files already read (:func:`read_policy`), so that a
            worker does not look for a path of its own.
        preview: the environment's stone preview (the HZD agents' observation length;
            a learned agent reads the prefix of its own).
        physics: the environment's physics: the HZD agents write their rows for its
            contact (:func:`~safety_filter.rabbit.contact.contact_model`).

    Raises:
        ValueError: for an unknown spec, or a ``-residual-library`` spec whose policy
            is not a residual on the library.
    """
    check_agent_spec(spec)
    if spec in HZD_SPECS:
        controller, base = HZD_SPECS[spec]
        return make_base(base, controller, preview, physics)
    if spec in RANDOM_SPECS:
        return RandomPolicy(RANDOM_SPECS[spec], seed)
    if spec in ADVERSARIES:
        return ADVERSARIES[spec](seed)
    if spec == RANDOM_RESIDUAL:
        return LearnedAgent(RandomPolicy("uniform", seed),
                            replace(RANDOM_RESIDUAL_CONFIG, preview=preview))
    files, base = learned_spec(spec)
    agent = load_agent(policy if policy is not None else files)
    cfg = agent.config
    if base is not None and (cfg.mode, cfg.base) != ("residual", base):
        raise ValueError(f"{spec!r} names a residual on the {base}, but the policy is "
                         f"{cfg.mode}" + (f" on the {cfg.base}" if cfg.mode == "residual"
                                          else ""))
    return agent
