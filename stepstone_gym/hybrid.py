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

The tick itself is one compiled function, :func:`tick`: :class:`HybridSimulator`
calls it for one robot; the batched environment (:mod:`stepstone_gym.envs.vector`)
calls it from numba for each robot of a batch, each with its own packed model
(payload), in one call per step, and so do the compiled closed-loop rollouts of
:mod:`safety_filter.rabbit.fastpath`.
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


#: The failures by their codes in :func:`tick`: ``FAILURES[code]`` (code 0: none).
FAILURES: tuple[Failure | None, ...] = (None, *Failure)
#: :func:`tick`'s failure codes: NO_FAILURE, then those of :class:`Failure` in order.
NO_FAILURE, LIFTOFF, SLIP, FALL, SCUFF, INVALID_IMPACT = range(len(FAILURES))
# A controller that holds |F/N| at the limit (to its QP's 1e-6 feasibility tolerance)
# must not read as a slip.
_SLIP_RELATIVE_TOL = 1e-6
_SLIP_ABSOLUTE_TOL = 1e-6  # N
_SECANT_ITERATIONS = 60
_SECANT_TIME_TOL = 1e-9  # s
_SECANT_HEIGHT_TOL = 1e-12  # m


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
        (code, lam, q, qd, t, step_start, stance, foot_x, touched, q_minus, qd_minus, qd_plus,
         impulse, step_length) = tick(
            self.q, self.qd, u, int(self.stance), self.t, self.step_start, self.foot_x,
            self.config.packed, *self.model.packed)
        event = None
        if touched:
            # Also on a fall right after the impact: the state is the post-impact one.
            if code == NO_FAILURE:
                event = StepEvent(
                    index=self.steps, t=t, duration=t - self.step_start,
                    step_length=step_length, q_minus=q_minus, qd_minus=qd_minus,
                    qd_plus=qd_plus, impulse=impulse, new_stance=Leg(stance), foot_x=foot_x,
                )
            self.steps += 1
        self.q, self.qd, self.t, self.step_start = q, qd, t, step_start
        self.stance, self.foot_x = Leg(stance), foot_x
        if code != NO_FAILURE:
            return self._fail(FAILURES[code], lam)
        return TickResult(contact=lam, touchdown=event, failure=None)

    def _fail(self, failure: Failure, lam) -> TickResult:
        self.failure = failure
        return TickResult(contact=lam, touchdown=None, failure=failure)


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _swing_height(q, stance, ip, fp):
    """Swing foot height above the stance foot at q, m."""
    pos, _ = planar.sites(q, np.zeros_like(q), ip, fp)
    return pos[1 - stance, 1] - pos[stance, 1]


@njit(cache=True)
def _locate_touchdown(q, qd, u, f_hi, dt, substeps, stance, foot_x, ip, fp):
    """Time within the tick at which the swing height crosses zero (bracketed secant).

    ``f_hi`` is the height at the end of the tick (negative).
    """
    lo, hi = 0.0, dt
    f_lo = _swing_height(q, stance, ip, fp)
    if f_lo <= 0.0:
        return 0.0
    for _ in range(_SECANT_ITERATIONS):
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        if not lo < mid < hi:
            mid = 0.5 * (lo + hi)
        qm, _ = planar.flow(q, qd, u, mid, substeps, stance, foot_x, 0.0, ip, fp)
        f_mid = _swing_height(qm, stance, ip, fp)
        if f_mid > 0.0:
            lo, f_lo = mid, f_mid
        else:
            hi, f_hi = mid, f_mid
        if hi - lo < _SECANT_TIME_TOL or abs(f_mid) < _SECANT_HEIGHT_TOL:
            break
    return hi


# One compiled kernel: the tick's flow, impact and touchdown run in one compiled frame.
@njit(cache=True)
def tick(q, qd, u, stance, t, step_start, foot_x, config, ip, fp):
    """One tick of the hybrid model for one robot (the module docstring's rules).

    The one compiled tick: :meth:`HybridSimulator.step`, the batched environment
    (:mod:`stepstone_gym.envs.vector`) and the closed-loop rollouts of
    :mod:`safety_filter.rabbit.fastpath` all run it. The contact force at the tick's start
    decides lift-off and slip before the flow is integrated (a failing tick costs one
    acceleration, not the RK4 step; the flow starts from that same acceleration, so the
    bits do not depend on it).

    Args:
        q: qpos, (7,), on the stance manifold.
        qd: qvel, (7,).
        u: torques held over the tick, (4,), N m.
        stance: stance leg (0 left, 1 right: the Leg).
        t: simulated time, s.
        step_start: time the current step started, s.
        foot_x: world x of the stance foot, m.
        config: the settings, :attr:`HybridConfig.packed`, (8,).
        ip: the robot's packed integers (:attr:`~stepstone_gym.model.RabbitModel.packed`).
        fp: its packed floats (its payload included).

    Returns:
        code: failure code, NO_FAILURE (0) for none (:data:`FAILURES`).
        lam: contact force (F, N) at the tick's start, (2,), N.
        q, qd, t, step_start, stance, foot_x: the state after the tick; unchanged on
            a failure other than a fall (the tick is not taken); after a touchdown the
            post-impact state on the new stance, at the impact time.
        touched: the swing foot landed (also when the robot then counts as fallen).
        q_minus, qd_minus, qd_plus: state around the impact, (7,) each (q, qd and
            qd when not touched).
        impulse: ground impulse on the new stance foot (tangential, normal), (2,), N s.
        step_length: landing distance, new minus old stance foot x, m (NaN when not
            touched).
    """
    dt, substeps, friction = config[0], int(config[1]), config[2]
    min_hip_height, max_pitch, min_touchdown_distance = config[3], config[4], config[5]
    min_step_time, scuff_tolerance = config[6], config[7]
    swing = 1 - stance
    impulse = np.zeros(2)
    step_length = np.nan
    k1, lam = planar.acceleration(q, qd, u, stance, ip, fp)
    F, N = lam[0], lam[1]
    if N < 0.0:
        return (LIFTOFF, lam, q, qd, t, step_start, stance, foot_x, False, q, qd, qd,
                impulse, step_length)
    if abs(F) > friction * N * (1.0 + _SLIP_RELATIVE_TOL) + _SLIP_ABSOLUTE_TOL:
        return (SLIP, lam, q, qd, t, step_start, stance, foot_x, False, q, qd, qd, impulse,
                step_length)
    q1, qd1 = planar.rk4(q, qd, u, k1, dt, substeps, stance, foot_x, 0.0, ip, fp)
    feet, _ = planar.sites(q1, np.zeros_like(qd1), ip, fp)
    h1 = feet[swing, 1] - feet[stance, 1]
    l1 = feet[swing, 0] - feet[stance, 0]
    touched = False
    q_minus, qd_minus, qd_plus = q, qd, qd
    if h1 < 0.0 and (t - step_start) + dt > min_step_time:
        if l1 < min_touchdown_distance:
            return (SCUFF, lam, q, qd, t, step_start, stance, foot_x, False, q, qd, qd,
                    impulse, step_length)
        tc = _locate_touchdown(q, qd, u, h1, dt, substeps, stance, foot_x, ip, fp)
        q_minus, qd_minus = planar.flow(q, qd, u, tc, substeps, stance, foot_x, 0.0, ip, fp)
        qd_plus, impulse, lifting = planar.impact(q_minus, qd_minus, swing, stance, ip, fp)
        if impulse[1] <= 0.0 or lifting <= 0.0:
            return (INVALID_IMPACT, lam, q, qd, t, step_start, stance, foot_x, False, q, qd,
                    qd, impulse, step_length)
        at, _ = planar.sites(q_minus, np.zeros_like(qd_minus), ip, fp)
        step_length = at[swing, 0] - at[stance, 0]
        foot_x = at[swing, 0]
        q, qd = planar.pin(q_minus, qd_plus, swing, foot_x, 0.0, ip, fp)
        t = t + tc
        step_start = t
        stance = swing
        touched = True
    elif h1 < -scuff_tolerance:
        return (SCUFF, lam, q, qd, t, step_start, stance, foot_x, False, q, qd, qd, impulse,
                step_length)
    else:
        q, qd = q1, qd1
        t = t + dt
    code = NO_FAILURE
    if q[robot.ROOT_Z] < min_hip_height or abs(q[robot.PITCH]) > max_pitch:
        code = FALL
    return (code, lam, q, qd, t, step_start, stance, foot_x, touched, q_minus, qd_minus,
            qd_plus, impulse, step_length)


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
