"""The HZD controller over the gait library as an agent on observations.

:class:`GaitLibraryAgent` wraps :class:`~safety_filter.library.GaitLibrary` (the
paper's remedy for its first failure mode: switching among periodic gaits at step
starts, by closed-loop rollouts) in stable-baselines3's ``predict`` interface.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from safety_filter.controller import HZDConfig, HZDController, HZDOutput
from safety_filter.fastpath import CompiledOutput
from safety_filter.library import GaitLibrary, LibraryGait, RolloutPlanner, shipped_library
from stepstone_gym import robot
from stepstone_gym.observation import ObservationLayout
from stepstone_gym.stones import StoneSequence

__all__ = ["GaitLibraryAgent", "LibraryGait", "RolloutPlanner", "shipped_library"]


class GaitLibraryAgent:
    """The HZD controller over a gait library, switching gaits at step starts.

    Same interface as :class:`~agents.hzd.HZDAgent` (``predict``, ``act``, ``last``;
    ``controller`` is the active gait's controller). It reads the observation and the
    stone profiles it is given, never the payload; it counts steps by the stance flag.
    Call :meth:`reset` before a new episode.

    Args:
        entries: the library; the first entry is active before the first step.
        stones: the episode's stone profiles (the preview of the planner).
        config: controller settings shared by all gaits; default the paper's robust QP.
        observe_payload: whether observations carry the payload (the agent ignores it).
        planner: rollout settings.
        compiled: use the compiled controllers and rollouts (:mod:`safety_filter.fastpath`,
            the same results) where the configuration has them.
    """

    def __init__(
        self, entries: Sequence[LibraryGait], stones: StoneSequence,
        config: HZDConfig | None = None, observe_payload: bool = False,
        planner: RolloutPlanner | None = None, compiled: bool = True,
    ) -> None:
        self.library = GaitLibrary(entries, config, planner, compiled)
        self.stones = stones
        self.layout = ObservationLayout(observe_payload=observe_payload)
        self.last: HZDOutput | CompiledOutput | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next observation starts step 0 on the first entry."""
        self.library.reset()
        self._stance: int | None = None

    @property
    def entries(self) -> tuple[LibraryGait, ...]:
        """The library's gaits."""
        return self.library.entries

    @property
    def controllers(self) -> tuple[HZDController, ...]:
        """One controller per gait."""
        return self.library.controllers

    @property
    def controller(self) -> HZDController:
        """The active gait's controller."""
        return self.library.controller

    @property
    def choices(self) -> list[int]:
        """The gait chosen at each step so far."""
        return self.library.choices

    @property
    def scores(self) -> list[np.ndarray]:
        """The planner's scores at each step so far."""
        return self.library.scores

    def act(self, obs: np.ndarray) -> HZDOutput | CompiledOutput:
        """Controller output for one observation; plans the gait when a step starts."""
        d = self.layout.decode(obs)
        if int(d.stance) != self._stance:
            self._stance = int(d.stance)
            self.library.start_step(self.stones, d.q, d.qd, d.stance)
        self.last = self.controller.control(d.q, d.qd, d.stance, d.window)
        return self.last

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Normalized torques for one observation (24,), like :meth:`HZDAgent.predict`.

        Returns:
            (action, None): action (4,), float32, in [-1, 1].
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim != 1:
            raise ValueError("the library agent is stateful: one observation at a time")
        return (self.act(obs).u / robot.U_MAX).astype(np.float32), None
