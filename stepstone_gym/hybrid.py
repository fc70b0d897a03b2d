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
from functools import cached_property

import numpy as np
from numba import njit

from stepstone_gym import planar, robot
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

    @cached_property
    def packed(self) -> np.ndarray:
        """The settings as :func:`tick` reads them, (8,): the attributes in their order."""
        return np.array([self.dt, self.substeps, self.friction_coefficient,
                         self.min_hip_height, self.max_pitch, self.min_touchdown_distance,
                         self.min_step_time, self.scuff_tolerance])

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
        (code, landed, lam, q, qd, tc, step_length, foot_x, q_minus, qd_minus, qd_plus,
         impulse) = tick(self.q, self.qd, u, int(self.stance), self.foot_x, self.tau,
                         self.config.packed, *self.model.packed)
        if code not in (NO_FAILURE, FALL):  # the state stays at the tick's start
            return self._fail(FAILURES[code - 1], lam)
        event = None
        if landed:
            t_impact = self.t + tc
            new = self.stance.other
            event = StepEvent(
                index=self.steps, t=t_impact, duration=t_impact - self.step_start,
                step_length=step_length, q_minus=q_minus, qd_minus=qd_minus,
                qd_plus=qd_plus, impulse=impulse, new_stance=new, foot_x=foot_x,
            )
            self.stance = new
            self.foot_x = foot_x
            self.step_start = t_impact
            self.steps += 1
            self.t = t_impact
        else:
            self.t += self.config.dt
        self.q, self.qd = q, qd
        if code == FALL:
            return self._fail(Failure.FALL, lam)
        return TickResult(contact=lam, touchdown=event, failure=None)

    def _fail(self, failure: Failure, lam) -> TickResult:
        self.failure = failure
        return TickResult(contact=lam, touchdown=None, failure=failure)


#: The failures in the order of their codes in :func:`tick` (code k: ``FAILURES[k - 1]``).
FAILURES = tuple(Failure)
#: :func:`tick`'s failure codes: 0 for none, then those of :data:`FAILURES`.
NO_FAILURE, LIFTOFF, SLIP, FALL, SCUFF, INVALID_IMPACT = range(len(FAILURES) + 1)


@njit(cache=True)
def tick(q, qd, u, stance, foot_x, tau, config, ip, fp):
    """One tick of :meth:`HybridSimulator.step` (flow, touchdown, impact, failure checks).

    Compiled, so that closed-loop rollouts (:mod:`safety_filter.fastpath`) run the same
    code as the simulator.

    Args:
        q: qpos at the tick's start, (7,), on the stance manifold.
        qd: qvel, (7,).
        u: torques held over the tick, (4,), N m.
        stance: site number of the stance foot (the Leg).
        foot_x: world x of the stance foot, m.
        tau: time since the step started, s.
        config: the settings, :attr:`HybridConfig.packed`.
        ip: the simulated model's packed integers (:attr:`RabbitModel.packed`).
        fp: its floats.

    Returns:
        ``(code, landed, lam, q, qd, tc, step_length, foot_x, q_minus, qd_minus, qd_plus,
        impulse)``: the failure code (NO_FAILURE, else ``FAILURES[code - 1]``); whether
        the swing foot landed; the contact force (F, N) at the start (2,), N; the state
        after the tick (after the impact and on the new stance when landed; the tick's
        start after a failure other than a fall); the time of the impact in the tick,
        s; and, when landed, the step length (m), the new stance foot's x (m), the state
        around the impact (7,) each and the impulse (2,), N s.
    """
    dt, substeps, friction_coefficient = config[0], int(config[1]), config[2]
    min_hip_height, max_pitch, min_touchdown_distance = config[3], config[4], config[5]
    min_step_time, scuff_tolerance = config[6], config[7]
    other = 1 - stance
    lam, q1, qd1, feet = planar.tick(q, qd, u, dt, substeps, stance, foot_x, 0.0, ip, fp)
    none = np.zeros(0)
    # The contact force at the tick's start decides lift-off and slip.
    F, N = lam[0], lam[1]
    if N < 0.0:
        return LIFTOFF, False, lam, q, qd, dt, 0.0, foot_x, none, none, none, none
    # A controller that holds |F/N| at the limit (to its QP's 1e-6 feasibility
    # tolerance) must not read as a slip.
    if abs(F) > friction_coefficient * N * (1.0 + 1e-6) + 1e-6:
        return SLIP, False, lam, q, qd, dt, 0.0, foot_x, none, none, none, none
    h1 = feet[other, 1] - feet[stance, 1]
    l1 = feet[other, 0] - feet[stance, 0]
    if h1 < 0.0 and tau + dt > min_step_time:
        if l1 < min_touchdown_distance:
            return SCUFF, False, lam, q, qd, dt, 0.0, foot_x, none, none, none, none
        tc = _touchdown_time(q, qd, u, dt, substeps, stance, foot_x, ip, fp)
        qc, qdc = planar.flow(q, qd, u, tc, substeps, stance, foot_x, 0.0, ip, fp)
        qd_plus, impulse, lift = planar.impact(qc, qdc, other, stance, ip, fp)
        if impulse[1] <= 0.0 or lift <= 0.0:
            return INVALID_IMPACT, False, lam, q, qd, dt, 0.0, foot_x, none, none, none, none
        feet_c = planar.sites(qc, np.zeros_like(qc), ip, fp)[0]
        step_length = feet_c[other, 0] - feet_c[stance, 0]
        foot_x = feet_c[other, 0]
        q1, qd1 = planar.pin(qc, qd_plus, other, foot_x, 0.0, ip, fp)
        code = _fall(q1, min_hip_height, max_pitch)
        return code, True, lam, q1, qd1, tc, step_length, foot_x, qc, qdc, qd_plus, impulse
    if h1 < -scuff_tolerance:
        return SCUFF, False, lam, q, qd, dt, 0.0, foot_x, none, none, none, none
    code = _fall(q1, min_hip_height, max_pitch)
    return code, False, lam, q1, qd1, dt, 0.0, foot_x, none, none, none, none


@njit(cache=True)
def _fall(q, min_hip_height, max_pitch):
    """FALL when the hip is too low or the torso pitched too far, else NO_FAILURE."""
    if q[robot.ROOT_Z] < min_hip_height or abs(q[robot.PITCH]) > max_pitch:
        return FALL
    return NO_FAILURE


@njit(cache=True)
def _swing_height(q, stance, ip, fp):
    """Swing foot height above the stance foot at q, m."""
    feet = planar.sites(q, np.zeros_like(q), ip, fp)[0]
    return feet[1 - stance, 1] - feet[stance, 1]


@njit(cache=True)
def _touchdown_time(q, qd, u, dt, substeps, stance, foot_x, ip, fp):
    """Time within the tick at which h_f crosses zero (bracketed secant), s."""
    lo, hi = 0.0, dt
    f_lo = _swing_height(q, stance, ip, fp)
    f_hi = _swing_height(planar.flow(q, qd, u, hi, substeps, stance, foot_x, 0.0, ip, fp)[0],
                         stance, ip, fp)
    if f_lo <= 0.0:
        return 0.0
    for _ in range(60):
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        if not lo < mid < hi:
            mid = 0.5 * (lo + hi)
        f_mid = _swing_height(
            planar.flow(q, qd, u, mid, substeps, stance, foot_x, 0.0, ip, fp)[0], stance, ip, fp)
        if f_mid > 0.0:
            lo, f_lo = mid, f_mid
        else:
            hi, f_hi = mid, f_mid
        if hi - lo < 1e-9 or abs(f_mid) < 1e-12:
            break
    return hi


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
