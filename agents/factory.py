"""Agents by name: the one place that turns a spec into a controller or a policy.

Specs (``stepstone evaluate --agents``, :func:`make_agent`):

* ``"hzd"``: the paper's robust unified QP on the shipped gait (:class:`HZDAgent`);
* ``"hzd-nominal"``: the same QP without the uncertainty bounds;
* ``"ppo"``: the shipped residual policy; ``"ppo:PATH"`` / ``"sac:PATH"``: a policy
  saved by ``stepstone train`` (:class:`~agents.learned.LearnedAgent`).

:func:`hzd_agent` builds the paper's controllers with their options (uncertainty
file, QP backend, gait, or a gait library over given stones).
"""

from __future__ import annotations

from collections.abc import Sequence

from agents.gait_library import GaitLibraryAgent, LibraryGait
from agents.hzd import HZDAgent, HZDConfig
from agents.learned import LearnedAgent
from agents.training.config import ALGOS
from agents.training.loading import load_agent
from safety_filter.rabbit import RabbitUncertainty
from stepstone_gym.gait import Gait
from stepstone_gym.stones import StoneSequence, paper_stones

#: Spec -> the paper controller it names.
HZD_SPECS = {"hzd": "robust", "hzd-nominal": "nominal"}


def hzd_agent(controller: str = "robust", uncertainty: RabbitUncertainty | None = None,
              backend: str | None = None, gait: Gait | None = None,
              library: Sequence[LibraryGait] | None = None,
              stones: StoneSequence | None = None,
              bounds: str | None = None) -> HZDAgent | GaitLibraryAgent:
    """The paper's unified QP (CLF, footstep ECBFs, contact, torque), robust or not.

    Args:
        controller: "robust" or "nominal".
        uncertainty: calibrated bounds of the robust QP on one gait (implies
            ``bounds="calibrated"``).
        backend: QP backend name (default: DAQP).
        gait: the controller's gait (default: the shipped one).
        library: switch among these gaits (:mod:`agents.gait_library`; with calibrated
            bounds, each gait's own, so ``uncertainty`` and ``gait`` are then ignored).
        stones: the stone profiles the library agent plans on (default: the paper's).
        bounds: "certified" (default without ``uncertainty``) or "calibrated" (the
            shipped calibration of the shipped gait when ``uncertainty`` is None).
    """
    bounds = bounds or ("calibrated" if uncertainty is not None else "certified")
    config = HZDConfig.paper(controller, backend, bounds)
    calibrated = config.robust and bounds == "calibrated"
    if library is None:
        if calibrated and uncertainty is None:
            uncertainty = RabbitUncertainty.load()
        return HZDAgent(config, uncertainty=uncertainty if calibrated else None, gait=gait)
    if calibrated and any(e.uncertainty is None for e in library):
        raise ValueError("a gait library with calibrated bounds needs them for every gait")
    entries = library if calibrated else [LibraryGait(e.gait, None) for e in library]
    return GaitLibraryAgent(entries, stones or paper_stones(), config)


def check_agent_spec(spec: str) -> None:
    """Raise ValueError unless ``spec`` names an HZD agent or a learned one."""
    if spec not in HZD_SPECS and spec.partition(":")[0] not in ALGOS:
        raise ValueError(f"unknown agent {spec!r}: expected one of {sorted(HZD_SPECS)}, "
                         "'ppo', 'ppo:PATH' or 'sac:PATH'")


def make_agent(spec: str) -> HZDAgent | LearnedAgent:
    """The agent of a spec (see the module docstring)."""
    check_agent_spec(spec)
    return hzd_agent(HZD_SPECS[spec]) if spec in HZD_SPECS else load_agent(spec)
