r"""A robust safety filter for any policy on ``RabbitStones-v1`` (paper sec. 4-6).

The filter takes a desired torque ``u_des`` (normalized like the environment's actions)
and returns the torque closest to it, in the weighted norm ``W``, that satisfies the
paper's robust constraints on the true (payload-carrying) robot and keeps the robot in
a set from which its backup controller walks on:

    minimize    (u - u_des)' diag(W) (u - u_des)
    subject to  robust footstep ECBFs B1, B2 (eq. 40-41, 24)
                robust contact rows N >= delta_N, |F| <= k_f N (eq. 42-43)
                |u| <= u_max                                         (torque bounds)
                the authority rule's rows (the backup's tube, below)

Virtual input. Every row is affine in the virtual input ``mu`` of the nominal model's
input-output linearization of the reference gait, ``u = u* + U mu`` (eq. 27-28), where
the uncertainty is defined (eq. 29-30, 35). ``U`` is invertible, so this is a change of
variables: ``H_mu = 2 U' W U``, ``f_mu = 2 U' W (u* - u_des)``. The robot's state comes
from the observation alone (:class:`~stepstone_gym.observation.ObservationLayout`).

Bounds. By default the robust rows use the certified bounds of
:mod:`safety_filter.rabbit.rows` (exact per state for every payload of the declared set;
``stepstone check-bounds`` falsifies them), ``bounds="calibrated"`` the tube
calibration.

The authority rule. Each tick the filter validates and decodes the observation, lets
the backup (the robust HZD controller over the gait library) plan the step's gait at a
step's start, and asks its *authority* strategy (:mod:`safety_filter.filter.authority`)
for the applied torque. Each strategy's class holds its rule and the argument of its
guarantee, with its limits:

* :class:`~safety_filter.filter.authority.Tube` (default): the policy's torque within a
  tube around the backup's, closing as the backup's RES-CLF value rises; where the
  backup's or the filter's QP fails, the backup's torque.
* :class:`~safety_filter.filter.authority.Predictive`: the policy's torque through the
  rows alone on blocks verified, on the backup's planning models, to leave a state from
  which the backup lands the next stones; elsewhere the backup's torque.
* :class:`~safety_filter.filter.authority.Pointwise`: the rows alone on one gait,
  relaxed in priority order when infeasible (the earlier filter).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import gymnasium
import numpy as np

from safety_filter.core.robust_qp import RobustCBFCLFQP
from safety_filter.exceptions import CertificateMismatchError
from safety_filter.filter.authority import (
    AUTHORITY_CONFIGS,
    Authority,
    AuthorityConfig,
    FilterResult,
    TubeConfig,
)
from safety_filter.options import BACKUP_GAITS
from safety_filter.rabbit.contact import contact_model
from safety_filter.rabbit.controller import HZDConfig
from safety_filter.rabbit.fastpath import CompiledFilterQP, CompiledHZDController
from safety_filter.rabbit.library import (
    FAMILY_PLANNER,
    GaitLibrary,
    LibraryGait,
    RolloutPlanner,
    family_library,
    shipped_library,
)
from safety_filter.rabbit.rows import (
    RabbitUncertainty,
    rabbit_qp,
)
from stepstone_gym import robot
from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.observation import ObservationLayout
from stepstone_gym.stones import StoneSequence

ON_MISMATCH = ("raise", "uncertified")
#: Why no tick is certified on MuJoCo: the certificate is a property of the rigid model.
SOFT_CONTACT = ("physics 'mujoco': the rows are certified on the rigid model (pinned stance "
                "foot, plastic impact); on MuJoCo they are written for its soft contact "
                "(safety_filter.rabbit.contact) and what they do is measured (stepstone "
                "falsify), not certified")
FALLBACKS = ("backup", "hzd", "passthrough", "raise")
#: The rows whose holding makes a tick certified (the tube and the CLF are devices).
SAFETY_GROUPS = ("footstep", "contact")

# A ufunc reduction: no Python-level wrapper (np.sum has one) in the per-tick path.
_sum = np.add.reduce


#: The backup's default settings: the paper's robust QP (CLF, footstep ECBFs, contact,
#: torque) with the certified bounds for 0-15 kg, on the physics' own contact.
PAPER_BACKUP = HZDConfig.paper("robust")


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`RabbitSafetyFilter`, validated at construction (SI units).

    The settings nest by owner. The rows and the backup controller are one thing: the
    filter's robust rows are the backup's own (the same epsilon, bounds, declared payload
    set, ECBF poles, contact and torque rows), so ``backup`` is the backup controller's
    :class:`~safety_filter.rabbit.controller.HZDConfig`, used as it is. The authority
    rule's settings nest in ``authority``, one frozen dataclass per strategy
    (:mod:`safety_filter.filter.authority`): a rule's settings are validated where they
    are defined, and no rule's field sits unused in another's configuration. The command
    line names a rule: ``authority`` also takes a strategy's name for its defaults
    (``FilterConfig(authority="predictive")``), which becomes that config object at
    construction, so ``config.authority`` is always one. What stays flat is the filter's
    own: its objective, fallback, backup gaits and planner, and what it reports.

    Attributes:
        authority: the authority rule, an :class:`~safety_filter.filter.authority.
            AuthorityConfig` or the name of one (``"tube"``: :class:`~safety_filter.
            filter.authority.TubeConfig`, the default; ``"predictive"``; ``"pointwise"``:
            the rows alone on one gait, without the backup).
        backup: the rows' and the backup controller's settings (:data:`PAPER_BACKUP`
            by default). Its ``robust`` and ``bounds`` say what a tick's ``certified``
            claims (certified bounds: every payload of ``declared_payload_kg``, whose
            upper end also sets ``delta_N`` and whose ends are the backup planner's
            models; the wrapper refuses an environment whose payload sampling range,
            ``RabbitStones-v1``'s ``payload_range``, is not inside it:
            :meth:`RabbitSafetyFilter.certificate_gaps`). With ``torque=False`` the QP
            ignores the actuator limits, but the environment still clips the action to
            +/-150 N m, and the other rows then hold only on ticks it did not clip.
            ``contact_model`` None (the default) is the environment physics' own, chosen
            by :class:`SafetyFilterWrapper` (the rigid model on the hybrid backend,
            MuJoCo's soft contact on MuJoCo). The backup needs its CLF (``use_clf``: the
            tube's measure) and relaxes its QP where infeasible (``infeasible_policy=
            "relax"``: ``fallback="raise"`` is the filter's way to raise instead).
        weights: ``W`` (4,) of the objective ``(u - u_des)' diag(W) (u - u_des)``, per
            actuator (left hip, left knee, right hip, right knee), > 0, dimensionless on
            torques in N m. Equal weights (default) return the torque nearest to
            ``u_des`` in the Euclidean norm: all four actuators are alike (150 N m), so
            no joint's intent is cheaper to override than another's.
        fallback: what to apply when no QP solution is usable: ``"backup"`` (the default:
            the backup controller's action, possibly relaxed), ``"hzd"`` the gait's
            torque ``u*`` saturated to ``u_max``, ``"passthrough"`` ``u_des`` clipped to
            ``u_max``, or ``"raise"``. Always reported (``FilterResult.fallback_used``).
        gaits: the backup's gaits: ``"library"`` (the shipped three,
            :func:`~safety_filter.rabbit.library.shipped_library`) or ``"family"`` (the
            gait family's members, :func:`~safety_filter.rabbit.library.family_library`;
            certified bounds only).
        planner: the backup's gait planner; default ``RolloutPlanner()`` for the
            library, :data:`~safety_filter.rabbit.library.FAMILY_PLANNER` for the family.
        compiled: run the tick (the backup's and the filter's QPs) and the planner's
            rollouts as compiled calls (:mod:`safety_filter.rabbit.fastpath`) where the
            configuration has them (a rule with the backup, certified bounds, the
            "activeset" backend, fallback "backup" or "raise"): the same results as the
            Python path, to the bit.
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

    authority: AuthorityConfig | Literal["tube", "predictive", "pointwise"] = TubeConfig()
    backup: HZDConfig = PAPER_BACKUP
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    fallback: Literal["backup", "hzd", "passthrough", "raise"] = "backup"
    gaits: Literal["library", "family"] = "library"
    planner: RolloutPlanner | None = None
    compiled: bool = True
    on_mismatch: Literal["raise", "uncertified"] = "raise"
    intervention_tol: float = 1e-3
    active_tol: float = 1e-6

    def __post_init__(self) -> None:
        if isinstance(self.authority, str):
            if self.authority not in AUTHORITY_CONFIGS:
                raise ValueError(f"authority must be one of {tuple(AUTHORITY_CONFIGS)} or an "
                                 f"AuthorityConfig, got {self.authority!r}")
            object.__setattr__(self, "authority", AUTHORITY_CONFIGS[self.authority]())
        elif not isinstance(self.authority, AuthorityConfig):
            raise ValueError(f"authority must be an AuthorityConfig or one of "
                             f"{tuple(AUTHORITY_CONFIGS)}, got {self.authority!r}")
        _check_backup(self.backup)
        weights = tuple(float(w) for w in np.asarray(self.weights, dtype=float).ravel())
        if len(weights) != robot.NU or not all(math.isfinite(w) and w > 0.0 for w in weights):
            raise ValueError(f"weights must be {robot.NU} finite numbers > 0, "
                             f"got {self.weights!r}")
        object.__setattr__(self, "weights", weights)
        for name in ("intervention_tol", "active_tol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0
            ):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name, choices in (("fallback", FALLBACKS), ("on_mismatch", ON_MISMATCH),
                              ("gaits", BACKUP_GAITS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        if not isinstance(self.compiled, bool):
            raise ValueError(f"compiled must be a bool, got {self.compiled!r}")
        if self.planner is not None and not isinstance(self.planner, RolloutPlanner):
            raise ValueError(f"planner must be a RolloutPlanner, got {self.planner!r}")
        if self.gaits == "family" and self.calibrated:
            raise ValueError("the gait family's members have no calibrated bounds: "
                             "gaits='family' needs bounds='certified'")
        self.authority.check(self)

    @property
    def backup_planner(self) -> RolloutPlanner:
        """The backup's planner: ``planner``, else the default of the backup's gaits."""
        if self.planner is not None:
            return self.planner
        return FAMILY_PLANNER if self.gaits == "family" else RolloutPlanner()

    @property
    def calibrated(self) -> bool:
        """Robust rows on the shipped calibrations (``bounds="calibrated"``), not certified."""
        return self.backup.robust and self.backup.bounds == "calibrated"

    def for_physics(self, physics: str) -> FilterConfig:
        """This config with the contact model of ``physics`` where the backup names none."""
        if self.backup.contact_model is not None:
            return self
        return replace(self, backup=replace(self.backup, contact_model=contact_model(physics)))


def _check_backup(backup: Any) -> None:
    """Refuse backup settings the filter cannot run (:attr:`FilterConfig.backup`)."""
    if not isinstance(backup, HZDConfig):
        raise ValueError(f"backup must be an HZDConfig, got {backup!r}")
    if backup.u_max > robot.U_MAX:
        raise ValueError(f"backup.u_max must be <= {robot.U_MAX} N m (the actuators' limit), "
                         f"got {backup.u_max!r}")
    if not backup.use_clf:
        raise ValueError("backup.use_clf must be True: the backup's RES-CLF is its "
                         "stability and the tube's measure")
    if backup.infeasible_policy != "relax":
        raise ValueError("backup.infeasible_policy must be 'relax' (FilterConfig's "
                         "fallback='raise' raises where no QP solution is usable)")


class RabbitSafetyFilter:
    """The robust safety filter of RABBIT on observations (built once, reused).

    Call :meth:`reset` with the episode's stones before its first tick (the backup
    plans on them; :class:`SafetyFilterWrapper` does it).

    Args:
        config: filter settings; default :class:`FilterConfig()`.
        uncertainty: calibrated bounds of the pointwise rule's gait (``bounds=
            "calibrated"``); default the shipped calibration.
        layout: the environment's observation layout (payload observed or not); default
            ``ObservationLayout()`` (the default environment's 67 entries).
        gait: the pointwise rule's gait; default the shipped one.
        library: the backup's gaits (a rule with the backup); default those
            ``config.gaits`` names.

    Attributes:
        config, layout: as given.
        library: the backup (:class:`~safety_filter.rabbit.library.GaitLibrary`; one gait
            for the pointwise rule).
        delta_N: the normal-force floor, N.
        qp: the filter's QP core (structure fixed at construction).
        compiled_qp: the backup's and the filter's QPs as one compiled call
            (:class:`~safety_filter.rabbit.fastpath.CompiledFilterQP`), or None where the
            configuration has none (``FilterConfig.compiled``).
        authority: the authority strategy (:mod:`safety_filter.filter.authority`), built
            by ``config.authority``.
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
        calibrated = cfg.calibrated
        with_backup = cfg.authority.backup
        planner = cfg.planner
        if with_backup:
            entries = (tuple(library) if library is not None else
                       family_library() if cfg.gaits == "family" else
                       shipped_library(calibrated))
            planner = cfg.backup_planner
        else:
            if calibrated and uncertainty is None:
                uncertainty = RabbitUncertainty.load()
            entries = (LibraryGait(load_gait() if gait is None else gait,
                                   uncertainty if calibrated else None),)
        self.library = GaitLibrary(entries, cfg.backup, planner,
                                   compiled=cfg.compiled)
        backup = self.library.controllers[0]
        self.delta_N = backup.delta_N
        self.qp = self.new_qp()
        self.compiled_qp: CompiledFilterQP | None = None
        if (cfg.compiled and with_backup and not calibrated and cfg.backup.robust
                and cfg.fallback in ("backup", "raise")
                and all(isinstance(c, CompiledHZDController) for c in self.library.controllers)):
            self.compiled_qp = CompiledFilterQP(self.qp, backup)
        self._no_certificate = (
            None if cfg.backup.robust and not calibrated else
            "calibrated bounds, not certified ones" if cfg.backup.robust else
            "nominal rows (robust=False)")
        self.uncertified_reason = self._no_certificate
        self.stones: StoneSequence | None = None
        self._stance: int | None = None
        self.authority: Authority = cfg.authority.strategy(self)

    def new_qp(self) -> RobustCBFCLFQP:
        """A filter QP core with this filter's rows and rule (its own warm starts)."""
        cfg = self.config
        return rabbit_qp(self.library.controllers[0].constraints.bounds,
                         footstep=cfg.backup.footstep, contact=cfg.backup.contact,
                         backend=cfg.backup.backend,
                         **cfg.authority.qp_options())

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
        that refuses the environment: there the filter runs uncertified
        (:data:`SOFT_CONTACT`, :meth:`attach`).

        Args:
            env: the environment's settings (``env.unwrapped.config``).
        """
        cfg = self.config
        gaps = []
        lo, hi = cfg.backup.declared_payload_kg
        if not lo <= env.payload_range[0] <= env.payload_range[1] <= hi:
            gaps.append(f"payload_range {env.payload_range} kg is not inside "
                        f"declared_payload_kg {cfg.backup.declared_payload_kg}")
        if env.payload_offset_range != (0.0, 0.0):
            gaps.append(f"payload_offset_range {env.payload_offset_range} m: the certified "
                        f"bounds hold for a payload at the torso's centre of mass")
        k_f = self.library.controllers[0].config.friction_bound
        if cfg.backup.contact and env.friction < k_f:
            gaps.append(f"friction {env.friction} is below the contact rows' k_f {k_f}")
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
        if env.physics == "mujoco":
            gaps = (*gaps, SOFT_CONTACT)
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
        self.authority.reset()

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
            InfeasibleQPError: the QP is infeasible and the pointwise rule's
                ``infeasible_policy="raise"``, or no solution is usable and
                ``fallback="raise"``.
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
        d = self.layout.decode(obs)
        if int(d.stance) != self._stance:  # a step starts: the backup plans its gait
            self._stance = int(d.stance)
            if self.stones is not None:
                self.library.start_step(self.stones, d.q, d.qd, d.stance)
        return self.authority.decide(d, u_des_nm, start)


class SafetyFilterWrapper(gymnasium.Wrapper):
    """``RabbitStones-v1`` whose every action passes through :class:`RabbitSafetyFilter`.

    ``step(action)`` filters ``action`` on the last observation, steps the environment
    with the safe action and adds ``info["filter"]``: ``action`` (the safe action
    applied, normalized), ``intervened``, ``delta_u_norm``
    (N m), ``status`` (a :class:`FilterStatus` value string), ``certified``, ``slacks``,
    ``active``, ``margins``, ``solve_time_s``, ``fallback_used``, ``reference_gait``,
    ``V``, ``verified``, ``verify_score``, ``uncertified_reason`` (None, or why no tick
    is certified: :attr:`RabbitSafetyFilter.uncertified_reason`), ``plan_verified``
    (whether the backup's plan for the step lands what it previews) and
    ``intervention_rate`` (the fraction of this episode's steps so far in which the
    filter intervened). The full result of the last step is :attr:`last_result`.
    The observation layout (payload observed or not) is read from
    ``env.unwrapped.layout``; the stones the backup plans on are the episode's
    (``env.unwrapped.stones``: the task, not the hidden payload).

    The rows are written for the environment's physics' contact
    (:meth:`FilterConfig.for_physics`, unless the config names a contact model), and
    the environment's settings (``env.unwrapped.config``) are checked against the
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
        physics = env.unwrapped.config.physics
        self.filter = RabbitSafetyFilter((config or FilterConfig()).for_physics(physics),
                                         uncertainty, layout=layout)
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
            "plan_verified": result.plan_verified,
            "intervention_rate": self._interventions / self._steps,
        }
        return obs, reward, terminated, truncated, info
