"""The HZD controller over the gait library as an agent on observations.

:class:`GaitLibraryAgent` wraps :class:`~safety_filter.rabbit.library.GaitLibrary` (the
paper's remedy for its first failure mode: switching among periodic gaits at step
starts, by closed-loop rollouts) in stable-baselines3's ``predict`` interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from safety_filter.filter.wrapper import SafetyFilterWrapper
from safety_filter.rabbit.controller import HZDConfig, HZDController, HZDOutput
from safety_filter.rabbit.fastpath import CompiledOutput
from safety_filter.rabbit.library import GaitLibrary, LibraryGait, RolloutPlanner, shipped_library
from stepstone_gym import robot
from stepstone_gym.observation import DEFAULT_PREVIEW, DecodedObservation, ObservationLayout
from stepstone_gym.stones import StoneSequence

__all__ = ["GaitLibraryAgent", "LibraryGait", "RolloutPlanner", "share_plans",
           "shipped_library"]


class GaitLibraryAgent:
    """The HZD controller over a gait library, switching gaits at step starts.

    Same interface as :class:`~agents.hzd.HZDAgent` (``predict``, ``act``, ``last``;
    ``controller`` is the active gait's controller). It plans from the observation
    alone, never the payload or the environment: at each step start it rebuilds the
    target stone and the previewed next ones from the observation
    (:meth:`~stepstone_gym.observation.DecodedObservation.preview_stones`, the
    environment's profiles to the bit) and appends them to the stones it has seen, so
    the planner looks ahead at the stones the observation shows. It counts steps by
    the stance flag. Call :meth:`reset` before a new episode.

    ``GaitLibraryAgent()`` is the project's library agent, the same as
    ``make_agent("hzd-library")``: the paper's robust QP (certified bounds) over the
    shipped gaits.

    Args:
        entries: the library; the first entry is active before the first step. Default
            the shipped gaits (:func:`shipped_library`), with their calibrated bounds
            where ``config`` asks for them (robust, ``bounds="calibrated"``), else
            without (certified bounds come from the declared payload set, and the
            entries then match the safety filter's default backup, so they share plans).
        config: controller settings shared by all gaits; default the paper's robust QP.
        observe_payload: whether observations carry the payload (the agent ignores it).
        planner: rollout settings.
        compiled: use the compiled controllers and rollouts (:mod:`safety_filter.rabbit.fastpath`,
            the same results) where the configuration has them.
        preview: the environment's ``preview``, at least 1 and at least
            ``planner.horizon - 1`` (the planner's look-ahead beyond the target stone).

    Raises:
        ValueError: if ``preview`` is shorter than the planner's look-ahead.
    """

    def __init__(
        self, entries: Sequence[LibraryGait] | None = None, config: HZDConfig | None = None,
        observe_payload: bool = False, planner: RolloutPlanner | None = None,
        compiled: bool = True, preview: int = DEFAULT_PREVIEW,
    ) -> None:
        if entries is None:
            config = config or HZDConfig.paper()
            entries = shipped_library(robust=config.robust and config.bounds == "calibrated")
        self.library = GaitLibrary(entries, config, planner, compiled)
        self.layout = ObservationLayout(observe_payload=observe_payload, preview=preview)
        ahead = max(1, self.library.planner.horizon - 1)
        if self.layout.preview < ahead:
            raise ValueError(f"the planner looks {ahead} stones past the target "
                             f"(horizon {self.library.planner.horizon}): the observation "
                             f"must preview at least {ahead}, got preview={preview} (make "
                             f"the environment with preview={ahead} or more)")
        self.last: HZDOutput | CompiledOutput | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next observation starts step 0 on the first entry."""
        self.library.reset()
        self._stance: int | None = None
        self._seen: StoneSequence | None = None

    @property
    def stones(self) -> StoneSequence | None:
        """The stones observed so far this episode (None before the first observation)."""
        return self._seen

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
        if np.shape(obs) != (self.layout.size,):
            raise ValueError(
                f"the library agent reads observations of {self.layout.size} entries "
                f"(observe_payload={self.layout.observe_payload}, preview="
                f"{self.layout.preview}), got shape {np.shape(obs)}: make the environment "
                f"with preview={self.layout.preview}, or the agent with the environment's")
        d = self.layout.decode(obs)
        if int(d.stance) != self._stance:
            self._stance = int(d.stance)
            self.library.start_step(self._observe_stones(d), d.q, d.qd, d.stance)
        self.last = self.controller.control(d.q, d.qd, d.stance, d.window)
        return self.last

    def _observe_stones(self, d: DecodedObservation) -> StoneSequence:
        """The stones seen before this step, then the target and the previewed ones.

        The planner indexes the sequence by the step number (the target is stone
        ``len(choices)``).
        """
        k, seen = len(self.choices), self._seen
        steps, half_widths = (seen.steps[:k], seen.half_widths[:k]) if seen else ((), ())
        shown = d.preview_stones()
        self._seen = StoneSequence(steps=steps + shown.steps,
                                   half_widths=half_widths + shown.half_widths)
        return self._seen

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Normalized torques for one observation (layout.size,), like :meth:`HZDAgent.predict`.

        Returns:
            (action, None): action (4,), float32, in [-1, 1].
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim != 1:
            raise ValueError("the library agent is stateful: one observation at a time")
        return (self.act(obs).u / robot.U_MAX).astype(np.float32), None


def share_plans(agent: Any, env: gymnasium.Env) -> bool:
    """Let an agent's gait library and the environment's safety filter share their plans.

    The filter's backup (:class:`~safety_filter.rabbit.library.GaitLibrary`) plans every step
    from the same observed state as a library agent, or a residual policy's library
    base, would: with one :class:`~safety_filter.rabbit.library.PlanMemo` the second planning
    of a step is a lookup (:meth:`GaitLibrary.share_plans`). Call it after the agent's
    (or base's) construction for the episode.

    Args:
        agent: a :class:`GaitLibraryAgent`, or anything whose ``base`` is one (the
            residual wrapper, a residual :class:`~agents.learned.LearnedAgent`).
        env: the environment, possibly wrapped in a :class:`SafetyFilterWrapper`.

    Returns:
        Whether they share plans: False without a library, without a filter, or for a
        library of another definition than the filter's backup.
    """
    library = getattr(agent, "library", None)
    if not isinstance(library, GaitLibrary):
        library = getattr(getattr(agent, "base", None), "library", None)
    if not isinstance(library, GaitLibrary):
        return False
    while isinstance(env, gymnasium.Wrapper):
        if isinstance(env, SafetyFilterWrapper):
            return library.share_plans(env.filter.library)
        env = env.env
    return False
