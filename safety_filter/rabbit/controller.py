"""The HZD controller: input-output linearization on a periodic gait + (robust) CBF-CLF-QP.

The controller works on states (q, qd, stance, window); the observation-based agents
are in ``agents`` (:class:`agents.hzd.HZDAgent`). It lives in the safety filter's
package because it is the filter's backup controller (:mod:`safety_filter.filter.wrapper`).

Each tick, on the controller's *nominal* model (no payload):

1. IO linearization of the gait's virtual constraints (paper eq. 4-6, 27-28):
   ``y_ddot = Lf2_y + LgLf_y u``; ``u = u* + (LgLf_y)^-1 mu``.
2. The unified QP of eq. (36) in the virtual input ``mu`` (4,):
   ``min mu'mu + p delta^2`` subject to the (robust) RES-CLF, the (robust) time-varying
   footstep ECBFs h1, h2 (eq. 40-41), the (robust) contact constraints
   ``N >= delta_N``, ``|F| <= k_f N`` and the torque bounds ``|u| <= u_max``. Each group
   is one flag; ``robust`` adds the worst case over the calibrated uncertainty box
   (channels ``"output"`` = y_ddot, ``"swing"`` = swing-foot acceleration,
   ``"contact"`` = contact force; see :mod:`safety_filter.core.robust_qp`).

``delta_N = 0.1 m g`` uses the heaviest robot the uncertainty declares (nominal mass +
the payload range's upper end), so that the bound holds for the true, unknown mass.
If the QP fails even after relaxation, the controller applies the saturated
``u*`` and says so (``HZDOutput.fallback``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safety_filter.core.clf import RESCLF
from safety_filter.core.robust_qp import QPResult
from safety_filter.options import CONTROLLERS, DEFAULT_BACKEND
from safety_filter.rabbit.contact import RIGID, ContactModel
from safety_filter.rabbit.rows import (
    BOUNDS,
    ConstraintSettings,
    PayloadSet,
    RabbitConstraints,
    RabbitUncertainty,
    TickData,
    TickRows,
    assemble_tick,
    rabbit_qp,
)
from stepstone_gym import robot
from stepstone_gym.footstep import R1_DEFAULT, R2_DEFAULT
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.model import GRAVITY, PayloadResponse, RabbitModel, StanceDynamics
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow
from stepstone_gym.validation import check_choice, check_payload_range


@dataclass(frozen=True)
class HZDConfig:
    """Settings of :class:`HZDController` (SI units).

    Attributes:
        epsilon: RES-CLF time scale, s (PD-equivalent gains 1/eps^2, 2/eps).
        clf_penalty: p, weight of the CLF relaxation delta^2.
        u_max: torque bound, N m.
        use_clf, footstep, contact, torque: constraint groups on/off.
        robust: enforce the worst case over the uncertainty bounds.
        bounds: "certified" (exact per-state bounds for the payload set
            ``declared_payload_kg``; :class:`~safety_filter.rabbit.rows.PayloadSet`) or
            "calibrated" (boxes sampled on the gait's tube, given to the controller).
        declared_payload_kg: the declared payload set of the certified bounds,
            (lo, hi), kg (not the environment's ``payload_range``, the hidden
            payload's sampling range).
        gamma1, gamma: ECBF poles of the footstep barriers, 1/s (eq. 23-24).
        R1, R2: two-circle radii, m.
        delta_N_ratio: N >= delta_N_ratio * m_max * g.
        k_f: friction coefficient of the contact constraint.
        contact_model: the stance contact the rows are written for
            (:mod:`safety_filter.rabbit.contact`): :data:`RIGID` (the paper's) or MuJoCo's
            soft contact; its friction scale multiplies ``k_f``. None (the default): the
            rigid model for a controller on its own; as a safety filter's backup
            (:attr:`~safety_filter.filter.wrapper.FilterConfig.backup`), the
            environment physics' own (:meth:`~safety_filter.filter.wrapper.FilterConfig.
            for_physics`).
        backend: QP backend name.
        infeasible_policy: "relax" or "raise" (see safety_filter.core.robust_qp).
    """

    epsilon: float = 0.05
    clf_penalty: float = 1e3
    u_max: float = robot.U_MAX
    use_clf: bool = True
    footstep: bool = False
    contact: bool = False
    torque: bool = True
    robust: bool = False
    bounds: str = "certified"
    declared_payload_kg: tuple[float, float] = (0.0, 15.0)
    gamma1: float = 100.0
    gamma: float = 100.0
    R1: float = R1_DEFAULT
    R2: float = R2_DEFAULT
    delta_N_ratio: float = 0.1
    k_f: float = 0.8
    contact_model: ContactModel | None = None
    backend: str = DEFAULT_BACKEND
    infeasible_policy: str = "relax"

    @classmethod
    def paper(cls, controller: str = "robust", backend: str | None = None,
              bounds: str = "certified", contact_model: ContactModel | None = None
              ) -> HZDConfig:
        """The paper's unified QP: CLF, footstep ECBFs, contact, torque; robust or not.

        Args:
            controller: "robust" (worst case over the uncertainty bounds) or "nominal".
            backend: QP backend name; default DAQP.
            bounds: "certified" or "calibrated" (see the class attributes).
            contact_model: the stance contact of the rows (the physics' own:
                :func:`~safety_filter.rabbit.contact.contact_model`); None: see the
                class attributes.
        """
        check_choice("controller", controller, CONTROLLERS)
        kw = {} if backend is None else {"backend": backend}
        return cls(footstep=True, contact=True, robust=controller == "robust", bounds=bounds,
                   contact_model=contact_model, **kw)

    @property
    def stance_contact(self) -> ContactModel:
        """The contact model the rows are written for (``contact_model``, else rigid)."""
        return RIGID if self.contact_model is None else self.contact_model

    @property
    def friction_bound(self) -> float:
        """The friction rows' coefficient: ``k_f`` times the contact model's scale."""
        return self.k_f * self.stance_contact.friction_scale

    def __post_init__(self) -> None:
        for name in ("epsilon", "clf_penalty", "u_max", "gamma1", "gamma", "R1", "R2", "k_f"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                    isinstance(value, (int, float)) and np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if isinstance(self.delta_N_ratio, bool) or not (
                isinstance(self.delta_N_ratio, (int, float)) and 0.0 <= self.delta_N_ratio < 1.0):
            raise ValueError(f"delta_N_ratio must be in [0, 1), got {self.delta_N_ratio!r}")
        for name in ("use_clf", "footstep", "contact", "torque", "robust"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        check_choice("bounds", self.bounds, BOUNDS)
        if self.contact_model is not None and not isinstance(self.contact_model, ContactModel):
            raise ValueError(f"contact_model must be a ContactModel or None, got "
                             f"{self.contact_model!r}")
        object.__setattr__(self, "declared_payload_kg",
                           check_payload_range(self.declared_payload_kg, "declared_payload_kg"))


@dataclass(frozen=True)
class HZDOutput:
    """One controller tick.

    Attributes:
        u: torques in actuator order, (4,), N m.
        qp: the QP result (status, slacks, margins, solve time).
        y, y_dot: outputs and rates, (4,) each.
        V: CLF value.
        s: gait phase.
        fallback: True when the QP failed and the saturated u* was applied.
        barriers: (h1, h2, B1, B2) when the footstep group is on, else None.
        tick: the tick's QP data (rows, IO linearization, factors), which a safety
            filter built on this controller reuses.
    """

    u: np.ndarray
    qp: QPResult
    y: np.ndarray
    y_dot: np.ndarray
    V: float
    s: float
    fallback: bool
    barriers: tuple[float, float, float, float] | None
    tick: TickData


class HZDController:
    """HZD controller on the nominal model with the (robust) CBF-CLF-QP.

    Args:
        config: controller settings.
        gait: the periodic gait; default the packaged one.
        model: the controller's nominal model; default RABBIT without payload, with the
            config's contact model's settling rate.
        uncertainty: calibrated bounds (needed when ``config.robust`` with
            ``bounds="calibrated"``). The declared payload set (the calibration's or
            ``config.declared_payload_kg``) also sets delta_N (heaviest declared robot).
    """

    def __init__(
        self,
        config: HZDConfig | None = None,
        gait: Gait | None = None,
        model: RabbitModel | None = None,
        uncertainty: RabbitUncertainty | None = None,
    ) -> None:
        self.config = cfg = config or HZDConfig()
        self.gait = gait or load_gait()
        self.model = model or RabbitModel(contact_rate=cfg.stance_contact.rate)
        self.clf = RESCLF(robot.NU, cfg.epsilon)
        self.uncertainty = uncertainty
        bounds = None
        if cfg.robust and cfg.bounds == "certified":
            bounds = PayloadSet(cfg.declared_payload_kg)
        elif cfg.robust:
            if uncertainty is None:
                raise ValueError("a robust controller with calibrated bounds needs them")
            bounds = uncertainty
        self.certified = isinstance(bounds, PayloadSet)
        declared = bounds if bounds is not None else uncertainty
        payload_max = declared.payload_range[1] if declared is not None else 0.0
        self.delta_N = cfg.delta_N_ratio * (self.model.mass + payload_max) * GRAVITY
        self.constraints = RabbitConstraints(
            ConstraintSettings(gamma1=cfg.gamma1, gamma=cfg.gamma, R1=cfg.R1, R2=cfg.R2,
                               delta_N=self.delta_N, k_f=cfg.friction_bound),
            bounds,
        )
        self.qp = rabbit_qp(bounds, footstep=cfg.footstep, contact=cfg.contact,
                            use_clf=cfg.use_clf, clf_penalty=cfg.clf_penalty,
                            backend=cfg.backend, infeasible_policy=cfg.infeasible_policy)
        self._tick_rows = TickRows(cfg.footstep, cfg.contact,
                                   self.clf if cfg.use_clf else None, cfg.robust)
        self._H = 2.0 * np.eye(robot.NU)
        self._f = np.zeros(robot.NU)
        self._phase_rows = tuple(robot.phase_row(leg) for leg in Leg)
        lim = cfg.u_max if cfg.torque else np.inf
        self._u_min = np.full(robot.NU, -lim)
        self._u_max = np.full(robot.NU, lim)

    @property
    def u_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The QP's torque bounds (u_min, u_max), (4,) each, N m (infinite without torque)."""
        return self._u_min, self._u_max

    def query(self, q: np.ndarray, qd: np.ndarray, stance: Leg):
        """The nominal model at a state: stance dynamics and (certified) payload response."""
        if self.certified:
            return self.model.stance_and_payload(q, qd, stance)
        return self.model.stance_dynamics(q, qd, stance), None

    def control(
        self, q: np.ndarray, qd: np.ndarray, stance: Leg, window: StoneWindow | None = None
    ) -> HZDOutput:
        """Torques for the state (q, qd) with the given stance leg.

        Args:
            q: qpos, (7,) (the root x is irrelevant).
            qd: qvel, (7,).
            stance: the stance leg.
            window: the target stone's landing window now (needed with ``footstep``).
        """
        return self.control_from(*self.query(q, qd, stance), q, qd, window)

    def tick_data(self, sd: StanceDynamics, response: PayloadResponse | None, q: np.ndarray,
                  qd: np.ndarray, window: StoneWindow | None, phase: float) -> TickData:
        """The QP data of a tick (rows, IO linearization, factors) from a model query.

        Args:
            sd: nominal stance dynamics at (q, qd).
            response: the payload response at (q, qd) (certified bounds), else None.
            q: qpos, (7,).
            qd: qvel, (7,).
            window: the target stone's landing window now (needed with ``footstep``).
            phase: the gait phase s at q.
        """
        return assemble_tick(self.constraints, self.qp, self.gait, sd, q, qd, phase,
                             window if self.config.footstep else None, self._tick_rows,
                             response)

    def control_from(self, sd: StanceDynamics, response: PayloadResponse | None,
                     q: np.ndarray, qd: np.ndarray,
                     window: StoneWindow | None = None) -> HZDOutput:
        """:meth:`control` from the model query of :meth:`query` (shared with a filter).

        The arguments are :meth:`tick_data`'s; the phase is computed from ``q``.
        """
        phase = self.gait.phase(float(self._phase_rows[sd.stance] @ q))
        tick = self.tick_data(sd, response, q, qd, window, phase)
        res = self.qp.solve(self._H, self._f, tick.u_star, tick.U, self._u_min, self._u_max,
                            tick.rows, tick.clf_row, tick.factors)
        fallback = not res.ok
        u = np.clip(tick.u_star, self._u_min, self._u_max) if fallback else res.u
        return HZDOutput(u=u, qp=res, y=tick.y, y_dot=tick.y_dot, V=tick.V, s=phase,
                         fallback=fallback, barriers=tick.barriers, tick=tick)
