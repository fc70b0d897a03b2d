"""Switching among periodic gaits from step to step (the remedy of the paper's Section 6).

The library works on states; :class:`agents.gait_library.GaitLibraryAgent` is the agent on
observations, and the safety filter (:mod:`safety_filter.filter.wrapper`) uses it as its backup
controller.

One nominal gait bounds the step lengths the footstep barriers can impose: a stone
much shorter than the gait's step is landed on, but the next step then starts far from
the periodic orbit and fails (the paper's first failure mode; "one potential solution
would be to switch from one walking gait to another"). :class:`GaitLibrary` holds
several gaits, each with its own robust CBF-CLF-QP (a
:class:`~safety_filter.rabbit.controller.HZDController`), and picks one at the start of every
step.

Selection (:func:`plan_by_rollout`): receding-horizon rollouts. The agent knows the
stones' motion profiles ``l_i^d(tau)`` (the paper's time-varying barriers are built
from them) and the *declared* payload set of its uncertainty bounds, not the payload.
At a step start it simulates, on the rigid hybrid model of each end of the declared set
(0 and 15 kg for the shipped bounds), the closed loop of its own controllers over the
next ``horizon`` stones for every plan "gait g now, gait g' afterwards", and scores a
plan by its smallest landing margin over both models. The shipped gait is kept while
one of its plans lands every previewed stone on both models; otherwise the best plan's
first gait runs this step. Only robust landings count: a plan that works for the
nominal robot but not for the heaviest declared one is rejected.

Shared plans (:meth:`GaitLibrary.share_plans`): a residual policy's base and the safety
filter's backup are two libraries of the same definition that plan the same step from
the same observed state and stones; sharing one :class:`PlanMemo` makes the second
one reuse the first one's plan instead of simulating it again. The key is the exact
input (state, stones over the horizon; only libraries of one definition share a memo)
and a plan is a function of it alone: every rollout step starts its QP cold (:func:`_rollout_step`),
so the plan does not depend on the rollouts a library ran before.

Simpler rules that fit each gait's step length to the previewed windows (at the orbit's
step duration, or scaled by the phase rate) were tried and do not pass the paper's
stones at 15 kg: the switch that is needed (before stone 4, whose window is long) is
only visible through its effect two steps later.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, replace
from importlib import resources

import numpy as np

from safety_filter.core.robust_qp import FilterStatus
from safety_filter.rabbit import fastpath
from safety_filter.rabbit.controller import HZDConfig, HZDController
from safety_filter.rabbit.fastpath import CompiledHZDController
from safety_filter.rabbit.rows import RabbitUncertainty
from stepstone_gym.family import GaitFamily, load_family
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.hybrid import FAILURES, HybridSimulator
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneSequence

# The shipped library: (gait file in stepstone_gym/data, uncertainty file in
# safety_filter/data); the first entry is the shipped gait, where episodes start.
LIBRARY_FILES = (
    ("gait.json", "rabbit_uncertainty.json"),
    ("gait_l038.json", "rabbit_uncertainty_l038.json"),
    ("gait_l036.json", "rabbit_uncertainty_l036.json"),
)
FAILED = -1.0  # score of a rollout that falls, slips or does not land in time, m
# A rollout step that lands but needed slack on some tick scores its margin minus this:
# below every certified landing, above every failure (margins are within +-0.5 m).
UNCERTIFIED_PENALTY = 0.5  # m


@dataclass(frozen=True)
class LibraryGait:
    """One gait of the library.

    Attributes:
        gait: the periodic gait.
        uncertainty: bounds calibrated on this gait's tube (robust controllers), or None.
    """

    gait: Gait
    uncertainty: RabbitUncertainty | None


def shipped_library(robust: bool = True) -> tuple[LibraryGait, ...]:
    """The shipped gaits (0.425, 0.380 and 0.360 m steps) with their 0-15 kg bounds.

    Args:
        robust: load the uncertainty bounds (else the entries carry None).
    """
    entries = []
    for gait_file, unc_file in LIBRARY_FILES:
        gait = Gait.from_dict(json.loads(
            (resources.files("stepstone_gym") / "data" / gait_file).read_text()))
        unc = (RabbitUncertainty.from_dict(json.loads(
            (resources.files("safety_filter.rabbit") / "data" / unc_file).read_text()))
               if robust else None)
        entries.append(LibraryGait(gait, unc))
    return tuple(entries)


def family_library(family: GaitFamily | None = None) -> tuple[LibraryGait, ...]:
    """The shipped gait, then the gait family's members, as library entries.

    The entries carry no calibrated bounds: the certified bounds are per state and
    cover every gait (no calibration per member). Plan it with
    :data:`FAMILY_PLANNER`, which rolls out the members nearest each window.

    Args:
        family: the family (default: the shipped one, :func:`load_family`).
    """
    family = family or load_family()
    return (LibraryGait(load_gait(), None),
            *(LibraryGait(gait, None) for gait in family.members))


@dataclass(frozen=True)
class RolloutPlanner:
    """Settings of the rollout selection (:func:`plan_by_rollout`).

    Attributes:
        horizon: stones looked ahead, the current one included.
        payloads: payload masses of the planning models, kg; None: the ends of the
            controllers' declared payload set (nominal only without bounds).
        max_step_time: a rollout step that has not landed after this long fails, s.
        keep_margin: the first entry is kept while one of its plans lands every
            previewed stone at least this far inside its window, m.
        certified: a rollout step whose controller needed slack on some tick (its QP
            relaxed) scores below every step that landed without (by
            ``UNCERTIFIED_PENALTY``): the plan chosen is, where one exists, one the
            robust QP carries without relaxing any row, on every planning model.
        candidates: how many entries are rolled out per step (None: every entry, the
            first one first): the ones whose nominal step (the orbit's step length and
            duration, :func:`nominal_misfit`) lands nearest the centre of the step's
            window, nearest first, and for the rest of the horizon the ones nearest the
            next step's window. A broad library (a gait family's members) is planned at
            the cost of a few entries.
        widen: where no plan among the ``candidates`` nearest entries lands every
            previewed stone (the best score is below 0), the search is run again over
            the ``widen`` nearest (None: no second search). The nominal rule ranks the
            entries by the orbit's step alone; a step that starts off the orbit (faster,
            slower, a heavier payload) lands elsewhere, so the entries a few positions
            farther are tried before the step is declared unverified. It costs a
            second search only on the steps the first one could not verify.
    """

    horizon: int = 3
    payloads: tuple[float, ...] | None = None
    max_step_time: float = 1.0
    keep_margin: float = 0.0
    certified: bool = True
    candidates: int | None = None
    widen: int | None = None

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError("horizon must be >= 1")
        if self.candidates is not None and self.candidates < 1:
            raise ValueError("candidates must be >= 1 (or None: every entry)")
        if self.widen is not None and (self.candidates is None or self.widen <= self.candidates):
            raise ValueError("widen must exceed candidates (a number of entries)")
        if self.payloads is not None and (not self.payloads or min(self.payloads) < 0.0):
            raise ValueError("payloads must be a non-empty set of masses >= 0")
        if not self.max_step_time > 0.0:
            raise ValueError("max_step_time must be > 0")


#: The family library's planner: the three members nearest each window (nine plans),
#: and where none of those plans is verified the six nearest (members are 2.5 cm
#: apart: three on either side of the window's centre reach +-7.5 cm, the landing shift
#: of a step that starts 0.15 m/s off the orbit's speed in its 0.5 s).
FAMILY_PLANNER = RolloutPlanner(candidates=3, widen=6)


def _rollout_step(ctrl: HZDController, sim: HybridSimulator, stones: StoneSequence,
                  step: int, planner: RolloutPlanner) -> float:
    """Run one step from the simulator's state; its score, m (see RolloutPlanner).

    The landing margin (min distance to a window edge), less ``UNCERTIFIED_PENALTY``
    if the controller relaxed a row on some tick (with ``planner.certified``), or
    FAILED. The controller's QP starts cold: the score is a function of the state, the
    stones and the controller alone, whatever rollouts it ran before.
    """
    ctrl.qp.cold_start()
    relaxed = False
    while sim.tau < planner.max_step_time:
        out = ctrl.control(sim.q, sim.qd, sim.stance, stones.window(step, sim.tau))
        relaxed |= out.qp.status is not FilterStatus.OPTIMAL
        res = sim.step(out.u)
        if res.failure is not None:
            return FAILED
        if res.touchdown is not None:
            w = stones.window(step, res.touchdown.duration)
            length = res.touchdown.step_length
            margin = min(length - w.l_min, w.l_max - length)
            return margin - UNCERTIFIED_PENALTY if planner.certified and relaxed else margin
    return FAILED


def _compiled_rollout_step(ctrl: CompiledHZDController, sim: HybridSimulator,
                           stones: StoneSequence, step: int, planner: RolloutPlanner) -> float:
    """:func:`_rollout_step` as one compiled call.

    (:func:`safety_filter.rabbit.fastpath.rollout_step`.)

    The same score and the same simulator state after the step, to the bit. The call
    releases the GIL: rollouts on different simulators with different controllers run
    concurrently in threads.
    """
    ctrl.qp.cold_start()  # the packed warm starts are the QP's own arrays
    row, half_width = stones.packed.step(step)
    code, score, q, qd, stance, t, step_start, foot_x, landed, failure = fastpath.rollout_step(
        sim.q, sim.qd, int(sim.stance), sim.t, sim.step_start, sim.foot_x, row, half_width,
        planner.max_step_time, FAILED,
        UNCERTIFIED_PENALTY if planner.certified else 0.0, sim.config.packed,
        *sim.model.packed, *ctrl.model.packed, *ctrl.packed)
    sim.q, sim.qd, sim.stance, sim.t, sim.step_start, sim.foot_x = (
        q, qd, Leg(stance), t, step_start, foot_x)
    sim.steps += landed
    sim.failure = FAILURES[failure]
    if code < 0:  # where the Python rollout raises: raise its exception
        ctrl.raise_error(code, q, qd, sim.stance, stones.window(step, sim.tau))
    return score


def step_rollout(controllers: Sequence[HZDController]
                 ) -> Callable[[HZDController, HybridSimulator, StoneSequence, int,
                                RolloutPlanner], float]:
    """The one-step rollout for these controllers: one compiled call when all are compiled.

    Either runs one step from the simulator's state and returns its score, m (see
    :class:`RolloutPlanner`), leaving the simulator after the step; both give the same
    score and state to the bit.
    """
    compiled = all(isinstance(c, CompiledHZDController) for c in controllers)
    return _compiled_rollout_step if compiled else _rollout_step


_POOL: tuple[int, ThreadPoolExecutor] | None = None


def rollout_pool() -> ThreadPoolExecutor | None:
    """This process's threads for the planning models' concurrent rollouts (None: 1 CPU).

    Made on first use in each process (a pool does not survive a fork).
    """
    global _POOL
    workers = os.cpu_count() or 1
    if workers < 2:
        return None
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=workers,
                                                 thread_name_prefix="rollouts"))
    return _POOL[1]


def nominal_misfit(gaits: Sequence[Gait], stones: StoneSequence, step: int) -> np.ndarray:
    """How far each gait's nominal step lands from the centre of a step's window, m.

    A gait's nominal step is its verified orbit's (``info["verification"]``: step length
    and duration); the window is the one at that duration, so a moving stone is met
    where it will be.

    Returns:
        ``|step length - window centre|`` per gait, (len(gaits),) m.
    """
    misfit = np.empty(len(gaits))
    for i, gait in enumerate(gaits):
        try:
            v = gait.info["verification"]
            length, duration = float(v["step_length_m"]), float(v["step_duration_s"])
        except KeyError as err:
            raise ValueError("candidate selection needs verified gaits "
                             f"(info['verification'] lacks {err})") from err
        misfit[i] = abs(length - stones.window(step, duration).center)
    return misfit


class _PlanRollouts:
    """The rollouts of :func:`plan_by_rollout`'s plans from one step start (its arguments).

    Each model's rollout of a gait on the first stone is simulated once and kept: every
    plan with that first gait goes on from the state it ends in.

    Raises:
        ValueError: as :func:`plan_by_rollout`.
    """

    def __init__(self, controllers: Sequence[Sequence[HZDController]],
                 sims: Sequence[HybridSimulator], stones: StoneSequence, step: int,
                 q: np.ndarray, qd: np.ndarray, stance: Leg, planner: RolloutPlanner,
                 pool: Executor | None) -> None:
        if len(controllers) != len(sims):
            raise ValueError(f"controllers must hold one sequence per planning model "
                             f"({len(sims)}), got {len(controllers)}")
        if pool is not None and len({id(c) for ctrls in controllers for c in ctrls}) != sum(
                len(ctrls) for ctrls in controllers):
            raise ValueError("concurrent rollouts need each model's own controllers")
        self.controllers, self.sims, self.stones, self.step = controllers, sims, stones, step
        self.q, self.stance, self.planner, self.pool = q, stance, planner, pool
        self.last = min(step + planner.horizon, len(stones))
        self.rollout = step_rollout([c for ctrls in controllers for c in ctrls])
        self.first: dict[tuple[int, int], tuple[float, tuple]] = {}  # (g, model) -> this step
        # The rollouts start from the observed state made consistent with the rigid model:
        # the plastic impact of the stance foot removes what velocity it still has (none on
        # the hybrid physics; MuJoCo's soft contact observes the step start mid-impact).
        self.starts = [sim.model.impact(q, qd, stance).qd_plus for sim in sims]

    def model_score(self, i: int, g: int, g2: int, bound: float) -> float:
        """Model i's part of plan (g, g2): its smallest margin (or the one reached below bound)."""
        sim, ctrls, stones, planner = self.sims[i], self.controllers[i], self.stones, self.planner
        if (g, i) not in self.first:
            sim.reset(self.q, self.starts[i], self.stance)
            m0 = self.rollout(ctrls[g], sim, stones, self.step, planner)
            self.first[g, i] = m0, (sim.q.copy(), sim.qd.copy(), sim.stance)
        m0, start = self.first[g, i]
        worst = m0
        if worst < bound or m0 < 0.0:
            return worst
        sim.reset(*start)
        for j in range(self.step + 1, self.last):
            m = self.rollout(ctrls[g2], sim, stones, j, planner)
            worst = min(worst, m)
            if worst < bound or m < 0.0:
                break
            sim.reset(sim.q.copy(), sim.qd.copy(), sim.stance)
        return worst

    def plan_score(self, g: int, g2: int, bound: float) -> float:
        """The plan's score, or once it drops below ``bound`` the margin it reached."""
        models = range(len(self.sims))
        if self.pool is not None:
            return min(self.pool.map(lambda i: self.model_score(i, g, g2, bound), models))
        worst = np.inf
        for i in models:
            worst = min(worst, self.model_score(i, g, g2, bound))
            if worst < bound:
                break
        return worst


def model_plan_scores(controllers: Sequence[Sequence[HZDController]],
                      sims: Sequence[HybridSimulator], stones: StoneSequence, step: int,
                      q: np.ndarray, qd: np.ndarray, stance: Leg,
                      planner: RolloutPlanner) -> np.ndarray:
    """Every plan's exact score on each planning model, m (FAILED: a miss).

    The planner's search (:func:`plan_by_rollout`) keeps only the best plan's score over
    the models and abandons plans that cannot win; this scores every plan in full on
    every model, to check what the models claim of payloads between them
    (:mod:`agents.experiments.payloads`). Arguments as :func:`plan_by_rollout`'s.

    Returns:
        Scores, (len(sims), n, n): model, this step's entry, the later steps' entry.
    """
    plans = _PlanRollouts(controllers, sims, stones, step, q, qd, stance, planner, None)
    n = len(controllers[0])
    return np.array([[[plans.model_score(i, g, g2, -np.inf) for g2 in range(n)]
                      for g in range(n)] for i in range(len(sims))])


def nearest_entries(gaits: Sequence[Gait], stones: StoneSequence, step: int,
                    m: int) -> list[int]:
    """The ``m`` gaits whose nominal step lands nearest step ``step``'s window.

    Nearest first, ties in the library's order (:func:`nominal_misfit`).
    """
    return np.argsort(nominal_misfit(gaits, stones, step), kind="stable")[:m].tolist()


def plan_by_rollout(
    controllers: Sequence[Sequence[HZDController]], sims: Sequence[HybridSimulator],
    stones: StoneSequence, step: int, q: np.ndarray, qd: np.ndarray, stance: Leg,
    planner: RolloutPlanner, pool: Executor | None = None,
    candidates: tuple[Sequence[int], Sequence[int]] | None = None,
    widened: tuple[Sequence[int], Sequence[int]] | None = None,
) -> tuple[int, np.ndarray]:
    """Gait for the step that starts, by closed-loop rollouts on the planning models.

    Plan (g, g') runs gait g on stone ``step`` and g' on the rest of the horizon; each
    plan is simulated with the controllers themselves on every planning model. Its
    score is its smallest landing margin over models and stones (a miss ends the
    rollout). The first entry's plans are tried first; the first entry is kept as soon
    as one scores at least ``planner.keep_margin`` (the other plans are then not
    simulated); otherwise the best plan's first gait is chosen. A plan whose margin
    falls below the best complete score so far is abandoned (it cannot win): its entry
    holds the margin it had reached, an upper bound of its score.

    Every rollout step starts its controller's QP cold, so a plan's score does not
    depend on the order in which plans and models are simulated: with ``pool`` the
    models' rollouts of a plan run concurrently and the choice, and every complete
    score, are those of the sequential search (an abandoned plan may hold a lower upper
    bound, its models having run on concurrently).

    Args:
        controllers: the rollouts' controllers, for each planning model one per library
            entry, (len(sims), n); with ``pool`` each model's controllers must be its
            own objects.
        sims: one simulator per planning model.
        stones: the stone profiles.
        step: index of the step that starts.
        q: qpos at the step start, (7,).
        qd: qvel at the step start, (7,).
        stance: the stance leg.
        planner: the settings.
        pool: runs the models' rollouts of a plan concurrently (compiled controllers,
            whose rollouts release the GIL); None: one model after the other.
        candidates: the entries tried on this step (the first one is kept as the
            first entry is) and on the rest of the horizon; None: every entry, both.
        widened: tried as ``candidates`` are where no plan of theirs scores >= 0
            (``RolloutPlanner.widen``), the plans already simulated not again (their
            scores are exact, or upper bounds below the best, which cannot win).

    Returns:
        The chosen entry and the scores of the simulated plans, (n, n) (NaN: not run;
        abandoned plans: an upper bound below the best score).

    Raises:
        ValueError: ``controllers`` is not one sequence per simulator, or shares a
            controller between models while ``pool`` is given.
    """
    plans = _PlanRollouts(controllers, sims, stones, step, q, qd, stance, planner, pool)
    n = len(controllers[0])

    # Branch and bound: a plan's score only falls as it is simulated further, so one
    # that drops below the best complete score cannot win and is abandoned there.
    score = np.full((n, n), np.nan)
    best = -np.inf
    for stage, (now, after) in enumerate(
            [candidates or (range(n), range(n)), *([widened] if widened else [])]):
        if stage and np.nanmax(score) >= 0.0:  # the first search verified a plan
            break
        for g2 in (g2 for g2 in after if np.isnan(score[now[0], g2])):
            score[now[0], g2] = plans.plan_score(now[0], g2, best)
            if score[now[0], g2] >= planner.keep_margin:
                return now[0], score
            best = max(best, score[now[0], g2])
        for g, g2 in ((g, g2) for g in now[1:] for g2 in after if np.isnan(score[g, g2])):
            score[g, g2] = plans.plan_score(g, g2, best)
            best = max(best, score[g, g2])
    return int(np.unravel_index(np.nanargmax(score), score.shape)[0]), score


class PlanMemo:
    """The last few plans of the libraries that share it (:meth:`GaitLibrary.share_plans`).

    Args:
        size: plans kept (the oldest is dropped first), >= 1.
    """

    def __init__(self, size: int = 8) -> None:
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"size must be an int >= 1, got {size!r}")
        self.size = size
        self._plans: OrderedDict[Hashable, tuple[int, np.ndarray]] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> tuple[int, np.ndarray] | None:
        """The plan (choice, scores copy) stored under ``key``, or None (a miss)."""
        plan = self._plans.get(key)
        if plan is None:
            self.misses += 1
            return None
        self.hits += 1
        return plan[0], plan[1].copy()

    def put(self, key: Hashable, choice: int, scores: np.ndarray) -> None:
        """Store a plan under ``key``."""
        self._plans[key] = (choice, scores.copy())
        while len(self._plans) > self.size:
            self._plans.popitem(last=False)


class GaitLibrary:
    """The HZD controller over a gait library, switching gaits at step starts (on states).

    Holds one controller per gait (the live ones, and twins for the rollouts on each
    planning model, so that planning leaves the live QPs' warm starts untouched and the
    models' rollouts can run concurrently) and the planning models. Call
    :meth:`start_step` when a step starts, then :attr:`controller` for that step's
    gait. It knows the stone profiles it is given and the declared payload set, never
    the payload.

    Args:
        entries: the library; the first entry is active before the first step.
        config: controller settings shared by all gaits; default the paper's robust QP.
        planner: rollout settings.
        compiled: use the compiled controllers (:mod:`safety_filter.rabbit.fastpath`, the same
            results) where the configuration has them, for the live ticks and the
            rollouts.
        concurrent: run the planning models' rollouts in threads (:func:`rollout_pool`;
            compiled rollouts only, the same plans).

    Attributes:
        concurrent: whether the planning models' rollouts run in threads (False where
            the rollouts are not compiled or there is one model); may be switched off.
        memo: the plans shared with other libraries (:meth:`share_plans`), or None.
        plan_verified: whether this step's plan lands every previewed stone on every
            planning model (its best score is >= 0: with the planner's ``certified``,
            without a relaxed tick); None where no plan was made this step (one gait,
            past the last stone, or before the first step).
    """

    def __init__(self, entries: Sequence[LibraryGait], config: HZDConfig | None = None,
                 planner: RolloutPlanner | None = None, compiled: bool = True,
                 concurrent: bool = True) -> None:
        if not entries:
            raise ValueError("the library needs at least one gait")
        config = config or HZDConfig.paper()
        if not config.footstep:
            raise ValueError("gait selection needs the footstep constraints")
        self.entries = tuple(entries)
        self.config = config
        self.planner = planner = planner or RolloutPlanner()

        def controllers() -> tuple[HZDController, ...]:
            return tuple(fastpath.make_controller(config, gait=e.gait, uncertainty=e.uncertainty,
                                                  compiled=compiled) for e in self.entries)

        self.controllers = controllers()
        payloads = planner.payloads
        if payloads is None:  # the ends of the declared payload set (nominal without one)
            declared = self.controllers[0].constraints.bounds
            payloads = tuple(declared.payload_range) if declared is not None else (0.0,)
        self._sims = []
        for mass in dict.fromkeys(payloads):
            model = RabbitModel()
            model.set_payload(mass)
            self._sims.append(HybridSimulator(model))
        self._plan_controllers = tuple(controllers() for _ in self._sims)
        self.concurrent = concurrent and len(self._sims) > 1 and all(
            isinstance(c, CompiledHZDController) for c in self.controllers)
        # What a plan depends on besides the state and the stones (share_plans).
        # (a contact model of None is the rigid one: the same plans)
        self.definition = (replace(config, contact_model=config.stance_contact), planner,
                           tuple(payloads), tuple(
            (e.gait.alpha.tobytes(), e.gait.theta_plus, e.gait.theta_minus,
             None if e.uncertainty is None else json.dumps(e.uncertainty.to_dict()))
            for e in self.entries))
        self.memo: PlanMemo | None = None
        self.reset()

    def share_plans(self, other: GaitLibrary) -> bool:
        """Plan through one :class:`PlanMemo` with ``other`` (module docstring).

        Returns:
            Whether the two share plans now: only libraries of the same definition
            (gaits, bounds, controller settings, planner, planning models) do.
        """
        if other.definition != self.definition:
            return False
        if other.memo is None:
            other.memo = PlanMemo()
        self.memo = other.memo
        return True

    def reset(self) -> None:
        """Forget the episode: the next step is step 0, on the first entry, QPs cold.

        The live controllers' warm starts are a new library's (every rollout starts its
        own cold), so the next episode does not depend on the ones before it; the
        shared :attr:`memo` stays (a plan is a function of its key).
        """
        for ctrl in self.controllers:
            ctrl.qp.cold_start()
        self.active = 0
        self.choices: list[int] = []
        self.scores: list[np.ndarray] = []
        self.plan_verified: bool | None = None

    def _candidates(self, stones: StoneSequence, step: int, m: int | None
                    ) -> tuple[list[int], list[int]] | None:
        """The ``m`` entries the planner tries on ``step`` and after it (None: all)."""
        if m is None or m >= len(self.entries):
            return None
        gaits = [e.gait for e in self.entries]
        return (nearest_entries(gaits, stones, step, m),
                nearest_entries(gaits, stones, min(step + 1, len(stones) - 1), m))

    def _plan(self, stones: StoneSequence, k: int, q: np.ndarray, qd: np.ndarray,
              stance: Leg) -> tuple[int, np.ndarray]:
        """Step ``k``'s plan: the nearest candidates, widened where none is verified."""
        widen = self.planner.widen
        return plan_by_rollout(self._plan_controllers, self._sims, stones, k, q, qd, stance,
                               self.planner, rollout_pool() if self.concurrent else None,
                               self._candidates(stones, k, self.planner.candidates),
                               None if widen is None else self._candidates(stones, k, widen))

    @property
    def simulators(self) -> tuple[HybridSimulator, ...]:
        """The planning models' simulators, one per payload of the planner."""
        return tuple(self._sims)

    @property
    def plan_controllers(self) -> tuple[tuple[HZDController, ...], ...]:
        """The rollouts' controllers: for each planning model one per library entry."""
        return self._plan_controllers

    @property
    def controller(self) -> HZDController:
        """The active gait's controller."""
        return self.controllers[self.active]

    def start_step(self, stones: StoneSequence, q: np.ndarray, qd: np.ndarray,
                   stance: Leg) -> int:
        """Plan the gait of the step that starts now (step ``len(self.choices)``).

        Args:
            stones: the stone profiles (the planner previews the next ones).
            q: qpos at the step start, (7,).
            qd: qvel, (7,).
            stance: the new stance leg.

        Returns:
            The chosen entry (also :attr:`active`).
        """
        k = len(self.choices)
        if k < len(stones) and len(self.entries) > 1:
            key = None
            if self.memo is not None:
                ahead = range(k, min(k + self.planner.horizon, len(stones)))
                # Only libraries of one definition share a memo: it needs no place here.
                key = (np.asarray(q, float).tobytes(), np.asarray(qd, float).tobytes(),
                       int(stance),
                       tuple((stones.steps[j].packed(), stones.half_widths[j]) for j in ahead))
                plan = self.memo.get(key)
            if key is None or plan is None:
                plan = self._plan(stones, k, q, qd, stance)
                if key is not None:
                    self.memo.put(key, *plan)
            self.active, score = plan
        else:
            self.active, score = 0, np.full((len(self.entries),) * 2, np.nan)
        self.choices.append(self.active)
        self.scores.append(score)
        # Once per step, not per tick: the filter reports it on every tick of the step.
        self.plan_verified = (None if np.isnan(score).all() else
                              bool(np.nanmax(score) >= 0.0))
        return self.active
