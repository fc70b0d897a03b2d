r"""A robust CBF safety filter for any policy on ``RabbitStones-v0`` (paper sec. 4-6).

The filter takes a desired torque ``u_des`` (normalized like the environment's actions)
and returns the torque closest to it, in the weighted norm ``W``, that satisfies the
paper's robust constraints on the true (payload-carrying) robot:

    minimize    (u - u_des)' diag(W) (u - u_des)  [+ p delta^2 with the soft CLF]
    subject to  robust footstep ECBFs B1, B2 (eq. 40-41, 24)
                robust contact rows N >= delta_N, |F| <= k_f N (eq. 42-43)
                |u| <= u_max                                         (torque bounds)
                [robust RES-CLF toward the shipped gait, relaxed by delta]

Virtual input. Every row is affine in the virtual input ``mu`` of the nominal model's
input-output linearization of the shipped gait, ``u = u* + U mu`` (eq. 27-28), because
that is where the calibrated uncertainty of :mod:`safety_filter.rabbit` is defined
(eq. 29-30, 35). ``U`` is invertible, so the map is a change of variables: the filter is
exactly the QP above written in ``mu``, with

    H_mu = 2 U' W U,    f_mu = 2 U' W (u* - u_des),

(the constant term dropped), solved by :class:`~safety_filter.robust_qp.RobustCBFCLFQP`.
Each tick mirrors ``agents.hzd.HZDController.control``: nominal stance dynamics,
``io_map``, the phase bin of the uncertainty, the rows of
:class:`~safety_filter.rabbit.RabbitConstraints`, one solve. The robot's state comes
from the observation alone (:class:`~stepstone_gym.observation.ObservationLayout`).

Guarantees and their limits. The torque bounds always hold (they are never relaxed,
and the fallbacks saturate). A robust row holds on the true robot on every tick where
the QP enforced it (status OPTIMAL, or RELAXED with zero slack on it: its margin is
>= 0) and the true model's error at the current state lies in the calibrated box of the
current phase bin: the contact rows (relative degree 0) on that very tick, the footstep
ECBFs as ``h1, h2 >= 0``, hence a landing inside the window, along a step on which
every tick is so (from ``B1, B2 >= 0``, up to the 1 ms zero-order hold). The limits:

* the boxes were calibrated on a tube around the gait
  (:class:`~safety_filter.rabbit.Tube`) for payloads 0-15 kg: a policy that drives the
  robot away from the gait leaves them, and then nothing is guaranteed;
* no row is control-invariant under the torque bounds: a command that is safe now can
  lead to a state where no admissible torque satisfies the contact or footstep rows.
  The relaxed QP then gives way on the lowest priority first (footstep before contact,
  never the torque bounds) and says so (``status``, ``slacks``, negative ``margins``);
* swing-foot scuffing behind the stance foot and falls are not constrained;
  ``stability="soft"`` only pulls toward the gait.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
import numpy as np

from safety_filter.clf import RESCLF
from safety_filter.exceptions import InfeasibleQPError, SolverError
from safety_filter.qp import DEFAULT_BACKEND, QPStatus
from safety_filter.rabbit import (
    ConstraintSettings,
    RabbitConstraints,
    RabbitUncertainty,
    assemble_tick,
)
from safety_filter.robust_qp import ConstraintGroup, FilterStatus, RobustCBFCLFQP, RobustQPConfig
from stepstone_gym import robot
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.model import GRAVITY, RabbitModel
from stepstone_gym.observation import ObservationLayout

#: Names of the constraint rows, per margin key of :class:`FilterResult.margins`, as
#: reported in :attr:`FilterResult.active`.
ROW_NAMES: Mapping[str, tuple[str, ...]] = {
    # B1 keeps the foot short of l_max, B2 beyond l_min (paper eq. 41).
    "footstep": ("footstep_upper", "footstep_lower"),
    # N - delta_N >= 0, k_f N - F >= 0, k_f N + F >= 0 (rows of safety_filter.rabbit).
    "contact": ("normal_force", "friction_forward", "friction_backward"),
    "clf": ("clf",),
    "input": ("torque_left_hip", "torque_left_knee", "torque_right_hip", "torque_right_knee"),
}
FALLBACKS = ("hzd", "passthrough", "raise")

# A ufunc reduction: no Python-level wrapper (np.sum has one) in the per-tick path.
_sum = np.add.reduce


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`RabbitSafetyFilter`, validated at construction (SI units).

    Attributes:
        weights: ``W`` (4,) of the objective ``(u - u_des)' diag(W) (u - u_des)``, per
            actuator (left hip, left knee, right hip, right knee), > 0, dimensionless on
            torques in N m. Equal weights (default) return the torque nearest to
            ``u_des`` in the Euclidean norm: all four actuators are alike (150 N m), so
            no joint's intent is cheaper to override than another's.
        stability: ``"off"``: safety constraints only, so a safe ``u_des`` passes
            unchanged. ``"soft"``: also the (robust when ``robust``) RES-CLF condition
            toward the shipped gait, ``V_dot + lambda V <= delta``, relaxed by ``delta``
            at the cost ``clf_penalty * delta^2``; it then modifies even safe commands
            that drive the outputs away from the gait.
        epsilon: RES-CLF time scale, s (as ``agents.hzd.HZDConfig``).
        clf_penalty: ``p`` of ``p delta^2``, in (N m)^2 per (unit of ``V_dot``)^2: with
            the default 1e4 a relaxation ``delta = 1`` costs as much as a 100 N m
            deviation from ``u_des``. ``Lg_V`` vanishes on the gait, so the CLF only bites
            once the outputs have drifted, and it takes a large ``p`` to matter:
            measured with uniformly random ``u_des`` (hybrid physics, static stones,
            4 episodes of 3 s), ``p <= 10`` fell or slipped within the first step,
            ``p = 1e2 .. 1e3`` walked 2-5 steps, ``p = 1e4`` 3-7 steps (two episodes
            still walking at 3 s).
        robust: enforce the rows for the worst case over the calibrated uncertainty
            (False: on the nominal model only).
        footstep, contact, torque: constraint groups on/off. With ``torque=False`` the
            QP ignores the actuator limits, but the environment still clips the action
            to +/-150 N m, and the other rows then hold only on ticks it did not clip.
        u_max: torque bound, N m, in (0, 150] (the environment's actuators: 150).
        gamma1, gamma: ECBF poles of the footstep barriers, 1/s.
        R1, R2: two-circle radii of the footstep barriers, m.
        delta_N_ratio: the normal-force floor is ``delta_N = delta_N_ratio m_max g`` with
            ``m_max`` the HEAVIEST robot the uncertainty declares (nominal 32 kg + the
            upper end of its payload range), so that ``N >= delta_N`` implies
            ``N >= delta_N_ratio m_true g`` for the true, unknown mass (the paper's and
            the environment's ``0.1 m g``).
        k_f: friction coefficient bound ``|F/N| <= k_f`` (the calibrated contact channel
            is for 0.8).
        backend: QP backend name (:func:`safety_filter.qp.available_backends`).
        infeasible_policy: ``"relax"`` (re-solve with penalized slacks, lowest priority
            first: footstep, then contact) or ``"raise"`` (raise on an infeasible QP).
        fallback: what to apply when the QP FAILS even after relaxation (solver failure
            or an infeasible relaxed QP, which leaves only the input bounds): ``"hzd"``
            the nominal gait's torque ``u*`` saturated to ``u_max``, ``"passthrough"``
            ``u_des`` clipped to ``u_max``, or ``"raise"``. Always reported
            (``FilterResult.fallback_used``).
        intervention_tol: ``||u - u_des||`` above which the filter counts as having
            intervened, N m; above the solvers' round-off on an inactive problem.
        active_tol: a row whose margin is below this is reported active, in the row's
            own unit (m/s^2 for the ECBFs, N for contact, N m for torques).
    """

    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    stability: Literal["off", "soft"] = "off"
    epsilon: float = 0.05
    clf_penalty: float = 1e4
    robust: bool = True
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
    fallback: Literal["hzd", "passthrough", "raise"] = "hzd"
    intervention_tol: float = 1e-3
    active_tol: float = 1e-6

    def __post_init__(self) -> None:
        weights = tuple(float(w) for w in np.asarray(self.weights, dtype=float).ravel())
        if len(weights) != robot.NU or not all(math.isfinite(w) and w > 0.0 for w in weights):
            raise ValueError(f"weights must be {robot.NU} finite numbers > 0, "
                             f"got {self.weights!r}")
        object.__setattr__(self, "weights", weights)
        for name in ("epsilon", "clf_penalty", "u_max", "gamma1", "gamma", "R1", "R2", "k_f",
                     "intervention_tol", "active_tol"):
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
        for name, choices in (("stability", ("off", "soft")),
                              ("infeasible_policy", ("relax", "raise")),
                              ("fallback", FALLBACKS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in ("robust", "footstep", "contact", "torque"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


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
        status: the QP's outcome: OPTIMAL, RELAXED (some rows given slack, see
            ``slacks``) or FAILED (``fallback_used`` says what was applied).
        slacks: group name -> slack of each row, zeros unless RELAXED, NaN when FAILED.
        active: names (:data:`ROW_NAMES`) of the rows whose margin is below
            ``active_tol`` (the binding and the violated ones).
        margins: group name, ``"clf"`` (soft stability) and ``"input"`` -> row values
            at the solution, >= 0 satisfied (worst case when robust), NaN when FAILED.
        solve_time_s: wall time of the QP (assembly and solves), s.
        filter_time_s: wall time of the whole tick (model query, rows, QP), s.
        iterations: QP backend iterations.
        fallback_used: None, or the fallback that produced ``u`` (``"hzd"`` or
            ``"passthrough"``).
        barriers: (h1, h2, B1, B2) of the footstep barriers (m, m, m/s, m/s) on the
            nominal model, or None without the footstep group.
    """

    action: np.ndarray
    u: np.ndarray
    u_des: np.ndarray
    intervened: bool
    delta_u_norm: float
    status: FilterStatus
    slacks: Mapping[str, np.ndarray]
    active: tuple[str, ...]
    margins: Mapping[str, np.ndarray]
    solve_time_s: float
    filter_time_s: float
    iterations: int
    fallback_used: str | None
    barriers: tuple[float, float, float, float] | None

    def __post_init__(self) -> None:
        if self.action.shape != (robot.NU,) or self.u.shape != (robot.NU,):
            raise ValueError(f"action and u must have shape ({robot.NU},)")
        if self.fallback_used not in (None, "hzd", "passthrough"):
            raise ValueError(f"fallback_used must be None, 'hzd' or 'passthrough', "
                             f"got {self.fallback_used!r}")


class RabbitSafetyFilter:
    """The robust CBF safety filter of RABBIT on observations (built once, reused).

    Args:
        config: filter settings; default :class:`FilterConfig()`.
        uncertainty: calibrated bounds; default the shipped calibration (payloads
            0-15 kg). Its payload range also sets ``delta_N`` (heaviest declared robot),
            robust or not.
        layout: the environment's observation layout (payload observed or not); default
            ``ObservationLayout()`` (24 entries).
        gait: the gait whose IO linearization defines ``mu``; default the shipped one
            (the calibration's).
        model: the filter's nominal model; default RABBIT without payload.

    Attributes:
        config, uncertainty, layout, gait, model: as given.
        delta_N: the normal-force floor, N.
        constraints: the row builder.
        qp: the QP core (structure fixed at construction).
    """

    def __init__(
        self,
        config: FilterConfig | None = None,
        uncertainty: RabbitUncertainty | None = None,
        layout: ObservationLayout | None = None,
        gait: Gait | None = None,
        model: RabbitModel | None = None,
    ) -> None:
        self.config = cfg = config or FilterConfig()
        if not isinstance(cfg, FilterConfig):
            raise ValueError(f"config must be a FilterConfig, got {type(cfg).__name__}")
        self.uncertainty = RabbitUncertainty.load() if uncertainty is None else uncertainty
        self.layout = ObservationLayout() if layout is None else layout
        self.gait = load_gait() if gait is None else gait
        self.model = RabbitModel() if model is None else model
        self.delta_N = cfg.delta_N_ratio * (
            self.model.mass + self.uncertainty.payload_range[1]) * GRAVITY
        self.constraints = RabbitConstraints(
            ConstraintSettings(gamma1=cfg.gamma1, gamma=cfg.gamma, R1=cfg.R1, R2=cfg.R2,
                               delta_N=self.delta_N, k_f=cfg.k_f),
            self.uncertainty if cfg.robust else None,
        )
        self._clf = RESCLF(robot.NU, cfg.epsilon) if cfg.stability == "soft" else None
        groups = []
        if cfg.footstep:
            groups.append(ConstraintGroup("footstep", 2, channel="swing", priority=1))
        if cfg.contact:
            groups.append(ConstraintGroup("contact", 3, channel="contact", priority=2))
        use_clf = self._clf is not None
        self.qp = RobustCBFCLFQP(RobustQPConfig(
            m_in=robot.NU, m_u=robot.NU, groups=groups,
            uncertainty=self.uncertainty.cores() if cfg.robust else {}, use_clf=use_clf,
            clf_channel="output" if use_clf and cfg.robust else None,
            clf_penalty=cfg.clf_penalty, robust=cfg.robust, backend=cfg.backend,
            infeasible_policy=cfg.infeasible_policy,
        ))
        self._W = np.array(cfg.weights)
        lim = cfg.u_max if cfg.torque else math.inf
        self._u_min = np.full(robot.NU, -lim)
        self._u_max = np.full(robot.NU, lim)
        # Fallback torques are clipped to what the environment can apply either way.
        self._clip = min(lim, robot.U_MAX)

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
                it failed after relaxation and ``fallback="raise"``.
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
        sd = self.model.stance_dynamics(d.q, d.qd, d.stance)
        tick = assemble_tick(self.constraints, self.qp, self.gait, sd, d.q, d.qd, d.phase,
                             d.window, cfg.footstep, cfg.contact, self._clf, cfg.robust)
        u_star, U, barriers = tick.u_star, tick.U, tick.barriers
        WU = self._W[:, None] * U
        H_mu = 2.0 * (U.T @ WU)
        f_mu = 2.0 * (WU.T @ (u_star - u_des_nm))
        res = self.qp.solve(H_mu, f_mu, u_star, U, self._u_min, self._u_max, tick.rows,
                            tick.clf_row)

        fallback = None
        if res.ok:
            u = res.u
        elif cfg.fallback == "raise":
            message = f"the safety QP failed even after relaxation ({res.qp_status.value})"
            if res.qp_status is QPStatus.INFEASIBLE:
                raise InfeasibleQPError(message, res)
            raise SolverError(message)
        else:
            fallback = cfg.fallback
            u = np.clip(u_star if fallback == "hzd" else u_des_nm, -self._clip, self._clip)
        du = u - u_des_nm
        delta_u_norm = math.sqrt(du @ du)
        tol = cfg.active_tol
        active = tuple(
            name
            for key, values in res.margins.items()
            for name, value in zip(ROW_NAMES[key], values.tolist(), strict=True)
            if value < tol
        )
        return FilterResult(
            # Only torque=False leaves u unbounded: the action is what the env will apply.
            action=np.maximum(np.minimum(u / robot.U_MAX, 1.0), -1.0), u=u, u_des=u_des_nm,
            intervened=delta_u_norm > cfg.intervention_tol, delta_u_norm=delta_u_norm,
            status=res.status, slacks=res.slacks, active=active, margins=res.margins,
            solve_time_s=res.solve_time_s, filter_time_s=time.perf_counter() - start,
            iterations=res.iterations, fallback_used=fallback, barriers=barriers,
        )


class SafetyFilterWrapper(gymnasium.Wrapper):
    """``RabbitStones-v0`` whose every action passes through :class:`RabbitSafetyFilter`.

    ``step(action)`` filters ``action`` on the last observation, steps the environment
    with the safe action and adds ``info["filter"]``: ``intervened``, ``delta_u_norm``
    (N m), ``status`` (a :class:`FilterStatus` value string), ``slacks``, ``active``,
    ``margins``, ``solve_time_s``, ``fallback_used`` and ``intervention_rate`` (the
    fraction of this episode's steps so far in which the filter intervened). The full
    result of the last step is :attr:`last_result`. The observation layout (payload
    observed or not) is read from ``env.unwrapped.layout``.

    Args:
        env: a ``RabbitStones-v0`` environment (possibly wrapped).
        config: filter settings; default :class:`FilterConfig()`.
        uncertainty: calibrated bounds; default the shipped ones.

    Attributes:
        filter: the safety filter.
        last_result: the last step's :class:`FilterResult` (None before the first step).
        filter_time_s: total wall time spent in the filter since construction, s.
    """

    def __init__(self, env: gymnasium.Env, config: FilterConfig | None = None,
                 uncertainty: RabbitUncertainty | None = None) -> None:
        super().__init__(env)
        layout = getattr(env.unwrapped, "layout", None)
        if not isinstance(layout, ObservationLayout):
            raise ValueError("SafetyFilterWrapper needs a RabbitStones-v0 environment "
                             "(env.unwrapped.layout must be an ObservationLayout)")
        if env.observation_space.shape != (layout.size,):
            raise ValueError(f"the observation space {env.observation_space.shape} does not "
                             f"match the layout's ({layout.size},)")
        self.filter = RabbitSafetyFilter(config, uncertainty, layout=layout)
        self.last_result: FilterResult | None = None
        self.filter_time_s = 0.0
        self._obs: np.ndarray | None = None
        self._steps = 0
        self._interventions = 0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment, keep the observation, restart the intervention count."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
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
        result = self.filter.filter(self._obs, action)
        obs, reward, terminated, truncated, info = self.env.step(result.action)
        self._obs = obs
        self.last_result = result
        self.filter_time_s += result.filter_time_s
        self._steps += 1
        self._interventions += result.intervened
        info["filter"] = {
            "intervened": result.intervened,
            "delta_u_norm": result.delta_u_norm,
            "status": result.status.value,
            "slacks": result.slacks,
            "active": result.active,
            "margins": result.margins,
            "solve_time_s": result.solve_time_s,
            "fallback_used": result.fallback_used,
            "intervention_rate": self._interventions / self._steps,
        }
        return obs, reward, terminated, truncated, info

