"""The paper's controllers with their options: :func:`hzd_agent`.

It sits below both its users, :mod:`agents.factory` (agents by spec) and
:mod:`agents.training.base` (the residual's base agent, built at every episode start by
the training stack and by :class:`~agents.learned.LearnedAgent`), and imports neither:
the factory imports the learned agent, so a builder kept in the factory would close an
import circle through the training base.
"""

from __future__ import annotations

from collections.abc import Sequence

from agents.gait_library import GaitLibraryAgent, LibraryGait, RolloutPlanner
from agents.hzd import HZDAgent, HZDConfig
from safety_filter.rabbit.contact import RIGID, contact_model
from safety_filter.rabbit.rows import RabbitUncertainty
from stepstone_gym.gait import Gait
from stepstone_gym.observation import DEFAULT_PREVIEW


def hzd_agent(controller: str = "robust", uncertainty: RabbitUncertainty | None = None,
              backend: str | None = None, gait: Gait | None = None,
              library: Sequence[LibraryGait] | None = None,
              bounds: str | None = None, compiled: bool = True,
              preview: int = DEFAULT_PREVIEW, physics: str = "hybrid",
              planner: RolloutPlanner | None = None) -> HZDAgent | GaitLibraryAgent:
    """The paper's unified QP (CLF, footstep ECBFs, contact, torque), robust or not.

    Args:
        controller: "robust" or "nominal".
        uncertainty: calibrated bounds of the robust QP on one gait (implies
            ``bounds="calibrated"``).
        backend: QP backend name (default: DAQP).
        gait: the controller's gait (default: the shipped one).
        library: switch among these gaits (:mod:`agents.gait_library`; with calibrated
            bounds, each gait's own, so ``uncertainty`` and ``gait`` are then ignored).
        bounds: "certified" (default without ``uncertainty``) or "calibrated" (the
            shipped calibration of the shipped gait when ``uncertainty`` is None).
        compiled: use the compiled controllers (:mod:`safety_filter.rabbit.fastpath`, the same
            results) where the configuration has them.
        preview: the environment's stone preview (the observations' length; the library
            agent plans on the stones it shows).
        physics: the environment's physics: its contact model writes the rows
            (:func:`~safety_filter.rabbit.contact.contact_model`; calibrated bounds keep
            the rigid rows they were sampled on).
        planner: the library's rollout settings (default :class:`RolloutPlanner`'s).

    Raises:
        ValueError: for a library with calibrated bounds that lacks some gait's bounds.
    """
    bounds = bounds or ("calibrated" if uncertainty is not None else "certified")
    calibrated = controller == "robust" and bounds == "calibrated"
    # Calibrated boxes were sampled on the rigid model's rows: they run with those.
    config = HZDConfig.paper(controller, backend, bounds,
                             RIGID if calibrated else contact_model(physics))
    if library is None:
        if calibrated and uncertainty is None:
            uncertainty = RabbitUncertainty.load()
        return HZDAgent(config, uncertainty=uncertainty if calibrated else None, gait=gait,
                        compiled=compiled, preview=preview)
    if calibrated and any(e.uncertainty is None for e in library):
        raise ValueError("a gait library with calibrated bounds needs them for every gait")
    entries = library if calibrated else [LibraryGait(e.gait, None) for e in library]
    return GaitLibraryAgent(entries, config, planner=planner, compiled=compiled,
                            preview=preview)
