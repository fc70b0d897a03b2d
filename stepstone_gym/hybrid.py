"""The paper's rigid hybrid model of RABBIT as a simulator (paper eq. 1).

* Stance phase: the stance-constrained dynamics of :class:`RabbitModel` (the "true"
  robot, any payload), integrated with classical RK4 over each control tick with a
  zero-order-hold torque (default 1 kHz, ``substeps`` RK4 steps per tick). After each
  tick the state is projected back onto the pinned-foot manifold (the angles are
  integrated; the root follows from the pinned foot), so constraint drift cannot
  accumulate.
* Touchdown: the swing foot height ``h_f`` crossing zero downward ahead of the stance
  foot, located inside the tick by a secant/bisection search on the RK4 flow
  (to 1e-9 s), then the rigid plastic impact map and the stance flag flips; the rest of
  the tick runs on the new stance with the same (per-joint) torques.
* Failures are detected and named (:class:`Failure`): stance-foot lift-off (N < 0),
  slip (|F/N| above the friction coefficient), fall (hip too low or torso pitched too
  far), scuffing (swing foot below the ground mid-step or behind the stance foot), and
  an impact that does not release the old stance foot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from stepstone_gym import robot
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg


class Failure(str, Enum):
    """Named ways a walk ends early."""

    LIFTOFF = "liftoff"
    SLIP = "slip"
    FALL = "fall"
    SCUFF = "scuff"
    INVALID_IMPACT = "invalid_impact"


@dataclass(frozen=True)
class HybridConfig:
    """Settings of the hybrid simulator.

    Attributes:
        dt: control period, s (zero-order hold).
        substeps: RK4 steps per control period.
        friction_coefficient: Coulomb coefficient for slip detection.
        min_hip_height: fall when the hip is lower, m.
        max_pitch: fall when |torso pitch| exceeds this, rad.
        min_touchdown_distance: a downward crossing of the ground closer than this
            ahead of the stance foot is a scuff, not a step, m.
        min_step_time: no touchdown is accepted earlier in a step, s (the swing foot
            starts on the ground).
        scuff_tolerance: swing-foot depth below the ground that counts as scuffing, m.
    """

    dt: float = 1e-3
    substeps: int = 1
    friction_coefficient: float = 0.8
    min_hip_height: float = 0.45
    max_pitch: float = 1.2
    min_touchdown_distance: float = 0.05
    min_step_time: float = 0.05
    scuff_tolerance: float = 2e-3

    def __post_init__(self) -> None:
        if not (0.0 < self.dt <= 0.01):
            raise ValueError(f"dt must be in (0, 0.01] s, got {self.dt}")
        if self.substeps < 1:
            raise ValueError("substeps must be >= 1")
        if self.friction_coefficient <= 0.0:
            raise ValueError("friction_coefficient must be > 0")


@dataclass(frozen=True)
class StepEvent:
    """One touchdown.

    Attributes:
        index: step number (0 = the first touchdown).
        t: time of impact, s.
        duration: time since the previous touchdown (or the start), s.
        step_length: swing-foot distance ahead of the stance foot at impact, m.
        q_minus, qd_minus, qd_plus: state around the impact, (7,) each.
        impulse: ground impulse on the new stance foot (tangential, normal), N s.
        new_stance: stance leg after the impact.
        foot_x: world x of the new stance foot, m.
    """

    index: int
    t: float
    duration: float
    step_length: float
    q_minus: np.ndarray
    qd_minus: np.ndarray
    qd_plus: np.ndarray
    impulse: np.ndarray
    new_stance: Leg
    foot_x: float


@dataclass(frozen=True)
class TickResult:
    """What happened during one control tick.

    Attributes:
        contact: stance contact force (F, N) at the start of the tick, N.
        touchdown: the step event if the swing foot landed during the tick.
        failure: the failure detected, if any (the simulation stops).
    """

    contact: np.ndarray
    touchdown: StepEvent | None
    failure: Failure | None


class HybridSimulator:
    """Rigid hybrid simulation of RABBIT under a per-tick torque.

    Args:
        model: the simulated ("true") robot.
        config: simulator settings.
    """

    def __init__(self, model: RabbitModel, config: HybridConfig | None = None) -> None:
        self.model = model
        self.config = config or HybridConfig()
        self.q = np.zeros(robot.NQ)
        self.qd = np.zeros(robot.NQ)
        self.stance = Leg.LEFT
        self.t = 0.0
        self.step_start = 0.0
        self.steps = 0
        self.foot_x = 0.0
        self.failure: Failure | None = None

    @property
    def tau(self) -> float:
        """Time since the current step started, s."""
        return self.t - self.step_start

    def reset(self, q: np.ndarray, qd: np.ndarray, stance: Leg, foot_x: float = 0.0) -> None:
        """Start from a state; it is projected onto the stance manifold.

        Args:
            q: qpos, (7,).
            qd: qvel, (7,).
            stance: the stance leg.
            foot_x: world x of the stance foot, m.
        """
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if q.shape != (robot.NQ,) or qd.shape != (robot.NQ,):
            raise ValueError(f"q and qd must have shape (7,), got {q.shape}, {qd.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError("q and qd must be finite")
        self.stance = Leg(stance)
        self.foot_x = float(foot_x)
        self.q, self.qd = self.model.pin(q, qd, self.stance, (self.foot_x, 0.0))
        self.t = 0.0
        self.step_start = 0.0
        self.steps = 0
        self.failure = None

    # --------------------------------------------------------------- flow
    def _flow(self, q, qd, u, duration, stance):
        """RK4 flow over ``duration`` (``config.substeps`` steps), pinned at the end."""
        return self.model.flow(q, qd, u, duration, self.config.substeps, stance,
                               (self.foot_x, 0.0))

    def _swing_height(self, q) -> tuple[float, float]:
        feet = self.model.foot_positions(q)
        rel = feet[self.stance.other] - feet[self.stance]
        return float(rel[1]), float(rel[0])

    # --------------------------------------------------------------- tick
    def step(self, u: np.ndarray) -> TickResult:
        """Advance one control period with the torque u held constant.

        Args:
            u: actuator torques in actuator order, (4,), N m (not clipped here: the
                caller owns the actuator limits).
        """
        if self.failure is not None:
            raise RuntimeError(f"the simulation has failed ({self.failure.value}); reset it")
        u = np.asarray(u, dtype=float)
        if u.shape != (robot.NU,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a finite array of shape (4,), got {u}")
        cfg = self.config
        # One compiled call: the tick's flow is wasted only on a failing tick.
        lam, q1, qd1, feet = self.model.tick(self.q, self.qd, u, cfg.dt, cfg.substeps,
                                             self.stance, (self.foot_x, 0.0))
        # The contact force at the tick's start decides lift-off and slip.
        F, N = lam
        if N < 0.0:
            return self._fail(Failure.LIFTOFF, lam)
        # A controller that holds |F/N| at the limit (to its QP's 1e-6 feasibility
        # tolerance) must not read as a slip.
        if abs(F) > cfg.friction_coefficient * N * (1.0 + 1e-6) + 1e-6:
            return self._fail(Failure.SLIP, lam)
        rel = feet[self.stance.other] - feet[self.stance]
        h1, l1 = float(rel[1]), float(rel[0])
        event = None
        if h1 < 0.0 and self.tau + cfg.dt > cfg.min_step_time:
            if l1 < cfg.min_touchdown_distance:
                return self._fail(Failure.SCUFF, lam)
            tc = self._locate_touchdown(u)
            qc, qdc = self._flow(self.q, self.qd, u, tc, self.stance)
            event = self._impact(qc, qdc, self.t + tc)
            if event is None:
                return self._fail(Failure.INVALID_IMPACT, lam)
            self.t = event.t
        elif h1 < -cfg.scuff_tolerance:
            return self._fail(Failure.SCUFF, lam)
        else:
            self.q, self.qd = q1, qd1
            self.t += cfg.dt
        if self.q[robot.ROOT_Z] < cfg.min_hip_height or abs(self.q[robot.PITCH]) > cfg.max_pitch:
            return self._fail(Failure.FALL, lam)
        return TickResult(contact=lam, touchdown=event, failure=None)

    def _locate_touchdown(self, u) -> float:
        """Time within the tick at which h_f crosses zero (bracketed secant)."""
        lo, hi = 0.0, self.config.dt
        f_lo = self._swing_height(self.q)[0]
        f_hi = self._swing_height(self._flow(self.q, self.qd, u, hi, self.stance)[0])[0]
        if f_lo <= 0.0:
            return 0.0
        for _ in range(60):
            mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
            f_mid = self._swing_height(self._flow(self.q, self.qd, u, mid, self.stance)[0])[0]
            if f_mid > 0.0:
                lo, f_lo = mid, f_mid
            else:
                hi, f_hi = mid, f_mid
            if hi - lo < 1e-9 or abs(f_mid) < 1e-12:
                break
        return hi

    def _impact(self, q, qd, t_impact) -> StepEvent | None:
        new = self.stance.other
        res = self.model.impact(q, qd, new)
        if res.impulse[1] <= 0.0 or res.lifting_velocity <= 0.0:
            return None
        feet = self.model.foot_positions(q)
        event = StepEvent(
            index=self.steps, t=t_impact, duration=t_impact - self.step_start,
            step_length=float(feet[new, 0] - feet[self.stance, 0]), q_minus=q.copy(),
            qd_minus=qd.copy(), qd_plus=res.qd_plus.copy(), impulse=res.impulse,
            new_stance=new, foot_x=float(feet[new, 0]),
        )
        self.stance = new
        self.foot_x = event.foot_x
        self.q, self.qd = self.model.pin(q, res.qd_plus, new, (self.foot_x, 0.0))
        self.step_start = t_impact
        self.steps += 1
        return event

    def _fail(self, failure: Failure, lam) -> TickResult:
        self.failure = failure
        return TickResult(contact=lam, touchdown=None, failure=failure)


@dataclass
class Trajectory:
    """Typed log of a hybrid walk, one row per control tick (state before the tick).

    Attributes:
        t: (n,) s. q, qd: (n, 7). u: (n, 4) N m. contact: (n, 2) (F, N) in N.
        stance: (n,) int (Leg). swing: (n, 2) swing foot (l_f, h_f), m. tau: (n,) s.
        steps: the touchdowns. failure: how it ended early, or None.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    contact: np.ndarray
    stance: np.ndarray
    swing: np.ndarray
    tau: np.ndarray
    steps: list[StepEvent] = field(default_factory=list)
    failure: Failure | None = None

    @property
    def step_index(self) -> np.ndarray:
        """Step number of each tick, (n,) int."""
        starts = np.array([e.t for e in self.steps])
        return np.searchsorted(starts, self.t, side="right")
