"""Agents for stepstone-gym: the HZD controllers (baselines) and learned policies.

The controllers share stable-baselines3's ``predict(obs, deterministic=True)``:

* :class:`HZDAgent`: the paper's controller, input-output linearization on one
  periodic gait + the (robust) CBF-CLF-QP (:mod:`agents.hzd`);
* :class:`GaitLibraryAgent`: the same controller over a library of gaits, switched at
  step starts by closed-loop rollouts (:mod:`agents.gait_library`);
* :class:`LearnedAgent`: a trained policy (:mod:`agents.learned`), loaded by
  :func:`load_agent`; :func:`make_agent` builds any of them from a spec string.

Experiments: :mod:`agents.experiments`; training: :mod:`agents.training`; gait design:
:mod:`agents.gait_design`; the ``stepstone`` command: :mod:`agents.cli`.
"""

from agents.factory import hzd_agent, make_agent
from agents.gait_library import GaitLibraryAgent, LibraryGait, RolloutPlanner, shipped_library
from agents.hzd import HZDAgent, HZDConfig, HZDController
from agents.learned import LearnedAgent
from agents.training.loading import load_agent

__all__ = [
    "GaitLibraryAgent",
    "HZDAgent",
    "HZDConfig",
    "HZDController",
    "LearnedAgent",
    "LibraryGait",
    "RolloutPlanner",
    "hzd_agent",
    "load_agent",
    "make_agent",
    "shipped_library",
]
