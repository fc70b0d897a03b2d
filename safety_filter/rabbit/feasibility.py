"""Whether the gait library can walk a stone sequence: the feasibility tag of an episode.

A stone sequence is *feasible* from a start state when some gait plan (one library gait
per step, the same plan for every model: the agent does not know the payload) lands
every stone, on the rigid hybrid model at each end of the declared payload set (0 and
15 kg for the shipped bounds), with the library's own closed loop: the controllers of
:class:`~safety_filter.rabbit.library.GaitLibrary` and its one-step rollouts
(:func:`~safety_filter.rabbit.library.step_rollout`, one compiled call per step,
:func:`safety_filter.rabbit.fastpath.rollout_step`).

The search (:meth:`FeasibilityChecker.check`) is depth first over the steps, trying the
gaits in the library's order (the shipped gait first, as the library keeps it while it
works), a node's gait on every model before the next (a plan that misses on one model
is cut there), and ends at the first plan that lands the last stone. It is bounded by
branch and bound on a budget: at most ``width`` states are expanded per stone, so a
sequence of ``n`` stones costs at most ``n * width * gaits * models`` rollouts (180 for
ten stones, three gaits, two models), and a feasible one usually ``2 n``. Past the
budget a sequence counts as infeasible: the tag is exact for True (a plan was found and
simulated) and conservative for False.

A broad library (the gait family's members, :func:`feasibility_checker`) is searched on
the ``candidates`` entries whose nominal step lands nearest each stone's window
(:func:`~safety_filter.rabbit.library.nominal_misfit`), nearest first: the family's
planner's widened search (the six nearest, +-7.5 cm). What the tag decides is then
whether the *family's closed loop* walks the sequence, not whether RABBIT can: True is a
simulated plan of members; False says that no plan over those members was found within
the budget, which a gait outside the family, a transition between members within a
step, or a deeper search could still walk. It is evidence about the backup, never an
argument that a sequence is beyond the robot.

:class:`FeasibilityTag` is the environment wrapper: the tag of the drawn stones in
``info["feasible"]`` at reset and at every step, and, with ``reject_infeasible``, new
draws until a feasible sequence comes (from the environment's own ``np_random``, so
deterministic given the reset's seed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium
import numpy as np

from safety_filter.options import BACKUP_GAITS
from safety_filter.rabbit.controller import HZDConfig
from safety_filter.rabbit.library import (
    FAMILY_PLANNER,
    GaitLibrary,
    LibraryGait,
    RolloutPlanner,
    family_library,
    nearest_entries,
    shipped_library,
    step_rollout,
)
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneSequence
from stepstone_gym.validation import check_choice, check_int, check_number

__all__ = ["FeasibilityChecker", "FeasibilityConfig", "FeasibilityResult", "FeasibilityTag",
           "feasibility_checker"]

State = tuple[np.ndarray, np.ndarray, Leg]
"""A planning model's state at a step start: qpos (7,), qvel (7,), stance leg."""


@dataclass(frozen=True)
class FeasibilityConfig:
    """Settings of the feasibility search.

    Attributes:
        width: states expanded per stone at most (the search's budget), >= 1.
        max_step_time: a step that has not landed after this long fails, s.
        certified: count only landings on which no QP tick relaxed a row (else any
            landing in the window counts, as the environment's success does).
        payloads: payload masses of the planning models, kg; None: the ends of the
            controllers' declared payload set.
        candidates: the entries tried on each stone, the ones whose nominal step lands
            nearest its window, nearest first (None: every entry, in the library's
            order).
    """

    width: int = 3
    max_step_time: float = 1.0
    certified: bool = False
    payloads: tuple[float, ...] | None = None
    candidates: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", check_int("width", self.width, minimum=1))
        if self.candidates is not None:
            object.__setattr__(self, "candidates",
                               check_int("candidates", self.candidates, minimum=1))
        object.__setattr__(self, "max_step_time", check_number(
            "max_step_time", self.max_step_time, minimum=0.0, strict=True))
        if not isinstance(self.certified, bool):
            raise ValueError(f"certified must be a bool, got {self.certified!r}")
        if self.payloads is not None:
            masses = tuple(check_number(f"payloads[{i}]", m, minimum=0.0)
                           for i, m in enumerate(self.payloads))
            if not masses:
                raise ValueError("payloads must not be empty (None: the declared set's ends)")
            object.__setattr__(self, "payloads", masses)


class FeasibilityResult(NamedTuple):
    """The outcome of a search.

    Attributes:
        feasible: a plan landed every stone on every planning model.
        plan: the gait (library entry) per step of the plan found, or of the deepest
            partial plan when none was.
        margin: that plan's smallest landing margin over models and stones, m (NaN
            when not even the first stone was landed).
        reached: stones that plan landed on every model.
        rollouts: one-step rollouts simulated.
    """

    feasible: bool
    plan: tuple[int, ...]
    margin: float
    reached: int
    rollouts: int


class FeasibilityChecker:
    """The library's gaits and controllers, searching for a plan that lands every stone.

    Args:
        entries: the library (default: the shipped three gaits).
        config: the controllers' settings (default: the paper's robust QP, the compiled
            path).
        settings: the search's settings.
    """

    def __init__(self, entries: Sequence[LibraryGait] | None = None,
                 config: HZDConfig | None = None,
                 settings: FeasibilityConfig | None = None) -> None:
        self.settings = settings = settings or FeasibilityConfig()
        self.planner = RolloutPlanner(horizon=1, payloads=settings.payloads,
                                      max_step_time=settings.max_step_time,
                                      certified=settings.certified)
        self.library = GaitLibrary(entries or shipped_library(robust=False), config,
                                   self.planner)
        self._rollout = step_rollout(self.library.controllers)

    def check(self, stones: StoneSequence, q: np.ndarray, qd: np.ndarray,
              stance: Leg) -> FeasibilityResult:
        """Search for a gait plan over all of ``stones`` from a step start.

        Args:
            stones: the stone profiles, every one to be landed.
            q: qpos at the start, (7,).
            qd: qvel at the start, (7,).
            stance: the stance leg.
        """
        sims = self.library.simulators
        # As the library plans: the start made consistent with the rigid model (the
        # stance foot's plastic impact removes what velocity it has).
        root = tuple((np.array(q, float), sim.model.impact(q, qd, stance).qd_plus, stance)
                     for sim in sims)
        n, width = len(stones), self.settings.width
        expanded = [0] * n
        rollouts = 0
        deepest: tuple[tuple[int, ...], float] = ((), math.nan)

        def land(states: tuple[State, ...], gait: int, step: int
                 ) -> tuple[tuple[State, ...], float] | None:
            """Gait ``gait`` on stone ``step`` from every model's state; None on a miss."""
            nonlocal rollouts
            after, worst = [], math.inf
            for sim, state in zip(sims, states, strict=True):
                sim.reset(*state)
                margin = self._rollout(self.library.controllers[gait], sim, stones, step,
                                       self.planner)
                rollouts += 1
                if margin < 0.0:
                    return None
                after.append((sim.q.copy(), sim.qd.copy(), sim.stance))
                worst = min(worst, margin)
            return tuple(after), worst

        def search(step: int, states: tuple[State, ...], plan: tuple[int, ...],
                   margin: float) -> bool:
            """Whether some continuation of ``plan`` lands stones ``step`` onwards."""
            nonlocal deepest
            if len(plan) > len(deepest[0]):
                deepest = (plan, margin)
            if step == n:
                return True
            if expanded[step] >= width:  # the budget of this stone is spent
                return False
            expanded[step] += 1
            for gait in self._order(stones, step):
                child = land(states, gait, step)
                if child is not None and search(step + 1, child[0], (*plan, gait),
                                                min(margin, child[1])):
                    return True
            return False

        feasible = search(0, root, (), math.inf)
        plan, margin = deepest
        return FeasibilityResult(feasible=feasible, plan=plan,
                                 margin=margin if plan else math.nan, reached=len(plan),
                                 rollouts=rollouts)


    def _order(self, stones: StoneSequence, step: int) -> list[int]:
        """The entries tried on stone ``step``, in the order they are tried."""
        m = self.settings.candidates
        n = len(self.library.entries)
        if m is None or m >= n:
            return list(range(n))
        return nearest_entries([e.gait for e in self.library.entries], stones, step, m)


def feasibility_checker(gaits: str = "library") -> FeasibilityChecker:
    """The tag's search over the backup's gaits (``FilterConfig.gaits``).

    Args:
        gaits: ``"library"`` (the shipped three, every one on every stone) or
            ``"family"`` (the gait family's members, the ``FAMILY_PLANNER.widen``
            nearest each window).
    """
    check_choice("gaits", gaits, BACKUP_GAITS)
    if gaits == "family":
        return FeasibilityChecker(family_library(),
                                  settings=FeasibilityConfig(candidates=FAMILY_PLANNER.widen))
    return FeasibilityChecker()


class FeasibilityTag(gymnasium.Wrapper):
    """``info["feasible"]``: whether the episode's stones are feasible for the library.

    At reset the wrapper runs :meth:`FeasibilityChecker.check` on the drawn stones
    (``env.unwrapped.stones``; for an unbounded sequence the stones drawn at reset)
    from the observed start state, and adds to the reset info ``"feasible"`` (bool),
    ``"feasibility_draws"`` (draws this reset took, >= 1), ``"feasibility_seconds"``
    (the reset's wall time, draws and tags included, s) and ``"feasibility"`` (the last
    draw's :class:`FeasibilityResult` as a dict); every step's info carries
    ``"feasible"``.

    Args:
        env: a ``RabbitStones`` environment (possibly wrapped).
        reject_infeasible: redraw (reset again, without a seed: the environment's own
            ``np_random`` goes on, so the episode is a function of the first reset's
            seed) until the stones are feasible.
        max_draws: draws per reset at most, >= 1, with ``reject_infeasible``.
        checker: the search (default: the shipped library's,
            :class:`FeasibilityChecker`).

    Raises:
        RuntimeError: at reset, when ``max_draws`` draws were all infeasible.
    """

    def __init__(self, env: gymnasium.Env, reject_infeasible: bool = False, max_draws: int = 20,
                 checker: FeasibilityChecker | None = None) -> None:
        super().__init__(env)
        if not isinstance(reject_infeasible, bool):
            raise ValueError(f"reject_infeasible must be a bool, got {reject_infeasible!r}")
        self.reject_infeasible = reject_infeasible
        self.max_draws = check_int("max_draws", max_draws, minimum=1)
        self.checker = checker or FeasibilityChecker()
        self.feasible: bool | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        """Reset, tag the stones, and with ``reject_infeasible`` redraw until feasible."""
        start = time.perf_counter()
        obs, info = self.env.reset(seed=seed, options=options)
        draws = 1
        result = self._check(obs)
        while self.reject_infeasible and not result.feasible:
            if draws >= self.max_draws:
                raise RuntimeError(
                    f"FeasibilityTag: no feasible stone sequence in {self.max_draws} draws "
                    f"(the last reached {result.reached} of {len(self.env.unwrapped.stones)} "
                    "stones): raise max_draws or pick an easier scenario")
            obs, info = self.env.reset(options=options)
            draws += 1
            result = self._check(obs)
        self.feasible = result.feasible
        return obs, {**info, "feasible": result.feasible, "feasibility_draws": draws,
                     "feasibility_seconds": time.perf_counter() - start,
                     "feasibility": result._asdict()}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the environment; the info carries ``"feasible"``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["feasible"] = self.feasible
        return obs, reward, terminated, truncated, info

    def _check(self, obs: np.ndarray) -> FeasibilityResult:
        """The tag of the current stones from the start in ``obs``."""
        base = self.env.unwrapped
        start = base.layout.decode(np.asarray(obs))
        return self.checker.check(base.stones, start.q, start.qd, start.stance)
