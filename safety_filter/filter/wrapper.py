r"""A robust safety filter for any policy on ``RabbitStones-v1`` (paper sec. 4-6).

The filter takes a desired torque ``u_des`` (normalized like the environment's actions)
and returns the torque closest to it, in the weighted norm ``W``, that satisfies the
paper's robust constraints on the true (payload-carrying) robot and keeps the robot in
a set from which its backup controller walks on:

    minimize    (u - u_des)' diag(W) (u - u_des)
    subject to  robust footstep ECBFs B1, B2 (eq. 40-41, 24)
                robust contact rows N >= delta_N, |F| <= k_f N (eq. 42-43)
                |u| <= u_max                                         (torque bounds)
                the backup tube (invariant mode, below)

Virtual input. Every row is affine in the virtual input ``mu`` of the nominal model's
input-output linearization of the reference gait, ``u = u* + U mu`` (eq. 27-28), where
the uncertainty is defined (eq. 29-30, 35). ``U`` is invertible, so this is a change of
variables: ``H_mu = 2 U' W U``, ``f_mu = 2 U' W (u* - u_des)``. The robot's state comes
from the observation alone (:class:`~stepstone_gym.observation.ObservationLayout`).

Bounds. By default the robust rows use the certified bounds of
:mod:`safety_filter.rabbit.rows` (exact per state for every payload of the declared set;
``stepstone check-bounds`` falsifies them), ``bounds="calibrated"`` the tube
calibration.

Invariant mode (default): the backup and its tube
------------------------------------------------
Pointwise constraints are not enough: with torque limits, a command that is safe now
can lead to a state where no admissible torque satisfies the contact or footstep rows
(random torques through a pointwise filter fall within 0.2 s). The filter therefore
carries a *backup controller*, the robust HZD controller over the gait library
(:class:`~safety_filter.rabbit.library.GaitLibrary`: at every step start it plans the step's
gait by closed-loop rollouts on both ends of the declared payload set over the next
stones), and keeps the robot near what the backup would do. Each tick:

1. the backup solves its own robust QP (CLF toward the reference gait, footstep,
   contact, torque) at the current state: ``mu_b``, ``V`` (its RES-CLF on the outputs);
2. if the backup's QP is feasible without slack, the filter solves its QP with the same
   robust rows plus the *tube rows*
   ``|u - u_b|_j <= tube_torque * max(0, 1 - V / c)`` per joint ``j``, where ``u_b`` is
   the backup's torque and ``c`` the ``tube_level``: the policy has full authority
   (up to ``tube_torque``) while the outputs are on the gait, less as they drift, and
   none once ``V >= c``;
3. otherwise, or if the filter's QP fails, the backup's action is applied (never the
   raw policy action), and the tick says so (``fallback_used = "backup"``).

Why this keeps the robot safe, and its limits:

* Feasibility: ``mu_b`` satisfies the filter's QP (the same rows, and ``u = u_b`` lies
  in a tube of any radius >= 0), so the
  filter's QP is feasible on every tick where the backup's is; it falls back only where
  the backup itself needs slack.
* The rows: on every tick the applied torque satisfies the robust footstep and contact
  rows (the filter's or the backup's solution without slack: ``certified=True``), with
  bounds that hold for every payload of the declared set at that state. The contact
  rows (relative degree 0) then hold on the true robot at the tick's start; the
  footstep ECBFs keep ``h1, h2 >= 0`` (a landing inside the window) along a step whose
  ticks are all certified, up to the 1 ms zero-order hold.
* The tube: once ``V >= c`` the tube's radius is zero and the applied torque is the
  backup's own, whose CLF makes ``V`` decrease wherever its relaxation ``delta`` is
  zero; below ``c`` the policy's deviation shrinks linearly to zero as ``V`` rises to
  ``c``. So the outputs stay near ``{V <= c}`` (continuous time; the 1 ms hold adds an
  O(dt^2) overshoot per tick that the next tick removes) except where the backup itself
  leaves it to satisfy the footstep rows. The robot thus stays within a tube of the
  backup's own closed loop, which the planner's rollouts verified for the declared
  payloads over the previewed stones. The tube rows are nominal rows (a device for
  staying near the backup, not safety constraints).
* Not guaranteed: that the backup's QP is feasible (the paper's second failure mode:
  a stone moving beyond the robot's bandwidth, or a state the tube did not keep the
  robot from); ticks where it relaxes are reported (``certified=False``). The zero
  dynamics (``theta_dot``) are not constrained directly: the tube bounds the outputs,
  and the planner re-plans from the actual state at every step. Falls and a swing foot
  scuffing behind the stance foot are not rows. MuJoCo's soft contacts are outside the
  rigid model the rows are computed on.

Predictive authority (``authority="predictive"``): instead of the tube, the policy's
torque passes through the rows alone on blocks of ticks that were verified, on the
backup's planning models, to leave a state from which the backup lands the next stones;
elsewhere the backup's torque is applied. The argument, the rule and their limits are
in :mod:`safety_filter.filter.predictive`.

Pointwise mode (``mode="pointwise"``): the rows alone on one gait, relaxed in priority
order when infeasible (the earlier filter).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
import numpy as np

from safety_filter.core import kernels
from safety_filter.core.clf import RESCLF
from safety_filter.core.qp import DEFAULT_BACKEND, QPStatus
from safety_filter.core.robust_qp import FilterStatus, QPResult, RobustCBFCLFQP
from safety_filter.exceptions import CertificateMismatchError, InfeasibleQPError, SolverError
from safety_filter.filter.predictive import FLOOR_TOL, OPEN_TUBE, PolicyVerifier
from safety_filter.options import ACCEPT_RULES, AUTHORITIES
from safety_filter.rabbit import fastpath
from safety_filter.rabbit.controller import HZDConfig, HZDOutput
from safety_filter.rabbit.fastpath import CompiledFilterQP, CompiledHZDController
from safety_filter.rabbit.library import (
    FAILED,
    GaitLibrary,
    LibraryGait,
    RolloutPlanner,
    rollout_pool,
    shipped_library,
)
from safety_filter.rabbit.rows import (
    BOUNDS,
    CHANNELS,
    ConstraintSettings,
    RabbitConstraints,
    RabbitUncertainty,
    assemble_tick,
    rabbit_qp,
)
from stepstone_gym import robot
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.observation import ObservationLayout
from stepstone_gym.stones import StoneSequence
from stepstone_gym.validation import check_payload_range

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
MODES = ("invariant", "pointwise")
ON_MISMATCH = ("raise", "uncertified")
FALLBACKS = ("backup", "hzd", "passthrough", "raise")
#: The rows whose holding makes a tick certified (the tube and the CLF are devices).
SAFETY_GROUPS = ("footstep", "contact")

# A ufunc reduction: no Python-level wrapper (np.sum has one) in the per-tick path.
_sum = np.add.reduce


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`RabbitSafetyFilter`, validated at construction (SI units).

    Attributes:
        mode: ``"invariant"`` (default: the rows, the backup tube and the backup, see
            the module docstring) or ``"pointwise"`` (the rows alone on one gait).
        weights: ``W`` (4,) of the objective ``(u - u_des)' diag(W) (u - u_des)``, per
            actuator (left hip, left knee, right hip, right knee), > 0, dimensionless on
            torques in N m. Equal weights (default) return the torque nearest to
            ``u_des`` in the Euclidean norm: all four actuators are alike (150 N m), so
            no joint's intent is cheaper to override than another's.
        tube_level: ``c``, the level of the backup's RES-CLF at which the policy's
            authority ends (invariant mode): the applied torque may differ from the
            backup's by up to ``tube_torque (1 - V / c)`` per joint. With the default
            time scale ``epsilon = 0.05 s``, ``V = 0.5`` is an output error of about
            0.03 rad or an output rate error of about 1 rad/s alone; the backup's own
            walk on the paper's stones has a median ``V`` of 0.4-2.9 (0 and 15 kg) and
            peaks near 100 where the footstep rows bend its outputs. With ``c = 1``, 3 of
            300 filtered episodes (random, bang-bang and learned policies, paper stones,
            0-15 kg) slipped in the step after one where the policy's early deviation left
            the backup a post-impact state it could not hold; ``c = 0.5`` is measured on
            fresh seeds in the README.
        tube_torque: the policy's largest deviation from the backup's torque at
            ``V = 0``, N m per joint (150: the actuators' range).
        tube_rate: ``alpha``, 1/s: how fast ``V`` may rise above the backup's rate below
            ``c``; the default is the RES-CLF's own rate ``lambda`` at ``epsilon``.
        stability: pointwise mode only. ``"off"``: safety constraints only, so a safe
            ``u_des`` passes unchanged. ``"soft"``: also the (robust) RES-CLF condition
            toward the gait, ``V_dot + lambda V <= delta``, relaxed by ``delta`` at the
            cost ``clf_penalty * delta^2``.
        epsilon: RES-CLF time scale, s (the backup's and the tube's).
        clf_penalty: ``p`` of ``p delta^2`` of the soft CLF (pointwise), in (N m)^2 per
            (unit of ``V_dot``)^2.
        robust: enforce the rows for the worst case over the uncertainty (False: on the
            nominal model only).
        bounds: ``"certified"`` (per-state bounds for the payload set) or
            ``"calibrated"`` (the shipped tube calibrations).
        declared_payload_kg: the declared payload set of the certified bounds,
            (lo, hi), kg; its upper end also sets ``delta_N``, its ends are the backup
            planner's models. The wrapper refuses an environment whose payload sampling
            range (``RabbitStones-v1``'s ``payload_range``) is not inside it
            (:func:`certificate_gaps`).
        footstep, contact, torque: constraint groups on/off. With ``torque=False`` the
            QP ignores the actuator limits, but the environment still clips the action
            to +/-150 N m, and the other rows then hold only on ticks it did not clip.
        u_max: torque bound, N m, in (0, 150] (the environment's actuators: 150).
        gamma1, gamma: ECBF poles of the footstep barriers, 1/s.
        R1, R2: two-circle radii of the footstep barriers, m.
        delta_N_ratio: the normal-force floor is ``delta_N = delta_N_ratio m_max g`` with
            ``m_max`` the HEAVIEST declared robot (nominal 32 kg + the payload set's upper
            end), so that ``N >= delta_N`` implies ``N >= delta_N_ratio m_true g`` for the
            true, unknown mass (the paper's and the environment's ``0.1 m g``).
        k_f: friction coefficient bound ``|F/N| <= k_f``.
        backend: QP backend name (:func:`safety_filter.core.qp.available_backends`).
        infeasible_policy: pointwise mode: ``"relax"`` (re-solve with penalized slacks,
            lowest priority first: footstep, then contact) or ``"raise"``.
        fallback: what to apply when no QP solution is usable: ``"backup"`` (invariant
            mode's default: the backup controller's action, possibly relaxed),
            ``"hzd"`` the gait's torque ``u*`` saturated to ``u_max``, ``"passthrough"``
            ``u_des`` clipped to ``u_max``, or ``"raise"``. Always reported
            (``FilterResult.fallback_used``).
        planner: the backup's gait planner (invariant mode); default ``RolloutPlanner()``.
        authority: how the policy gets authority in invariant mode: ``"tube"`` (the tube
            rows on the backup's V, the module docstring) or ``"predictive"`` (blocks of
            the policy verified on the backup's planning models,
            :mod:`safety_filter.filter.predictive`; needs the compiled path).
        verify_ticks: predictive: a block's ticks (the policy's action held), and the
            fewest ticks between two checks, >= 1.
        verify_stones: predictive: stones whose landings a check verifies, the current
            one included, >= 1; None: the backup planner's horizon (the stones its plans
            are made over).
        accept: predictive: a block is accepted if its score (smallest landing margin on
            the models) is at least the last accepted block's of the step, the first
            block's at least the backup's own score from its state (``"ratchet"``: the
            verified margin never falls within a step), or if it is at least 0
            (``"lands"``: every verified stone lands).
        hold: predictive: what the policy holds over a block, its desired torque
            (``"action"``) or its deviation from the backup's torque (``"deviation"``,
            a residual policy on the backup's library).
        hold_tol: predictive: the held quantity may drift this far within a block
            (max over joints), N m; a larger change ends the block.
        compiled: run the tick (the backup's and the filter's QPs, invariant mode) and the
            planner's rollouts as compiled calls (:mod:`safety_filter.rabbit.fastpath`) where the
            configuration has them (certified bounds, the "activeset" backend, fallback
            "backup" or "raise"): the same results as the Python path, to the bit.
        on_mismatch: what :class:`SafetyFilterWrapper` does with an environment whose
            settings the certificate does not cover (:meth:`RabbitSafetyFilter.
            certificate_gaps`: payloads outside the declared set, lower friction,
            another control period): ``"raise"`` (:class:`~safety_filter.exceptions.
            CertificateMismatchError`) or ``"uncertified"`` (filter it as usual, with
            ``certified=False`` on every tick and the gaps in
            ``info["filter"]["uncertified_reason"]``).
        intervention_tol: ``||u - u_des||`` above which the filter counts as having
            intervened, N m; above the solvers' round-off on an inactive problem.
        active_tol: a row whose margin is below this is reported active, in the row's
            own unit (m/s^2 for the ECBFs, N for contact, N m for torques).
    """

    mode: Literal["invariant", "pointwise"] = "invariant"
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    tube_level: float = 0.5
    tube_torque: float = robot.U_MAX
    stability: Literal["off", "soft"] = "off"
    epsilon: float = 0.05
    clf_penalty: float = 1e4
    robust: bool = True
    bounds: str = "certified"
    declared_payload_kg: tuple[float, float] = (0.0, 15.0)
    footstep: bool = True
    contact: bool = True
    torque: bool = True
    u_max: float = robot.U_MAX
    gamma1: float = ConstraintSettings.gamma1
    gamma: float = ConstraintSettings.gamma
    R1: float = ConstraintSettings.R1
    R2: float = ConstraintSettings.R2
    delta_N_ratio: float = 0.1
    k_f: float = ConstraintSettings.k_f
    backend: str = DEFAULT_BACKEND
    infeasible_policy: Literal["relax", "raise"] = "relax"
    fallback: Literal["backup", "hzd", "passthrough", "raise"] = "backup"
    planner: RolloutPlanner | None = None
    compiled: bool = True
    authority: Literal["tube", "predictive"] = "tube"
    verify_ticks: int = 10
    verify_stones: int | None = None
    accept: Literal["ratchet", "lands"] = "ratchet"
    hold: Literal["action", "deviation"] = "action"
    hold_tol: float = 1e-3
    on_mismatch: Literal["raise", "uncertified"] = "raise"
    intervention_tol: float = 1e-3
    active_tol: float = 1e-6

    def __post_init__(self) -> None:
        weights = tuple(float(w) for w in np.asarray(self.weights, dtype=float).ravel())
        if len(weights) != robot.NU or not all(math.isfinite(w) and w > 0.0 for w in weights):
            raise ValueError(f"weights must be {robot.NU} finite numbers > 0, "
                             f"got {self.weights!r}")
        object.__setattr__(self, "weights", weights)
        for name in ("epsilon", "clf_penalty", "u_max", "gamma1", "gamma", "R1", "R2", "k_f",
                     "intervention_tol", "active_tol", "tube_level", "tube_torque",
                     "hold_tol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0
            ):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.u_max > robot.U_MAX:
            raise ValueError(f"u_max must be <= {robot.U_MAX} N m (the actuators' limit), "
                             f"got {self.u_max!r}")
        if not (isinstance(self.delta_N_ratio, (int, float)) and 0.0 <= self.delta_N_ratio < 1.0):
            raise ValueError(f"delta_N_ratio must be in [0, 1), got {self.delta_N_ratio!r}")
        for name, choices in (("mode", MODES), ("stability", ("off", "soft")),
                              ("infeasible_policy", ("relax", "raise")),
                              ("fallback", FALLBACKS), ("bounds", BOUNDS),
                              ("authority", AUTHORITIES), ("hold", ("action", "deviation")),
                              ("accept", ACCEPT_RULES), ("on_mismatch", ON_MISMATCH)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in ("verify_ticks", "verify_stones"):
            value = getattr(self, name)
            if name == "verify_stones" and value is None:
                continue
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        for name in ("robust", "footstep", "contact", "torque", "compiled"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        object.__setattr__(self, "declared_payload_kg",
                           check_payload_range(self.declared_payload_kg, "declared_payload_kg"))
        if self.mode == "invariant":
            if self.stability != "off":
                raise ValueError("stability='soft' is a pointwise-mode option (the invariant "
                                 "mode's tube pulls toward the backup)")
            if not self.footstep:
                raise ValueError("the invariant mode's backup plans on the footstep rows")
        elif self.authority != "tube":
            raise ValueError("authority='predictive' is an invariant-mode option")
        if self.authority == "predictive" and not (
                self.compiled and self.robust and self.bounds == "certified"
                and self.backend == "activeset" and self.fallback in ("backup", "raise")):
            raise ValueError("authority='predictive' runs on the compiled path: compiled=True, "
                             "robust certified bounds, backend='activeset', fallback "
                             "'backup' or 'raise'")
        if self.planner is not None and not isinstance(self.planner, RolloutPlanner):
            raise ValueError(f"planner must be a RolloutPlanner, got {self.planner!r}")

    def controller_config(self) -> HZDConfig:
        """The backup controller's settings (the filter's rows, with the CLF)."""
        return HZDConfig(
            epsilon=self.epsilon, u_max=self.u_max, footstep=self.footstep,
            contact=self.contact, torque=self.torque, robust=self.robust, bounds=self.bounds,
            declared_payload_kg=self.declared_payload_kg, gamma1=self.gamma1, gamma=self.gamma,
            R1=self.R1, R2=self.R2, delta_N_ratio=self.delta_N_ratio, k_f=self.k_f,
            backend=self.backend)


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

    def __post_init__(self) -> None:
        if self.action.shape != (robot.NU,) or self.u.shape != (robot.NU,):
            raise ValueError(f"action and u must have shape ({robot.NU},)")
        if self.fallback_used not in (None, "backup", "hzd", "passthrough"):
            raise ValueError("fallback_used must be None, 'backup', 'hzd' or 'passthrough', "
                             f"got {self.fallback_used!r}")


class RabbitSafetyFilter:
    """The robust safety filter of RABBIT on observations (built once, reused).

    Call :meth:`reset` with the episode's stones before its first tick (the invariant
    mode's backup plans on them; :class:`SafetyFilterWrapper` does it).

    Args:
        config: filter settings; default :class:`FilterConfig()`.
        uncertainty: calibrated bounds of the pointwise mode's gait (``bounds=
            "calibrated"``); default the shipped calibration.
        layout: the environment's observation layout (payload observed or not); default
            ``ObservationLayout()`` (the default environment's 67 entries).
        gait: the pointwise mode's gait; default the shipped one.
        library: the invariant mode's gaits; default the shipped library.

    Attributes:
        config, layout: as given.
        library: the backup (:class:`~safety_filter.rabbit.library.GaitLibrary`; one gait in
            pointwise mode).
        delta_N: the normal-force floor, N.
        qp: the filter's QP core (structure fixed at construction).
        uncertified_reason: why no tick is certified (the configuration has no
            certificate, or :meth:`attach` found an environment it does not cover), or
            None: a tick is certified where its rows hold without slack.
    """

    def __init__(
        self,
        config: FilterConfig | None = None,
        uncertainty: RabbitUncertainty | None = None,
        layout: ObservationLayout | None = None,
        gait: Gait | None = None,
        library: Sequence[LibraryGait] | None = None,
    ) -> None:
        self.config = cfg = config or FilterConfig()
        if not isinstance(cfg, FilterConfig):
            raise ValueError(f"config must be a FilterConfig, got {type(cfg).__name__}")
        self.layout = ObservationLayout() if layout is None else layout
        calibrated = cfg.robust and cfg.bounds == "calibrated"
        if cfg.mode == "invariant":
            entries = tuple(library) if library is not None else shipped_library(calibrated)
        else:
            if calibrated and uncertainty is None:
                uncertainty = RabbitUncertainty.load()
            entries = (LibraryGait(load_gait() if gait is None else gait,
                                   uncertainty if calibrated else None),)
        self.library = GaitLibrary(entries, cfg.controller_config(), cfg.planner,
                                   compiled=cfg.compiled)
        backup = self.library.controllers[0]
        self.delta_N = backup.delta_N
        # The filter's own row builder: its phase-bin state must not be the backup's.
        self.constraints = RabbitConstraints(backup.constraints.settings,
                                             backup.constraints.bounds)
        self._calibrated = calibrated
        self._clf = RESCLF(robot.NU, cfg.epsilon)
        invariant = cfg.mode == "invariant"

        def new_qp() -> RobustCBFCLFQP:
            return rabbit_qp(
                backup.constraints.bounds, footstep=cfg.footstep, contact=cfg.contact,
                use_clf=cfg.stability == "soft", clf_penalty=cfg.clf_penalty,
                backend=cfg.backend, tube=invariant,
                infeasible_policy="fail" if invariant else cfg.infeasible_policy)

        self.qp = new_qp()
        self._W = np.array(cfg.weights)
        lim = cfg.u_max if cfg.torque else math.inf
        self._u_min = np.full(robot.NU, -lim)
        self._u_max = np.full(robot.NU, lim)
        # Fallback torques are clipped to what the environment can apply either way.
        self._clip = min(lim, robot.U_MAX)
        self._tube = np.array([cfg.tube_torque, cfg.tube_level])
        self._fast: CompiledFilterQP | None = None
        if (cfg.compiled and invariant and not calibrated and cfg.robust
                and cfg.fallback in ("backup", "raise")
                and all(isinstance(c, CompiledHZDController) for c in self.library.controllers)):
            self._fast = CompiledFilterQP(self.qp, backup)
        self._verifier: PolicyVerifier | None = None
        if cfg.authority == "predictive":
            if self._fast is None:
                raise ValueError("authority='predictive' needs the compiled controllers "
                                 "(a library of compiled gaits)")
            self._verifier = PolicyVerifier(self.library, new_qp,
                                            cfg.verify_stones or self.library.planner.horizon)
        self._no_certificate = (
            None if cfg.robust and cfg.bounds == "certified" else
            "calibrated bounds, not certified ones" if cfg.robust else
            "nominal rows (robust=False)")
        self.uncertified_reason = self._no_certificate
        self.stones: StoneSequence | None = None
        self._stance: int | None = None
        self._reset_blocks()

    def _reset_blocks(self) -> None:
        """Predictive authority: no block, a check due at the next tick."""
        self._block_step = -1  # the step of the blocks (a new step ends them)
        self._held = np.full(robot.NU, np.nan)  # the verified block's held quantity, N m
        self._left = 0  # ticks left in the verified block (0: none)
        self._since = math.inf  # ticks since the last check
        self._score = math.nan  # the last check's score
        self._floor = math.nan  # the step's last accepted score (NaN: none checked yet)
        # (with accept="lands" only the running block's score)

    @property
    def gait(self) -> Gait:
        """The gait the rows follow now (the reference gait)."""
        return self.library.controller.gait

    def certificate_gaps(self, env: EnvConfig) -> tuple[str, ...]:
        """What of an environment's settings the certificate does not cover (empty: all).

        The certified rows hold for every payload of the declared set at the torso's
        centre of mass (:class:`~safety_filter.rabbit.rows.PayloadSet`), keep ``|F/N| <=
        k_f`` (no slip only on ground whose friction is at least ``k_f``), and are
        applied, and the backup's plans simulated, at the planning models' control
        period. MuJoCo's soft contacts are outside the rigid model too, but not a gap
        here (the module docstring's limits).

        Args:
            env: the environment's settings (``env.unwrapped.config``).
        """
        cfg = self.config
        gaps = []
        lo, hi = cfg.declared_payload_kg
        if not lo <= env.payload_range[0] <= env.payload_range[1] <= hi:
            gaps.append(f"payload_range {env.payload_range} kg is not inside "
                        f"declared_payload_kg {cfg.declared_payload_kg}")
        if env.payload_offset_range != (0.0, 0.0):
            gaps.append(f"payload_offset_range {env.payload_offset_range} m: the certified "
                        f"bounds hold for a payload at the torso's centre of mass")
        if cfg.contact and env.friction < cfg.k_f:
            gaps.append(f"friction {env.friction} is below the contact rows' k_f {cfg.k_f}")
        dt = self.library.simulators[0].config.dt
        if not math.isclose(env.control_dt, dt, rel_tol=1e-9):
            gaps.append(f"control_dt {env.control_dt} s is not the filter's {dt} s")
        return tuple(gaps)

    def attach(self, env: EnvConfig) -> None:
        """Check the environment the filter will run on against its certificate.

        Raises:
            CertificateMismatchError: the certificate does not cover ``env``
                (:meth:`certificate_gaps`) and ``on_mismatch="raise"``; nothing changed.
        """
        if self._no_certificate is not None:
            return  # nothing claimed, nothing to refuse
        gaps = self.certificate_gaps(env)
        if gaps and self.config.on_mismatch == "raise":
            raise CertificateMismatchError(
                f"the filter's certificate does not cover this environment: "
                f"{'; '.join(gaps)} (FilterConfig(on_mismatch='uncertified') runs it "
                f"uncertified)")
        self.uncertified_reason = "; ".join(gaps) or None

    def reset(self, stones: StoneSequence | None = None) -> None:
        """Start an episode: forget the steps, plan on ``stones`` from the first one.

        Every QP starts cold (as a new filter's): an episode is a function of its
        observations, not of the episodes before it.
        """
        self.library.reset()
        self.qp.cold_start()
        self.stones = stones
        self._stance = None
        self._reset_blocks()

    def filter(self, obs: np.ndarray, u_des: np.ndarray) -> FilterResult:
        """The safe action for one observation and a desired action.

        Args:
            obs: one observation of the environment, (layout.size,).
            u_des: desired action, normalized like the environment's (torque / 150 N m),
                (4,), finite; values outside [-1, 1] are desired torques beyond the
                actuators (the torque bounds then apply).

        Returns:
            The safe action and the tick's diagnostics.

        Raises:
            ValueError: ``obs`` or ``u_des`` has the wrong shape or is not finite.
            InfeasibleQPError: the QP is infeasible and ``infeasible_policy="raise"``, or
                no solution is usable and ``fallback="raise"``.
            SolverError: the backend failed and either policy is ``"raise"``.
        """
        start = time.perf_counter()
        a_des = np.asarray(u_des, dtype=np.float64)
        if a_des.shape != (robot.NU,):
            raise ValueError(f"u_des must have shape ({robot.NU},) (normalized torques), "
                             f"got shape {a_des.shape}")
        # One reduction instead of isfinite(...).all(): NaN/inf propagate through a sum.
        if not math.isfinite(_sum(a_des)):
            raise ValueError(f"u_des must be finite, got {a_des}")
        u_des_nm = a_des * robot.U_MAX
        cfg = self.config
        d = self.layout.decode(obs)
        if int(d.stance) != self._stance:  # a step starts: the backup plans its gait
            self._stance = int(d.stance)
            if self.stones is not None:
                self.library.start_step(self.stones, d.q, d.qd, d.stance)
        if self._verifier is not None:
            result = self._predictive_filter(d, u_des_nm, start)
            if result is not None:
                return result
        elif self._fast is not None:
            result = self._compiled_filter(d, u_des_nm, start)
            if result is not None:
                return result
            # An error code: the Python path runs the tick again and raises its exception.
        ctrl = self.library.controller
        sd, response = ctrl.query(d.q, d.qd, d.stance)
        if cfg.mode == "invariant":
            backup = ctrl.control_from(sd, response, d.q, d.qd, d.window)
            tick = backup.tick
            if self._calibrated:  # the active gait's calibrated boxes at this phase
                for channel in CHANNELS:
                    self.qp.update_uncertainty(channel, ctrl.constraints.box(channel, backup.s))
            res = (self._solve(tick, u_des_nm, backup) if backup.qp.status is
                   FilterStatus.OPTIMAL else None)
            V = backup.V
        else:
            phase = ctrl.gait.phase(float(robot.phase_row(d.stance) @ d.q))
            tick = assemble_tick(self.constraints, self.qp, ctrl.gait, sd, d.q, d.qd, phase,
                                 d.window, cfg.footstep, cfg.contact,
                                 self._clf if cfg.stability == "soft" else None, cfg.robust,
                                 response)
            backup, V = None, tick.V
            res = self._solve(tick, u_des_nm, None)

        fallback = None
        if res is not None and res.ok:
            u = res.u
        elif cfg.fallback == "raise":
            _raise_unusable(res if res is not None else backup.qp)
        else:
            fallback = cfg.fallback
            if fallback == "backup":
                if backup is None:
                    backup = ctrl.control_from(sd, response, d.q, d.qd, d.window)
                res, u = backup.qp, backup.u
            else:
                res = res if res is not None else backup.qp
                u = np.clip(tick.u_star if fallback == "hzd" else u_des_nm, -self._clip,
                            self._clip)
        return self._result(res, u, u_des_nm, fallback, tick.barriers, V, start)

    def _predictive_filter(self, d, u_des_nm: np.ndarray, start: float) -> FilterResult | None:
        """:meth:`filter`'s tick with predictive authority (:mod:`safety_filter.filter.predictive`).

        A verified block runs to its end (or to the touchdown): a policy that changes
        what it holds within one is checked again if a check is due, and otherwise, or
        if the new block is rejected, the verified block goes on (so the robot is at a
        block's end, where recovery was verified, whenever the backup takes over).
        None on an error code (the Python path raises its exception).
        """
        cfg = self.config
        lib = self.library
        ctrl = lib.controller
        step = len(lib.choices)
        if step != self._block_step:  # a touchdown ends the block (its check verified it)
            self._block_step, self._left, self._floor = step, 0, math.nan
        deviation = cfg.hold == "deviation"
        backup = None  # its Python tick only where a check needs its torque, or it applies
        due = (self._since >= cfg.verify_ticks and self.stones is not None
               and step - 1 < len(self.stones))
        if due:
            backup = ctrl.control(d.q, d.qd, d.stance, d.window) if deviation else None
            held = u_des_nm - backup.u if deviation else u_des_nm
            changed = np.max(np.abs(held - self._held)) > cfg.hold_tol
        if due and (self._left == 0 or changed):
            pool = rollout_pool() if lib.concurrent else None
            if cfg.accept == "ratchet" and math.isnan(self._floor):  # the backup alone
                self._floor = self._verifier.score(d.q, d.qd, d.stance, d.tau, self.stones,
                                                   held, deviation, 0, self._W, pool)
            score = self._verifier.score(d.q, d.qd, d.stance, d.tau, self.stones, held,
                                         deviation, cfg.verify_ticks, self._W, pool)
            self._since, self._score = 0, score
            floor = self._floor - FLOOR_TOL if cfg.accept == "ratchet" else 0.0
            if score >= floor and score > FAILED:  # a new block, whose tail is the backup's
                self._held, self._left = np.array(held, dtype=float), cfg.verify_ticks
                self._floor = score
        self._since += 1
        if self._left > 0:  # the verified block, whatever the policy holds now
            self._left -= 1
            return self._compiled_filter(d, u_des_nm, start, OPEN_TUBE, True, self._floor,
                                         self._held, deviation)
        if backup is None:
            backup = ctrl.control(d.q, d.qd, d.stance, d.window)
        # A rejected block is the design, not a failure: raise only where the backup's
        # own QP has no usable solution (as the tube mode does).
        if cfg.fallback == "raise" and backup.qp.status is not FilterStatus.OPTIMAL:
            _raise_unusable(backup.qp)
        return self._result(backup.qp, backup.u, u_des_nm, "backup", backup.barriers, backup.V,
                            start, False, self._score)

    def _compiled_filter(self, d, u_des_nm: np.ndarray, start: float,
                         tube: np.ndarray | None = None, verified: bool | None = None,
                         verify_score: float = math.nan,
                         u_obj: np.ndarray | None = None,
                         deviation: bool = False) -> FilterResult | None:
        """:meth:`filter`'s invariant tick in one compiled call; None on an error code.

        Predictive authority: ``tube`` replaces the configured tube, the QP's objective
        pulls toward ``u_obj`` (the verified block's torque; with ``deviation``, the
        backup's torque of the tick plus ``u_obj``) instead of ``u_des_nm`` (still the
        reported desired torque), ``verified`` and ``verify_score`` are reported.
        """
        cfg = self.config
        ctrl = self.library.controller
        q = np.array(d.q, dtype=float)
        qd = np.array(d.qd, dtype=float)
        code_b, code_f, elapsed = self._fast.tick(
            ctrl, q, qd, int(d.stance), ctrl.window_tuple(d.window),
            u_des_nm if u_obj is None else u_obj, self._W, self._tube if tube is None else tube,
            deviation)
        if code_b < 0 or code_f < -1:
            return None
        backup = ctrl.output(q, qd, d.stance, d.window, elapsed)
        fallback = None
        if code_f == fastpath.OPTIMAL:
            res = self._fast.result(elapsed)
            u = res.u
        elif cfg.fallback == "raise":
            _raise_unusable(self._fast.result(elapsed) if code_f >= 0 else backup.qp)
        else:
            fallback = "backup"
            res, u = backup.qp, backup.u
        return self._result(res, u, u_des_nm, fallback, backup.barriers, backup.V, start,
                            verified, verify_score)

    def _result(self, res: QPResult, u: np.ndarray, u_des_nm: np.ndarray,
                fallback: str | None, barriers: tuple[float, float, float, float] | None,
                V: float, start: float, verified: bool | None = None,
                verify_score: float = math.nan) -> FilterResult:
        """The tick's :class:`FilterResult` from the applied QP result and torque."""
        cfg = self.config
        du = u - u_des_nm
        delta_u_norm = math.sqrt(du @ du)
        tol = cfg.active_tol
        active = tuple(
            name
            for key, values in res.margins.items()
            for name, value in zip(ROW_NAMES[key], values.tolist(), strict=True)
            if value < tol
        )
        certified = (self.uncertified_reason is None and fallback in (None, "backup")
                     and res.status is FilterStatus.OPTIMAL)
        return FilterResult(
            # Only torque=False leaves u unbounded: the action is what the env will apply.
            action=np.maximum(np.minimum(u / robot.U_MAX, 1.0), -1.0), u=u, u_des=u_des_nm,
            intervened=delta_u_norm > cfg.intervention_tol, delta_u_norm=delta_u_norm,
            status=res.status, certified=certified, slacks=res.slacks, active=active,
            margins=res.margins, solve_time_s=res.solve_time_s,
            filter_time_s=time.perf_counter() - start, iterations=res.iterations,
            fallback_used=fallback, barriers=barriers,
            reference_gait=self.library.active, V=V, verified=verified,
            verify_score=verify_score, uncertified_reason=self.uncertified_reason,
        )

    def _solve(self, tick, u_des_nm: np.ndarray, backup: HZDOutput | None) -> QPResult:
        """The filter's QP on a tick's rows (with the tube row when given the backup)."""
        U = tick.U
        # The compiled filter (fastpath.filter_tick) builds its QP with the same kernels.
        H_mu, f_mu = kernels.weighted_objective(self._W, U, tick.u_star, u_des_nm)
        rows = tick.rows
        if backup is not None:
            # |u - u_b| <= r per joint, u - u_b = U (mu - mu_b): 2 rows a joint.
            cfg = self.config
            r = kernels.tube_radius(backup.V, cfg.tube_torque, cfg.tube_level)
            rows = dict(rows, tube=(*kernels.band_rows(U, backup.qp.mu, r), None))
        return self.qp.solve(H_mu, f_mu, tick.u_star, U, self._u_min, self._u_max, rows,
                             tick.clf_row if backup is None else None, tick.factors)


def _raise_unusable(failed: QPResult) -> None:
    """Raise what ``fallback="raise"`` says of a tick without a usable QP solution."""
    message = f"no usable safe action ({failed.qp_status.value})"
    if failed.qp_status is QPStatus.INFEASIBLE:
        raise InfeasibleQPError(message, failed)
    raise SolverError(message)


class SafetyFilterWrapper(gymnasium.Wrapper):
    """``RabbitStones-v1`` whose every action passes through :class:`RabbitSafetyFilter`.

    ``step(action)`` filters ``action`` on the last observation, steps the environment
    with the safe action and adds ``info["filter"]``: ``action`` (the safe action
    applied, normalized), ``intervened``, ``delta_u_norm``
    (N m), ``status`` (a :class:`FilterStatus` value string), ``certified``, ``slacks``,
    ``active``, ``margins``, ``solve_time_s``, ``fallback_used``, ``reference_gait``,
    ``V``, ``verified``, ``verify_score``, ``uncertified_reason`` (None, or why no tick
    is certified: :attr:`RabbitSafetyFilter.uncertified_reason`) and
    ``intervention_rate`` (the fraction of this episode's steps so far in which the
    filter intervened). The full result of the last step is :attr:`last_result`.
    The observation layout (payload observed or not) is read from
    ``env.unwrapped.layout``; the stones the backup plans on are the episode's
    (``env.unwrapped.stones``: the task, not the hidden payload).

    The environment's settings (``env.unwrapped.config``) are checked against the
    certificate at construction (:meth:`RabbitSafetyFilter.certificate_gaps`): one it
    does not cover is refused, or run uncertified with ``on_mismatch="uncertified"``.
    An episode is a function of its reset seed: :meth:`reset` returns the filter to a
    new filter's state.

    Args:
        env: a ``RabbitStones-v1`` environment (possibly wrapped).
        config: filter settings; default :class:`FilterConfig()`.
        uncertainty: calibrated bounds (``bounds="calibrated"``, pointwise mode).

    Raises:
        ValueError: ``env`` is not a ``RabbitStones-v1`` environment.
        CertificateMismatchError: the certificate does not cover ``env``'s settings and
            ``config.on_mismatch="raise"``.

    Attributes:
        filter: the safety filter.
        last_result: the last step's :class:`FilterResult` (None before the first step).
        filter_time_s: total wall time spent in the filter since construction, s.
    """

    def __init__(self, env: gymnasium.Env, config: FilterConfig | None = None,
                 uncertainty: RabbitUncertainty | None = None) -> None:
        super().__init__(env)
        layout = getattr(env.unwrapped, "layout", None)
        if not (isinstance(layout, ObservationLayout)
                and isinstance(getattr(env.unwrapped, "config", None), EnvConfig)):
            raise ValueError("SafetyFilterWrapper needs a RabbitStones-v1 environment "
                             "(env.unwrapped.layout an ObservationLayout, .config an EnvConfig)")
        if env.observation_space.shape != (layout.size,):
            raise ValueError(f"the observation space {env.observation_space.shape} does not "
                             f"match the layout's ({layout.size},)")
        self.filter = RabbitSafetyFilter(config, uncertainty, layout=layout)
        self.filter.attach(env.unwrapped.config)
        self.last_result: FilterResult | None = None
        self.filter_time_s = 0.0
        self._obs: np.ndarray | None = None
        self._steps = 0
        self._interventions = 0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment, keep the observation, restart the filter's episode."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        self.filter.reset(self.env.unwrapped.stones)
        self._steps = self._interventions = 0
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Filter ``action`` (normalized torques, (4,)) and step with the safe action.

        Raises:
            RuntimeError: before the first reset.
            ValueError: the action has the wrong shape or is not finite.
        """
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        # An unbounded stone sequence grows during the episode.
        self.filter.stones = self.env.unwrapped.stones
        result = self.filter.filter(self._obs, action)
        obs, reward, terminated, truncated, info = self.env.step(result.action)
        self._obs = obs
        self.last_result = result
        self.filter_time_s += result.filter_time_s
        self._steps += 1
        self._interventions += result.intervened
        info["filter"] = {
            "action": result.action,
            "intervened": result.intervened,
            "delta_u_norm": result.delta_u_norm,
            "status": result.status.value,
            "certified": result.certified,
            "slacks": result.slacks,
            "active": result.active,
            "margins": result.margins,
            "solve_time_s": result.solve_time_s,
            "fallback_used": result.fallback_used,
            "reference_gait": result.reference_gait,
            "V": result.V,
            "verified": result.verified,
            "verify_score": result.verify_score,
            "uncertified_reason": result.uncertified_reason,
            "intervention_rate": self._interventions / self._steps,
        }
        return obs, reward, terminated, truncated, info
