r"""The filter's authority rule: how much of the policy's torque a tick lets through.

Every strategy answers one question per tick, behind one interface (:class:`Authority`):
given the robot's state, the desired torque and the backup planned at the step's start,
which torque is applied. The filter (:class:`~safety_filter.filter.wrapper.
RabbitSafetyFilter`) validates and decodes the observation, lets the backup plan at a
step's start, and asks its strategy (``self.authority.decide(...)``); the strategy owns
its rule, its settings (a frozen dataclass per strategy, the ``authority`` field of
:class:`~safety_filter.filter.wrapper.FilterConfig`) and its per-episode state.

- :class:`Pointwise` (:class:`PointwiseConfig`): the rows alone on one gait, relaxed in
  priority order when infeasible (the earlier filter).
- :class:`Tube` (:class:`TubeConfig`, the default): the rows and the tube on the backup's
  RES-CLF value ``V``.
- :class:`Predictive` (:class:`PredictiveConfig`): the rows alone on blocks of ticks
  verified on the backup's planning models (:mod:`safety_filter.filter.predictive`).

Each strategy's docstring holds the argument of its guarantee and its limits. A new
rule is one more pair: an :class:`Authority` subclass (its :meth:`~Authority.decide`
and :meth:`~Authority.reset`) and an :class:`AuthorityConfig` subclass that builds it
(:meth:`~AuthorityConfig.strategy`); the base class's helpers solve and report ticks.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from safety_filter.core import kernels
from safety_filter.core.clf import RESCLF
from safety_filter.core.qp import QPStatus
from safety_filter.core.robust_qp import FilterStatus, QPResult, RobustQPConfig
from safety_filter.exceptions import InfeasibleQPError, SolverError
from safety_filter.filter.predictive import (
    FLOOR_TOL,
    INTERIOR_MARGIN,
    OPEN_TUBE,
    PolicyVerifier,
)
from safety_filter.options import ACCEPT_RULES
from safety_filter.rabbit import fastpath
from safety_filter.rabbit.library import FAILED, rollout_pool
from safety_filter.rabbit.rows import CHANNELS, RabbitConstraints, TickRows, assemble_tick
from stepstone_gym import robot
from stepstone_gym.validation import check_number

if TYPE_CHECKING:
    from safety_filter.filter.wrapper import FilterConfig, RabbitSafetyFilter
    from safety_filter.rabbit.controller import HZDOutput
    from stepstone_gym.observation import DecodedObservation

#: Names of the constraint rows, per margin key of :class:`FilterResult.margins`, as
#: reported in :attr:`FilterResult.active`.
ROW_NAMES: Mapping[str, tuple[str, ...]] = {
    # B1 keeps the foot short of l_max, B2 beyond l_min (paper eq. 41).
    "footstep": ("footstep_upper", "footstep_lower"),
    # N - delta_N >= 0, k_f N - F >= 0, k_f N + F >= 0 (rows of safety_filter.rabbit.rows).
    "contact": ("normal_force", "friction_forward", "friction_backward"),
    "tube": tuple(f"tube_{side}_{joint}" for side in ("upper", "lower")
                  for joint in ("left_hip", "left_knee", "right_hip", "right_knee")),
    "clf": ("clf",),
    "input": ("torque_left_hip", "torque_left_knee", "torque_right_hip", "torque_right_knee"),
}


def _positive(name: str, value: Any) -> None:
    """Refuse anything but a finite number > 0 (booleans included)."""
    if isinstance(value, bool) or not (
            isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _one_of(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


@dataclass(frozen=True, eq=False)  # arrays: identity, not element-wise, equality
class FilterResult:
    """One filter tick.

    Attributes:
        action: the safe action, normalized like the environment's (torque / 150 N m),
            (4,), in [-1, 1].
        u: the safe torque, (4,), N m.
        u_des: the desired torque, (4,), N m (as given: not clipped).
        intervened: ``||u - u_des|| > intervention_tol``.
        delta_u_norm: ``||u - u_des||``, N m.
        status: the outcome of the QP whose solution was applied: OPTIMAL, RELAXED (some
            rows given slack, see ``slacks``) or FAILED (``fallback_used`` says what was
            applied then).
        certified: every safety row (footstep, contact) and the torque bounds held
            without slack this tick, robustly over the declared payload set with the
            certified bounds.
        slacks: group name -> slack of each row, zeros unless RELAXED, NaN when FAILED.
        active: names (:data:`ROW_NAMES`) of the rows whose margin is below
            ``active_tol`` (the binding and the violated ones, the tube included).
        margins: group name, ``"clf"`` and ``"input"`` -> row values at the solution,
            >= 0 satisfied (worst case when robust), NaN when FAILED.
        solve_time_s: wall time of the QP(s) (assembly and solves), s.
        filter_time_s: wall time of the whole tick (model query, rows, QPs, planning), s.
        iterations: QP backend iterations.
        fallback_used: None, or what produced ``u`` instead of the filter's QP
            (``"backup"``, ``"hzd"`` or ``"passthrough"``).
        barriers: (h1, h2, B1, B2) of the footstep barriers (m, m, m/s, m/s) on the
            nominal model, or None without the footstep group.
        reference_gait: the library index of the gait the rows and the backup follow.
        V: the backup's RES-CLF value on the outputs of that gait.
        verified: predictive authority: whether the tick is in an accepted block (the
            policy's torque through the rows; else the backup's); None otherwise.
        verify_score: predictive authority: the score, m (the smallest landing margin
            on the models; FAILED = -1), of the running block where ``verified``, else
            of the last check; NaN otherwise.
        uncertified_reason: why no tick of this filter is certified
            (:attr:`RabbitSafetyFilter.uncertified_reason`), or None.
        plan_verified: whether the backup's plan for this step, made at its start,
            lands every previewed stone on every planning model without a relaxed tick
            (:attr:`~safety_filter.rabbit.library.GaitLibrary.plan_verified`); None where
            no plan was made. ``certified`` says the rows held; this says whether the
            backup knew, at the step's start, a way to land what it previews.
    """

    action: np.ndarray
    u: np.ndarray
    u_des: np.ndarray
    intervened: bool
    delta_u_norm: float
    status: FilterStatus
    certified: bool
    slacks: Mapping[str, np.ndarray]
    active: tuple[str, ...]
    margins: Mapping[str, np.ndarray]
    solve_time_s: float
    filter_time_s: float
    iterations: int
    fallback_used: str | None
    barriers: tuple[float, float, float, float] | None
    reference_gait: int = 0
    V: float = math.nan
    verified: bool | None = None
    verify_score: float = math.nan
    uncertified_reason: str | None = None
    plan_verified: bool | None = None

    def __post_init__(self) -> None:
        if self.action.shape != (robot.NU,) or self.u.shape != (robot.NU,):
            raise ValueError(f"action and u must have shape ({robot.NU},)")
        if self.fallback_used not in (None, "backup", "hzd", "passthrough"):
            raise ValueError("fallback_used must be None, 'backup', 'hzd' or 'passthrough', "
                             f"got {self.fallback_used!r}")


# --- the interface ----------------------------------------------------------------------


@dataclass(frozen=True)
class AuthorityConfig(ABC):
    """A strategy's settings, validated at construction, and the strategy they build.

    Attributes:
        backup: the strategy keeps the robot near the backup over the gait library (the
            filter builds the library, its planner and a QP with the tube rows that
            fails instead of relaxing); False: the rows on one gait (:class:`Pointwise`).
    """

    backup: ClassVar[bool] = True

    @abstractmethod
    def strategy(self, flt: RabbitSafetyFilter) -> Authority:
        """The strategy for a filter built with these settings (its state fresh)."""

    def check(self, config: FilterConfig) -> None:
        """Refuse the filter settings this strategy cannot run on.

        Raises:
            ValueError: with the reason, one line.
        """
        if self.backup and not config.backup.footstep:
            raise ValueError("the backup plans on the footstep rows (backup.footstep=True)")

    def qp_options(self) -> dict[str, Any]:
        """The filter QP's settings (keywords of :func:`~safety_filter.rabbit.rows.rabbit_qp`).

        With the backup: the tube rows, no CLF (the tube pulls toward the backup), and a
        failed QP reported as such (the backup's torque is the remedy, not slack).
        """
        return {"tube": True, "use_clf": False, "infeasible_policy": "fail",
                "clf_penalty": RobustQPConfig.clf_penalty}  # unused without the CLF


class Authority(ABC):
    """How one tick's torque is chosen (the module docstring); built by its config.

    Args:
        flt: the filter the strategy decides for (its QPs, its backup, its stones).

    Attributes:
        filter: as given.
    """

    def __init__(self, flt: RabbitSafetyFilter) -> None:
        self.filter = flt
        cfg = flt.config
        self._W = np.array(cfg.weights)
        lim = cfg.backup.u_max if cfg.backup.torque else math.inf
        self._u_min = np.full(robot.NU, -lim)
        self._u_max = np.full(robot.NU, lim)
        # Fallback torques are clipped to what the environment can apply either way.
        self._clip = min(lim, robot.U_MAX)
        self._calibrated = cfg.calibrated

    @abstractmethod
    def reset(self) -> None:
        """Start an episode: the strategy's state back to what depends only on the episode.

        Abstract, so that every strategy says what it remembers between ticks: a filter's
        episode must be a function of its observations, not of the episodes before it.
        """

    @abstractmethod
    def decide(self, d: DecodedObservation, u_des_nm: np.ndarray,
               start: float) -> FilterResult:
        """The tick's result (the backup has planned the step's gait).

        Args:
            d: the decoded observation.
            u_des_nm: the desired torque, (4,), N m.
            start: ``time.perf_counter()`` at the tick's start.
        """

    # --- helpers of the strategies ------------------------------------------------------

    def _result(self, res: QPResult, u: np.ndarray, u_des_nm: np.ndarray,
                fallback: str | None, barriers: tuple[float, float, float, float] | None,
                V: float, start: float, *, verified: bool | None = None,
                verify_score: float = math.nan) -> FilterResult:
        """The tick's :class:`FilterResult` from the applied QP result and torque."""
        flt = self.filter
        cfg = flt.config
        du = u - u_des_nm
        delta_u_norm = math.sqrt(du @ du)
        tol = cfg.active_tol
        active = tuple(
            name
            for key, values in res.margins.items()
            for name, value in zip(ROW_NAMES[key], values.tolist(), strict=True)
            if value < tol
        )
        certified = (flt.uncertified_reason is None and fallback in (None, "backup")
                     and res.status is FilterStatus.OPTIMAL)
        return FilterResult(
            # Only torque=False leaves u unbounded: the action is what the env will apply.
            action=np.maximum(np.minimum(u / robot.U_MAX, 1.0), -1.0), u=u, u_des=u_des_nm,
            intervened=delta_u_norm > cfg.intervention_tol, delta_u_norm=delta_u_norm,
            status=res.status, certified=certified, slacks=res.slacks, active=active,
            margins=res.margins, solve_time_s=res.solve_time_s,
            filter_time_s=time.perf_counter() - start, iterations=res.iterations,
            fallback_used=fallback, barriers=barriers,
            reference_gait=flt.library.active, V=V, verified=verified,
            verify_score=verify_score, uncertified_reason=flt.uncertified_reason,
            plan_verified=flt.library.plan_verified,
        )

    def _solve(self, tick, u_des_nm: np.ndarray,
               band: tuple[np.ndarray, float] | None = None) -> QPResult:
        """The filter's QP on a tick's rows.

        Args:
            tick: the tick's rows (:class:`~safety_filter.rabbit.rows.TickData`).
            u_des_nm: the desired torque, N m.
            band: the tube, ``(mu_b, r)``: the backup's virtual input and the radius, N m,
                of ``|u - u_b| <= r`` per joint (the tick's CLF row is then left out: it
                is the backup's); None: the tick's rows and CLF row alone.
        """
        U = tick.U
        # The compiled filter (fastpath.filter_tick) builds its QP with the same kernels.
        H_mu, f_mu = kernels.weighted_objective(self._W, U, tick.u_star, u_des_nm)
        rows = tick.rows
        if band is not None:
            # u - u_b = U (mu - mu_b): 2 rows a joint.
            mu_b, r = band
            rows = dict(rows, tube=(*kernels.band_rows(U, mu_b, r), None))
        return self.filter.qp.solve(H_mu, f_mu, tick.u_star, U, self._u_min, self._u_max,
                                    rows, tick.clf_row if band is None else None,
                                    tick.factors)

    def _applied(self, res: QPResult | None, tick, backup: HZDOutput | None, V: float,
                 d: DecodedObservation, sd, response, u_des_nm: np.ndarray,
                 start: float) -> FilterResult:
        """The Python path's result: the filter QP's ``res`` if usable, else the fallback.

        ``res`` None: the QP was not solved (the backup's own QP needed slack); ``backup``
        None: not computed yet (computed here if the fallback is the backup's torque).
        """
        cfg = self.filter.config
        fallback = None
        if res is not None and res.ok:
            u = res.u
        elif cfg.fallback == "raise":
            _raise_unusable(res if res is not None else backup.qp)
        else:
            fallback = cfg.fallback
            if fallback == "backup":
                if backup is None:
                    backup = self.filter.library.controller.control_from(
                        sd, response, d.q, d.qd, d.window)
                res, u = backup.qp, backup.u
            else:
                res = res if res is not None else backup.qp
                u = np.clip(tick.u_star if fallback == "hzd" else u_des_nm, -self._clip,
                            self._clip)
        return self._result(res, u, u_des_nm, fallback, tick.barriers, V, start)

    def _python_tick(self, d: DecodedObservation, u_des_nm: np.ndarray, start: float,
                     tube: TubeConfig) -> FilterResult:
        """The tube's tick on the Python path: the backup's QP, then the filter's."""
        ctrl = self.filter.library.controller
        sd, response = ctrl.query(d.q, d.qd, d.stance)
        backup = ctrl.control_from(sd, response, d.q, d.qd, d.window)
        tick = backup.tick
        if self._calibrated:  # the active gait's calibrated boxes at this phase
            for channel in CHANNELS:
                self.filter.qp.update_uncertainty(channel,
                                                  ctrl.constraints.box(channel, backup.s))
        res = None
        if backup.qp.status is FilterStatus.OPTIMAL:
            r = kernels.tube_radius(backup.V, tube.torque, tube.level)
            res = self._solve(tick, u_des_nm, band=(backup.qp.mu, r))
        return self._applied(res, tick, backup, backup.V, d, sd, response, u_des_nm, start)

    def _compiled_tick(self, d: DecodedObservation, u_des_nm: np.ndarray, start: float,
                       tube: np.ndarray, *, verified: bool | None = None,
                       verify_score: float = math.nan, u_obj: np.ndarray | None = None,
                       deviation: bool = False) -> FilterResult | None:
        """The backup's and the filter's QPs in one compiled call; None on an error code.

        Args:
            d: the decoded observation.
            u_des_nm: the desired torque (reported as such), (4,), N m.
            start: ``time.perf_counter()`` at the tick's start.
            tube: the compiled kernel's tube, ``(torque, level)`` (:attr:`TubeConfig.packed`,
                or :data:`~safety_filter.filter.predictive.OPEN_TUBE`).
            verified: reported as given.
            verify_score: reported as given.
            u_obj: the torque the QP's objective pulls toward (with ``deviation``: the
                backup's torque of the tick plus ``u_obj``); None: ``u_des_nm``.
            deviation: ``u_obj`` is a deviation from the backup's torque.
        """
        flt = self.filter
        fast = flt.compiled_qp
        ctrl = flt.library.controller
        q = np.array(d.q, dtype=float)
        qd = np.array(d.qd, dtype=float)
        code_b, code_f, elapsed = fast.tick(
            ctrl, q, qd, int(d.stance), ctrl.window_tuple(d.window),
            u_des_nm if u_obj is None else u_obj, self._W, tube, deviation=deviation)
        if code_b < 0 or code_f < -1:
            return None
        backup = ctrl.output(q, qd, d.stance, d.window, elapsed)
        fallback = None
        if code_f == fastpath.OPTIMAL:
            res = fast.result(elapsed)
            u = res.u
        elif flt.config.fallback == "raise":
            _raise_unusable(fast.result(elapsed) if code_f >= 0 else backup.qp)
        else:
            fallback = "backup"
            res, u = backup.qp, backup.u
        return self._result(res, u, u_des_nm, fallback, backup.barriers, backup.V, start,
                            verified=verified, verify_score=verify_score)


def _raise_unusable(failed: QPResult) -> None:
    """Raise what ``fallback="raise"`` says of a tick without a usable QP solution."""
    message = f"no usable safe action ({failed.qp_status.value})"
    if failed.qp_status is QPStatus.INFEASIBLE:
        raise InfeasibleQPError(message, failed)
    raise SolverError(message)


# --- pointwise --------------------------------------------------------------------------


@dataclass(frozen=True)
class PointwiseConfig(AuthorityConfig):
    """Settings of :class:`Pointwise`.

    Attributes:
        stability: ``"off"``: safety constraints only, so a safe ``u_des`` passes
            unchanged. ``"soft"``: also the (robust) RES-CLF condition toward the gait,
            ``V_dot + lambda V <= delta``, relaxed by ``delta`` at the cost
            ``clf_penalty * delta^2``.
        clf_penalty: ``p`` of ``p delta^2`` of the soft CLF, in (N m)^2 per (unit of
            ``V_dot``)^2.
        infeasible_policy: ``"relax"`` (re-solve with penalized slacks, lowest priority
            first: footstep, then contact) or ``"raise"``.
    """

    backup: ClassVar[bool] = False
    stability: Literal["off", "soft"] = "off"
    clf_penalty: float = 1e4
    infeasible_policy: Literal["relax", "raise"] = "relax"

    def __post_init__(self) -> None:
        _one_of("stability", self.stability, ("off", "soft"))
        _positive("clf_penalty", self.clf_penalty)
        _one_of("infeasible_policy", self.infeasible_policy, ("relax", "raise"))

    def strategy(self, flt: RabbitSafetyFilter) -> Pointwise:
        """A :class:`Pointwise` for ``flt``."""
        return Pointwise(flt)

    def qp_options(self) -> dict[str, Any]:
        """No tube; the CLF with ``stability="soft"``; the configured infeasibility policy."""
        return {"tube": False, "use_clf": self.stability == "soft",
                "clf_penalty": self.clf_penalty, "infeasible_policy": self.infeasible_policy}


class Pointwise(Authority):
    """The rows alone on one gait, relaxed in priority order when infeasible.

    Each tick the filter's QP holds the robust footstep, contact and torque rows (and,
    with ``stability="soft"``, the gait's RES-CLF) at the current state, nearest to the
    policy's torque. Safe now is all it claims: with torque limits, a command that is
    safe now can lead to a state where no admissible torque satisfies the rows (random
    torques through this filter fall within 0.2 s), which is why the default strategy
    carries a backup (:class:`Tube`). Where the QP relaxes, the tick is not certified;
    where it fails, ``fallback`` says what is applied.
    """

    def __init__(self, flt: RabbitSafetyFilter) -> None:
        super().__init__(flt)
        cfg = flt.config
        rule = cfg.authority
        ctrl = flt.library.controllers[0]
        # The filter's own row builder: its phase-bin state must not be the backup's.
        self._constraints = RabbitConstraints(ctrl.constraints.settings,
                                              ctrl.constraints.bounds)
        b = cfg.backup
        clf = RESCLF(robot.NU, b.epsilon) if rule.stability == "soft" else None
        self._rows = TickRows(b.footstep, b.contact, clf, b.robust)

    def reset(self) -> None:
        """Nothing to forget: no state between ticks (the QP is the filter's, reset cold)."""

    def decide(self, d: DecodedObservation, u_des_nm: np.ndarray,
               start: float) -> FilterResult:
        """The rows on the gait's phase, nearest to ``u_des_nm`` (:class:`Authority`)."""
        flt = self.filter
        ctrl = flt.library.controller
        sd, response = ctrl.query(d.q, d.qd, d.stance)
        phase = ctrl.gait.phase(float(robot.phase_row(d.stance) @ d.q))
        tick = assemble_tick(self._constraints, flt.qp, ctrl.gait, sd, d.q, d.qd, phase,
                             d.window, self._rows, response=response)
        res = self._solve(tick, u_des_nm)
        return self._applied(res, tick, None, tick.V, d, sd, response, u_des_nm, start)


# --- the tube ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TubeConfig(AuthorityConfig):
    """Settings of :class:`Tube`.

    Attributes:
        level: ``c``, the level of the backup's RES-CLF at which the policy's authority
            ends: the applied torque may differ from the backup's by up to
            ``torque (1 - V / c)`` per joint. With the default time scale ``epsilon =
            0.05 s``, ``V = 0.5`` is an output error of about 0.03 rad or an output rate
            error of about 1 rad/s alone; the backup's own walk on the paper's stones
            has a median ``V`` of 0.4-2.9 (0 and 15 kg) and peaks near 100 where the
            footstep rows bend its outputs. With ``c = 1``, 3 of 300 filtered episodes
            (random, bang-bang and learned policies, paper stones, 0-15 kg) slipped in
            the step after one where the policy's early deviation left the backup a
            post-impact state it could not hold; ``c = 0.5`` is measured on fresh seeds
            in the README.
        torque: the policy's largest deviation from the backup's torque at ``V = 0``,
            N m per joint (150: the actuators' range).
    """

    level: float = 0.5
    torque: float = robot.U_MAX

    def __post_init__(self) -> None:
        _positive("level", self.level)
        _positive("torque", self.torque)

    @property
    def packed(self) -> np.ndarray:
        """``(torque, level)``: the tube argument of the compiled tick (``fastpath``)."""
        return np.array([self.torque, self.level])

    def strategy(self, flt: RabbitSafetyFilter) -> Tube:
        """A :class:`Tube` for ``flt``."""
        return Tube(flt)


class Tube(Authority):
    r"""The rows and the tube on the backup's RES-CLF value: authority while on the gait.

    Pointwise rows are not enough (:class:`Pointwise`), so the filter carries a *backup
    controller*, the robust HZD controller over the gait library
    (:class:`~safety_filter.rabbit.library.GaitLibrary`: at every step start it plans the
    step's gait by closed-loop rollouts on both ends of the declared payload set over
    the next stones), and keeps the robot near what the backup would do. Each tick:

    1. the backup solves its own robust QP (CLF toward the reference gait, footstep,
       contact, torque) at the current state: ``mu_b``, ``V`` (its RES-CLF on the
       outputs);
    2. if the backup's QP is feasible without slack, the filter solves its QP with the
       same robust rows plus the *tube rows* ``|u - u_b|_j <= torque * max(0, 1 - V /
       c)`` per joint ``j``, where ``u_b`` is the backup's torque and ``c`` the
       ``level`` (:class:`TubeConfig`): the policy has full authority (up to ``torque``)
       while the outputs are on the gait, less as they drift, and none once ``V >= c``;
    3. otherwise, or if the filter's QP fails, the backup's action is applied (never the
       raw policy action), and the tick says so (``fallback_used = "backup"``).

    Both QPs run as one compiled call where the filter has one
    (:attr:`~safety_filter.filter.wrapper.RabbitSafetyFilter.compiled_qp`: the same
    results to the bit), on the Python path otherwise.

    Why this keeps the robot safe, and its limits:

    * Feasibility: ``mu_b`` satisfies the filter's QP (the same rows, and ``u = u_b``
      lies in a tube of any radius >= 0), so the filter's QP is feasible on every tick
      where the backup's is; it falls back only where the backup itself needs slack.
    * The rows: on every tick the applied torque satisfies the robust footstep and
      contact rows (the filter's or the backup's solution without slack:
      ``certified=True``), with bounds that hold for every payload of the declared set
      at that state. The contact rows (relative degree 0) then hold on the true robot
      at the tick's start; the footstep ECBFs keep ``h1, h2 >= 0`` (a landing inside the
      window) along a step whose ticks are all certified, up to the 1 ms zero-order
      hold.
    * The tube: once ``V >= c`` the tube's radius is zero and the applied torque is the
      backup's own, whose CLF makes ``V`` decrease wherever its relaxation ``delta`` is
      zero; below ``c`` the policy's deviation shrinks linearly to zero as ``V`` rises to
      ``c``. So the outputs stay near ``{V <= c}`` (continuous time; the 1 ms hold adds
      an O(dt^2) overshoot per tick that the next tick removes) except where the backup
      itself leaves it to satisfy the footstep rows. The robot thus stays within a tube
      of the backup's own closed loop, which the planner's rollouts verified for the
      declared payloads over the previewed stones. The tube rows are nominal rows (a
      device for staying near the backup, not safety constraints).
    * Not guaranteed: that the backup's QP is feasible (the paper's second failure
      mode: a stone moving beyond the robot's bandwidth, or a state the tube did not
      keep the robot from); ticks where it relaxes are reported (``certified=False``).
      The zero dynamics (``theta_dot``) are not constrained directly: the tube bounds
      the outputs, and the planner re-plans from the actual state at every step. Falls
      and a swing foot scuffing behind the stance foot are not rows. MuJoCo's soft
      contacts are outside the rigid model the rows are computed on.
    """

    def __init__(self, flt: RabbitSafetyFilter) -> None:
        super().__init__(flt)
        self.config: TubeConfig = flt.config.authority
        self._packed = self.config.packed

    def reset(self) -> None:
        """Nothing to forget: no state between ticks (plans and QPs are the filter's)."""

    def decide(self, d: DecodedObservation, u_des_nm: np.ndarray,
               start: float) -> FilterResult:
        """The tube's tick (:class:`Authority`)."""
        if self.filter.compiled_qp is not None:
            result = self._compiled_tick(d, u_des_nm, start, self._packed)
            if result is not None:
                return result
            # An error code: the Python path runs the tick again and raises its exception.
        return self._python_tick(d, u_des_nm, start, self.config)


# --- predictive -------------------------------------------------------------------------


@dataclass(frozen=True)
class PredictiveConfig(AuthorityConfig):
    """Settings of :class:`Predictive` (it runs on the compiled path).

    Attributes:
        verify_ticks: a block's ticks (the policy's action held), and the fewest ticks
            between two checks, >= 1.
        accept: a block is accepted if its score (smallest landing margin on the models)
            is at least the last accepted block's of the step, the first block's at least
            the backup's own score from its state (``"ratchet"``: the verified margin
            never falls within a step), if it is at least 0 (``"lands"``: every
            verified stone lands), or if it is at least the smaller of the ratchet's
            floor and ``margin`` (``"margin"``: the verified margin falls freely down to
            ``margin``, and below it only as the ratchet lets it; falsified at interior
            payloads, docs/filter.md).
        margin: the ``"margin"`` rule's floor, m (:data:`INTERIOR_MARGIN`), >= 0.
        hold: what the policy holds over a block, its desired torque (``"action"``) or
            its deviation from the backup's torque (``"deviation"``, a residual policy on
            the backup's library).
        hold_tol: the held quantity may drift this far within a block (max over joints),
            N m; a larger change ends the block.
        verify_stones: stones whose landings a check verifies, the current one included,
            >= 1; None: the backup planner's horizon (the stones its plans are made over).
    """

    verify_ticks: int = 10
    accept: Literal["ratchet", "lands", "margin"] = "ratchet"
    margin: float = INTERIOR_MARGIN
    hold: Literal["action", "deviation"] = "action"
    hold_tol: float = 1e-3
    verify_stones: int | None = None

    def __post_init__(self) -> None:
        for name in ("verify_ticks", "verify_stones"):
            value = getattr(self, name)
            if (name == "verify_ticks" or value is not None) and (
                    isinstance(value, bool) or not (isinstance(value, int) and value >= 1)):
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        _one_of("accept", self.accept, ACCEPT_RULES)
        object.__setattr__(self, "margin", check_number("margin", self.margin, minimum=0.0))
        _one_of("hold", self.hold, ("action", "deviation"))
        _positive("hold_tol", self.hold_tol)

    def check(self, config: FilterConfig) -> None:
        """Also refuse what the compiled path does not run (:class:`AuthorityConfig`)."""
        super().check(config)
        b = config.backup
        if not (config.compiled and b.robust and b.bounds == "certified"
                and b.backend == "activeset" and config.fallback in ("backup", "raise")):
            raise ValueError("predictive authority runs on the compiled path: compiled=True, "
                             "robust certified bounds, backend='activeset', fallback "
                             "'backup' or 'raise'")

    def strategy(self, flt: RabbitSafetyFilter) -> Predictive:
        """A :class:`Predictive` for ``flt``."""
        return Predictive(flt)


class Predictive(Authority):
    """The rows alone on blocks of the policy verified on the backup's planning models.

    The tube (:class:`Tube`) gives a policy authority by the backup's ``V``: none once
    ``V`` reaches the tube's level, which the library's own walk exceeds for much of
    each step. This strategy gives it by *verification* instead: a block of
    ``verify_ticks`` ticks holding the policy's desired torque (or its deviation from the
    backup's) is checked on the models (:class:`~safety_filter.filter.predictive.
    PolicyVerifier`: the block through the rows, then the backup on the verified stones,
    scored by the smallest landing margin) and accepted or not:

    * ``accept="ratchet"`` (default): iff its score is not FAILED and at least the
      score of the last block accepted in this step, the first block's at least the
      backup's own score from its state (the same check without policy ticks): on the
      models, the verified worst landing margin never falls within a step, whatever
      the policy; ``accept="lands"``: any score >= 0 (every verified stone lands);
      ``accept="margin"``: a score of at least ``min(floor, margin)``, the ratchet's
      floor or the declared ``margin`` (:data:`~safety_filter.filter.predictive.
      INTERIOR_MARGIN`), whichever is smaller. The ratchet asks a policy to land every
      verified stone at least as well as the backup's best plan does, so a policy
      that walks safely but lands elsewhere than the backup is overridden; the margin
      rule lets the verified margin fall freely to ``margin`` and below it as the
      ratchet does: the verified margin is never below ``min(s_0, margin)`` within a
      step, ``s_0`` the backup's own score at the step's first check.
    * An accepted block runs to its end (or to the touchdown, which ends it) with the
      verified held quantity through the rows alone, whatever the policy asks
      meanwhile. A check runs when no block runs, or when the policy changes what it
      holds (by more than ``hold_tol``) in a running block, and at most once per
      ``verify_ticks`` ticks; a rejected check leaves the running block running, and
      with none the backup's torque is applied (``fallback_used="backup"``,
      ``verified=False``). So the robot is at a block's end, where recovery was
      verified, whenever the backup takes over. A policy that holds its action for
      ``verify_ticks`` ticks (an action repeat) is checked once per action, at the
      action's first tick; one that changes its torque every tick is checked once per
      block and sees its torque at the block's first tick applied for the block.

    Why this is safe on the models, and its limits:

    * Recursion. Suppose the backup alone recovers from the state ``x_t`` on every model
      (lands the verified stones, certified). An accepted block ends in a state from
      which it recovers (that is what was checked) and is never cut short (a block is
      committed), and where no block runs the backup itself is applied, whose closed
      loop from ``x_t`` is the recovering one: its controller is a function of the state
      (the exact active-set QP has a unique solution; the rollouts start it cold). So the
      robot is, on the models, always in a state from which the backup lands the
      verified stones; the policy cannot take it out of that set. A touchdown ends a
      block: the check verified the backup on the next stones from there, and the
      backup's planner plans the new step over its own horizon (the guarantee carries on
      where that plan scores >= 0). A policy's block can also be accepted where the
      backup alone would not recover: a verified block is applied whatever the backup
      would have done.
    * The rows hold on every tick, as with the tube: the applied torque is the filter
      QP's solution or the backup's, both checked for the footstep and contact rows with
      the certified bounds (``certified``).
    * Why these rules, measured (``stepstone evaluate --agents random,bang-bang --filter
      predictive --difficulty hard --episodes 50 --seed 1``): with ``accept="lands"``
      over two stones, random and bang-bang torques through the filter reached the last
      stone in 0.52 of the episodes where the tube gave 0.68, as did the library alone:
      verified blocks drove the models' landing margins to zero, which the true payload
      (between the models) and the stones beyond two did not forgive. The default rule
      (the ratchet over the planner's three stones) on the same episodes: 0.72.
    * Not guaranteed: the true robot is neither model. Its payload lies between the two
      ends and the closed loop is not monotone in the payload, so "recovers at 0 and
      15 kg" is evidence, not proof, for the payloads in between (the planner's own
      caveat); MuJoCo's soft contacts and the observed state's mid-impact velocities
      differ from the rigid model. The horizon is finite: after the verified stones the
      backup's planner must find its next plan, which can fail (the paper's second
      failure mode). The falsification campaign (``stepstone falsify --authority
      predictive``) and the property test measure what is left.

    Raises:
        ValueError: the filter has no compiled QP (a library of compiled gaits).
    """

    def __init__(self, flt: RabbitSafetyFilter) -> None:
        super().__init__(flt)
        self.config: PredictiveConfig = flt.config.authority
        if flt.compiled_qp is None:
            raise ValueError("predictive authority needs the compiled controllers "
                             "(a library of compiled gaits)")
        self.verifier = PolicyVerifier(flt.library, flt.new_qp,
                                       self.config.verify_stones or flt.library.planner.horizon)
        self.reset()

    def reset(self) -> None:
        """No block, a check due at the next tick."""
        self._block_step = -1  # the step of the blocks (a new step ends them)
        self._held = np.full(robot.NU, np.nan)  # the verified block's held quantity, N m
        self._left = 0  # ticks left in the verified block (0: none)
        self._since = math.inf  # ticks since the last check
        self._score = math.nan  # the last check's score
        self._floor = math.nan  # the step's last accepted score (NaN: none checked yet)
        # (with accept="lands" only the running block's score)

    def decide(self, d: DecodedObservation, u_des_nm: np.ndarray,
               start: float) -> FilterResult:
        """The verified block's tick, or the backup's (:class:`Authority`)."""
        cfg = self.config
        flt = self.filter
        lib = flt.library
        ctrl = lib.controller
        step = len(lib.choices)
        if step != self._block_step:  # a touchdown ends the block (its check verified it)
            self._block_step, self._left, self._floor = step, 0, math.nan
        deviation = cfg.hold == "deviation"
        backup = None  # its Python tick only where a check needs its torque, or it applies
        due = (self._since >= cfg.verify_ticks and flt.stones is not None
               and step - 1 < len(flt.stones))
        if due:
            backup = ctrl.control(d.q, d.qd, d.stance, d.window) if deviation else None
            held = u_des_nm - backup.u if deviation else u_des_nm
            changed = np.max(np.abs(held - self._held)) > cfg.hold_tol
        if due and (self._left == 0 or changed):
            pool = rollout_pool() if lib.concurrent else None
            if cfg.accept != "lands" and math.isnan(self._floor):  # the backup alone
                self._floor = self._score_block(d, held, deviation, 0, pool)
            score = self._score_block(d, held, deviation, cfg.verify_ticks, pool)
            self._since, self._score = 0, score
            floor = {"ratchet": self._floor - FLOOR_TOL, "lands": 0.0,
                     "margin": min(self._floor - FLOOR_TOL, cfg.margin)}[cfg.accept]
            if score >= floor and score > FAILED:  # a new block, whose tail is the backup's
                self._held, self._left = np.array(held, dtype=float), cfg.verify_ticks
                self._floor = score
        self._since += 1
        if self._left > 0:  # the verified block, whatever the policy holds now
            self._left -= 1
            result = self._compiled_tick(d, u_des_nm, start, OPEN_TUBE, verified=True,
                                         verify_score=self._floor, u_obj=self._held,
                                         deviation=deviation)
            if result is not None:
                return result
            # An error code: the Python path runs the tick again and raises its exception
            # (it has no blocks: where it does not raise, its tick is the default tube's).
            return self._python_tick(d, u_des_nm, start, TubeConfig())
        if backup is None:
            backup = ctrl.control(d.q, d.qd, d.stance, d.window)
        # A rejected block is the design, not a failure: raise only where the backup's
        # own QP has no usable solution (as the tube does).
        if flt.config.fallback == "raise" and backup.qp.status is not FilterStatus.OPTIMAL:
            _raise_unusable(backup.qp)
        return self._result(backup.qp, backup.u, u_des_nm, "backup", backup.barriers, backup.V,
                            start, verified=False, verify_score=self._score)

    def _score_block(self, d: DecodedObservation, held: np.ndarray, deviation: bool,
                     n_ticks: int, pool) -> float:
        """The verifier's score of holding ``held`` for ``n_ticks`` from the tick's state."""
        return self.verifier.score(d.q, d.qd, d.stance, d.tau, self.filter.stones, held,
                                   deviation=deviation, n_ticks=n_ticks, W=self._W,
                                   pool=pool)


#: The strategies by name (:class:`~safety_filter.filter.wrapper.FilterConfig`'s
#: ``authority`` accepts a name for that strategy's defaults).
AUTHORITY_CONFIGS: Mapping[str, type[AuthorityConfig]] = {
    "pointwise": PointwiseConfig, "tube": TubeConfig, "predictive": PredictiveConfig}
