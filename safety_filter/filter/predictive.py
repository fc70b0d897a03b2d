r"""Predictive authority's verifier: checks a policy's block on the backup's planning models.

The tube (:class:`~safety_filter.filter.authority.Tube`) gives a policy authority by the
backup's CLF value ``V``: none once ``V`` reaches the tube's level. The library's own
walk exceeds that level for much of each step, so a policy through the tube is
overridden on 0.89-1.00 of the ticks and can neither walk differently nor help where
the backup fails. Predictive authority (:class:`~safety_filter.filter.authority.
Predictive`: its acceptance rule, the argument of its guarantee and its limits) gives
authority by *verification* instead (model predictive shielding, Bastani et al. 2021;
the predictive safety filter of Wabersich and Zeilinger 2018), with the planner's own
models and rollouts; this module is the verification:

A *block* is ``verify_ticks`` ticks over which the policy's desired torque is held
(``hold="action"``: ``u_des`` itself; ``hold="deviation"``: its deviation from the
backup's torque, a residual on the backup). At a block's first tick, on every planning
model (the rigid hybrid model at each end of the declared payload set, the models the
backup's planner uses) and from the observed state:

1. the filter's ticks with the held policy, the footstep, contact and torque rows but
   no tube, for the block (:func:`safety_filter.rabbit.fastpath.policy_ticks`), every tick
   certified (rows without slack);
2. then the backup alone (the step's gait) until the step's touchdown, and the backup
   on the next ``verify_stones - 1`` stones (default: the planner's horizon, 3 stones
   in all) with the second gait of its step's plan
   (:func:`safety_filter.rabbit.library.plan_by_rollout`);

score the landings as the planner does (the smallest window margin; a step whose
backup relaxed a row is penalized by ``UNCERTIFIED_PENALTY``; a fall, slip, scuff or a
step not landed in time: ``FAILED``).

Cost: one check runs the remaining step and ``verify_stones - 1`` more on each model,
about 40 us a simulated tick with the certified bounds, the models in threads
(:func:`safety_filter.rabbit.library.rollout_pool`).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor

import numpy as np

from safety_filter.core.robust_qp import RobustCBFCLFQP
from safety_filter.rabbit import fastpath
from safety_filter.rabbit.fastpath import CompiledFilterQP, CompiledHZDController
from safety_filter.rabbit.library import FAILED, GaitLibrary, step_rollout
from stepstone_gym import robot
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneSequence

#: A block scoring this far below the backup's own score still counts as no worse (the
#: round-off between the filter QP's solution and the backup's torque it reproduces), m.
FLOOR_TOL = 1e-6

#: The floor of predictive authority's ``accept="margin"`` rule, m. ``stepstone
#: check-payloads`` (:mod:`agents.experiments.payloads`, ``docs/results``'
#: ``check_payloads``) measures how far an interior payload's landing margin falls below
#: the two end models' on the plans they verify: at most 6.2 mm where every payload
#: lands on five payloads, 9.6 mm on nine (``check_payloads_fine``), so the floor is
#: above that. It does not cover the plans an interior payload misses outright (11 and
#: 15 of 1297, the ends' margin up to 14.6 mm), and the rule is falsified
#: (docs/filter.md): margins verified on the end models only are evidence.
INTERIOR_MARGIN = 0.01

#: The filter's tube argument with the policy's full authority: a radius above any
#: difference of two admissible torques (2 u_max), at every V.
OPEN_TUBE = np.array([2.0 * robot.U_MAX, np.inf])


class PolicyVerifier:
    """Checks policy blocks on the backup's planning models (module docstring).

    Uses the library's planning simulators and rollout controllers (the backup's planner
    runs only at step starts, before any check of the step) and one filter QP per
    model, built by ``new_qp`` (the live filter's QP settings, its own warm starts).

    Args:
        library: the backup (compiled controllers).
        new_qp: builds a filter QP core like the live filter's.
        verify_stones: stones whose landings a check verifies, the current one included.

    Raises:
        ValueError: the library's controllers are not compiled, or ``verify_stones < 1``.
    """

    def __init__(self, library: GaitLibrary, new_qp: Callable[[], RobustCBFCLFQP],
                 verify_stones: int) -> None:
        if not all(isinstance(c, CompiledHZDController)
                   for ctrls in library.plan_controllers for c in ctrls):
            raise ValueError("predictive authority needs the compiled controllers")
        if verify_stones < 1:
            raise ValueError(f"verify_stones must be >= 1, got {verify_stones!r}")
        self.library = library
        self.verify_stones = verify_stones
        self._fqps = [CompiledFilterQP(new_qp(), ctrls[0])
                      for ctrls in library.plan_controllers]
        self._rollout = step_rollout(library.plan_controllers[0])

    def next_gait(self) -> int:
        """The gait of the step after this one in the backup's plan of this step."""
        lib = self.library
        row = lib.scores[-1][lib.active] if lib.scores else None
        if row is None or np.all(np.isnan(row)):
            return lib.active
        return int(np.nanargmax(row))

    def score(self, q: np.ndarray, qd: np.ndarray, stance: Leg, tau: float,
              stones: StoneSequence, u_held: np.ndarray, deviation: bool, n_ticks: int,
              W: np.ndarray, pool: Executor | None = None) -> float:
        """The block's score: its smallest landing margin over the models, m (or FAILED).

        Args:
            q: qpos now, (7,).
            qd: qvel now, (7,).
            stance: the stance leg.
            tau: time since the step started, s.
            stones: the stone profiles.
            u_held: the held desired torque (or deviation from the backup's), (4,), N m.
            deviation: ``u_held`` is a deviation from the backup's torque.
            n_ticks: the block's ticks (0: the backup alone from here).
            W: the filter's objective weights, (4,).
            pool: runs the models' checks in threads; None: one after the other.
        """
        lib = self.library
        step = len(lib.choices) - 1
        gait, gait2 = lib.active, self.next_gait()
        last = min(step + self.verify_stones, len(stones))
        u_held = np.asarray(u_held, dtype=float)

        def model_score(i: int) -> float:
            sim, ctrls, fq = lib.simulators[i], lib.plan_controllers[i], self._fqps[i]
            sim.reset(q, qd, stance)
            sim.t = float(tau)
            ctrl = ctrls[gait]
            ctrl.qp.cold_start()
            fq.cold_start()
            row, half_width = stones.packed.step(step)
            (code, certified, q1, qd1, stance1, t1, start1, foot1, landed, failure,
             margin) = fastpath.policy_ticks(
                sim.q, sim.qd, int(sim.stance), sim.t, sim.step_start, sim.foot_x, row,
                half_width, n_ticks, deviation, sim.config.packed, *sim.model.packed,
                *ctrl.model.packed, *ctrl.packed, *fq.packed, u_held, W, OPEN_TUBE)
            # An error code (a singular or non-finite tick) is not a verification.
            if code < 0 or failure != 0 or not certified:
                return FAILED
            sim.q, sim.qd, sim.stance, sim.t, sim.step_start, sim.foot_x = (
                q1, qd1, Leg(stance1), t1, start1, foot1)
            worst = margin if landed else self._rollout(ctrl, sim, stones, step, lib.planner)
            for j in range(step + 1, last):
                if worst < 0.0:
                    break
                worst = min(worst, self._rollout(ctrls[gait2], sim, stones, j, lib.planner))
            return worst

        n = len(lib.simulators)
        if pool is not None:
            return min(pool.map(model_score, range(n)))
        worst = np.inf
        for i in range(n):
            worst = min(worst, model_score(i))
            if worst < 0.0:
                break
        return float(worst)
