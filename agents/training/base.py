"""The agent a residual policy corrects: built in one place for training and loading.

:func:`make_base` is the one function that turns a :class:`TrainConfig`'s ``base`` and
``hzd`` into an agent, through :func:`agents.controllers.hzd_agent`; the training stack
(:class:`~agents.training.wrappers.Residual`) calls it at every episode reset and
:class:`~agents.learned.LearnedAgent` at every episode start, so a saved policy runs on
the base it was trained on.
"""

from __future__ import annotations

from agents.controllers import hzd_agent
from agents.gait_library import GaitLibraryAgent, shipped_library
from agents.hzd import HZDAgent
from agents.training.config import BASES
from safety_filter.rabbit.library import FAMILY_PLANNER, family_library
from stepstone_gym.observation import DEFAULT_PREVIEW


def make_base(base: str, hzd: str = "robust", preview: int = DEFAULT_PREVIEW,
              physics: str = "hybrid") -> HZDAgent | GaitLibraryAgent:
    """A fresh base agent for one episode.

    Args:
        base: "hzd" (the paper's QP on the shipped gait), "library" (the same QP over
            the shipped gait library, switching gaits at step starts) or "family" (over
            the gait family's members, :func:`family_library`, planned on the members
            nearest each window).
        hzd: the QP, "robust" or "nominal".
        preview: the observation's stone preview (the library agent plans on the
            stones it shows: at least the planner's look-ahead).
        physics: the environment's physics (its contact model writes the rows).

    Raises:
        ValueError: for an unknown base or QP kind.
    """
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    if base == "hzd":
        return hzd_agent(hzd, preview=preview, physics=physics)
    if base == "family":
        return hzd_agent(hzd, library=family_library(), preview=preview, physics=physics,
                         planner=FAMILY_PLANNER)
    return hzd_agent(hzd, library=shipped_library(robust=False), preview=preview,
                     physics=physics)
