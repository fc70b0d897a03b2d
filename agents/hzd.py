"""The HZD controller as an agent on observations: the paper's baseline.

:class:`HZDAgent` wraps :class:`~safety_filter.rabbit.controller.HZDController` (input-output
linearization on a periodic gait + the robust time-varying CBF-CLF-QP of the paper) in
stable-baselines3's ``predict`` interface, reading the state from the observation.
"""

from __future__ import annotations

import numpy as np

from safety_filter.rabbit.controller import CONTROLLERS, HZDConfig, HZDController, HZDOutput
from safety_filter.rabbit.fastpath import CompiledOutput, make_controller
from safety_filter.rabbit.rows import RabbitUncertainty
from stepstone_gym import robot
from stepstone_gym.gait import Gait

__all__ = ["CONTROLLERS", "HZDAgent", "HZDConfig", "HZDController", "HZDOutput"]


class HZDAgent:
    """The HZD controller as an agent that reads observations (the paper's controller).

    Same interface as a stable-baselines3 model: ``predict(obs, deterministic=True)``
    returns ``(action, None)`` with actions normalized to [-1, 1] (= +/-150 N m). It
    needs no simulator state: the configuration, velocity, stance leg and stone window
    come from the observation (:mod:`stepstone_gym.observation`).

    Args:
        config: controller settings; default the paper's unified robust QP
            (footstep, contact, torque, robust).
        uncertainty: bounds for the robust QP; default the shipped calibration.
        observe_payload: whether the environment's observations carry the payload.
        controller: an existing controller to wrap instead (then config, uncertainty,
            gait and compiled are ignored).
        gait: the controller's gait; default the shipped one.
        compiled: use the compiled controller (:mod:`safety_filter.rabbit.fastpath`, the same
            results) where the configuration has one.
        preview: the environment's stone preview (the observation's length); default
            the environment's (2). The agent reads the current window only.
    """

    def __init__(
        self,
        config: HZDConfig | None = None,
        uncertainty: RabbitUncertainty | None = None,
        observe_payload: bool = False,
        controller: HZDController | None = None,
        gait: Gait | None = None,
        compiled: bool = True,
        preview: int | None = None,
    ) -> None:
        from stepstone_gym.observation import DEFAULT_PREVIEW, ObservationLayout

        if controller is None:
            config = config or HZDConfig.paper()
            if config.robust and config.bounds == "calibrated" and uncertainty is None:
                uncertainty = RabbitUncertainty.load()
            controller = make_controller(config, gait=gait, uncertainty=uncertainty,
                                         compiled=compiled)
        self.controller = controller
        self.layout = ObservationLayout(observe_payload=observe_payload,
                                        preview=DEFAULT_PREVIEW if preview is None else preview)
        self.last: HZDOutput | CompiledOutput | None = None

    @classmethod
    def paper(cls, controller: str = "robust", uncertainty: RabbitUncertainty | None = None,
              backend: str | None = None, gait: Gait | None = None,
              preview: int | None = None) -> HZDAgent:
        """The paper's unified QP (CLF, footstep ECBFs, contact, torque) on one gait.

        Args:
            controller: "robust" (the uncertainty bounds' worst case) or "nominal" (the
                same rows on the nominal model only).
            uncertainty: calibrated bounds of the robust QP (they belong to one gait);
                None: the certified bounds for payloads of 0-15 kg.
            backend: QP backend name; default DAQP.
            gait: the controller's gait; default the shipped one.
            preview: the environment's stone preview (default the environment's, 2).
        """
        config = HZDConfig.paper(controller, backend,
                                 "certified" if uncertainty is None else "calibrated")
        return cls(config, uncertainty=uncertainty if config.robust else None, gait=gait,
                   preview=preview)

    def act(self, obs: np.ndarray) -> HZDOutput | CompiledOutput:
        """Controller output (torques in N m and diagnostics) for one observation."""
        d = self.layout.decode(obs)
        window = d.window if self.controller.config.footstep else None
        self.last = self.controller.control(d.q, d.qd, d.stance, window)
        return self.last

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Normalized torques for an observation (layout.size,) or a batch (n, layout.size).

        Returns:
            (action, None): action (4,) or (n, 4), float32, in [-1, 1].
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim == 1:
            return (self.act(obs).u / robot.U_MAX).astype(np.float32), None
        actions = np.stack([self.act(o).u / robot.U_MAX for o in obs]).astype(np.float32)
        return actions, None
