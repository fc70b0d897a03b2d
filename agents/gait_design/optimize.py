"""Periodic HZD gait design for RABBIT (Westervelt, Grizzle, Koditschek, TAC 2003).

Route: optimize the Bezier coefficients on the hybrid zero dynamics.

* On the zero dynamics ``Z`` (outputs identically zero) the configuration is a
  function of the phase ``theta`` alone, ``q = Phi(theta)`` (see
  :meth:`stepstone_gym.gait.Gait.configuration`), and under the zeroing control
  ``u* = -(LgLf_y)^-1 Lf2_y`` the phase obeys ``theta_ddot = kappa1(theta) +
  kappa2(theta) theta_dot^2`` exactly. We evaluate ``kappa1, kappa2`` with the
  MuJoCo model layer at ``theta_dot = 0`` and ``1``. With ``zeta = theta_dot^2 / 2`` the
  zero dynamics is the *linear* ODE ``dzeta/dtheta = kappa1 + 2 kappa2 zeta``,
  integrated here with RK4 on a uniform theta grid: ``zeta(theta) = P zeta_plus + Q``.
* Impact invariance holds by construction: ``alpha_0 = R alpha_M`` (legs swapped) and
  ``alpha_1`` follows from the post-impact velocity, so the impact maps ``Z`` into
  ``Z``; the impact scales ``theta_dot`` by ``delta`` (``zeta_plus = delta^2 zeta_minus``).
* The restricted Poincare map ``zeta_minus -> delta^2 P_end zeta_minus + Q_end`` has the
  fixed point ``zeta* = Q_end / (1 - delta^2 P_end)``, exponentially stable when
  ``0 < delta^2 P_end < 1``.
* Along the fixed-point orbit, torques, contact forces and the impact impulse are affine
  in ``zeta``, so every constraint of the issue is evaluated exactly on the grid.

Decision variables: ``theta_minus``, ``alpha_M``, ``alpha_(M-1)`` and the interior
coefficients ``alpha_2 .. alpha_(M-2)``. SLSQP with finite-difference gradients and a
memoized evaluation (one evaluation serves the objective and every constraint).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import minimize

from stepstone_gym import robot
from stepstone_gym.family import DESIGN_STANCE, SWAP, impact_invariant_gait
from stepstone_gym.gait import Gait
from stepstone_gym.model import GRAVITY, RabbitModel

STANCE = DESIGN_STANCE


@dataclass(frozen=True)
class GaitSpec:
    """Requirements and settings of the gait optimization (units: m, s, N m, rad).

    The defaults carry margins under the paper's limits (N >= 0.1 m g, |F/N| <= 0.8,
    |u| <= 150 N m) so that the robust controller has room to act.
    """

    degree: int = 5
    grid: int = 24  # RK4 intervals over a step
    step_length: tuple[float, float] = (0.41, 0.45)
    speed: tuple[float, float] = (0.90, 0.98)
    max_torque: float = 95.0
    min_N_over_mg: float = 0.25
    max_F_over_N: float = 0.55
    clearance: float = 0.04  # swing-foot height at mid-step, shaped as clearance*sin(pi s)
    min_knee: float = 0.05  # no knee hyperextension
    min_theta_dot: float = 0.3
    max_poincare: float = 0.85
    min_lift_velocity: float = 0.05  # old stance foot, per unit theta_dot_minus
    max_iter: int = 200
    initial_step_length: float = 0.40  # of the hand-built initial guess
    restarts: int = 3  # SLSQP restarts after a stalled line search

    def __post_init__(self) -> None:
        if self.degree < 4:
            raise ValueError("degree must be >= 4")
        if self.grid < 4:
            raise ValueError("grid must be >= 4")
        if self.restarts < 0:
            raise ValueError("restarts must be >= 0")
        for lo, hi in (self.step_length, self.speed):
            if not 0.0 < lo < hi:
                raise ValueError("ranges must satisfy 0 < low < high")


@dataclass
class OrbitEvaluation:
    """The hybrid zero dynamics orbit of one gait candidate."""

    gait: Gait
    theta: np.ndarray  # (n,) rad
    s: np.ndarray
    zeta: np.ndarray  # (n,) theta_dot^2 / 2 on the fixed-point orbit
    u: np.ndarray  # (n, 4) N m
    N: np.ndarray
    F: np.ndarray
    h_f: np.ndarray
    l_f: np.ndarray
    knees: np.ndarray  # (n, 2)
    poincare: float
    step_length: float
    step_duration: float
    impulse: np.ndarray  # (2,) per unit theta_dot_minus
    lift_velocity: float
    swing_vz_minus: float
    effort: float  # integral of |u|^2 dt per meter

    @property
    def speed(self) -> float:
        """Average walking speed, m/s."""
        return self.step_length / self.step_duration


def _zeta_flow(theta: np.ndarray, k1: np.ndarray, k2: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """The zero dynamics' flow over the grid ``theta``, affine in its start.

    ``dzeta/dtheta = k1 + 2 k2 zeta`` (zeta = theta_dot^2 / 2) integrated by RK4 over
    steps of 2 grid points, the midpoints (odd j) by a half step from j: zeta at grid
    point j is ``P[j] zeta(theta[0]) + Q[j]``.

    Returns:
        ``P`` and ``Q``, (n,) each.
    """
    n = len(theta)
    P = np.ones(n)
    Q = np.zeros(n)
    hstep = theta[2] - theta[0]

    def rhs(j: int, p: float, qq: float) -> tuple[float, float]:
        return 2 * k2[j] * p, k1[j] + 2 * k2[j] * qq

    for j in range(0, n - 2, 2):
        p, qq = P[j], Q[j]
        a1 = rhs(j, p, qq)
        a2 = rhs(j + 1, p + hstep / 2 * a1[0], qq + hstep / 2 * a1[1])
        a3 = rhs(j + 1, p + hstep / 2 * a2[0], qq + hstep / 2 * a2[1])
        a4 = rhs(j + 2, p + hstep * a3[0], qq + hstep * a3[1])
        P[j + 2] = p + hstep / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
        Q[j + 2] = qq + hstep / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
        # Midpoint by a half RK4 step from j (for constraint checks only).
        b1 = a1
        hh = hstep / 2
        b2 = rhs(j, p + hh / 2 * b1[0], qq + hh / 2 * b1[1])
        b3 = rhs(j, p + hh / 2 * b2[0], qq + hh / 2 * b2[1])
        b4 = rhs(j + 1, p + hh * b3[0], qq + hh * b3[1])
        P[j + 1] = p + hh / 6 * (b1[0] + 2 * b2[0] + 2 * b3[0] + b4[0])
        Q[j + 1] = qq + hh / 6 * (b1[1] + 2 * b2[1] + 2 * b3[1] + b4[1])
    return P, Q


def evaluate_orbit(gait: Gait, model: RabbitModel, grid: int) -> OrbitEvaluation:
    """Integrate the zero dynamics over a step and evaluate the fixed-point orbit."""
    n = 2 * grid + 1
    theta = np.linspace(gait.theta_plus, gait.theta_minus, n)
    c = robot.phase_row(STANCE)
    kappa = np.zeros((n, 2))
    u0 = np.zeros((n, robot.NU))
    u1 = np.zeros((n, robot.NU))
    lam0 = np.zeros((n, 2))
    lam1 = np.zeros((n, 2))
    h_f = np.zeros(n)
    l_f = np.zeros(n)
    knees = np.zeros((n, 2))
    for j, th in enumerate(theta):
        q = gait.configuration(th, STANCE)
        qd = gait.velocity(th, 1.0, STANCE)
        q, qd = model.pin(q, qd, STANCE, (0.0, 0.0))
        for k, scale in enumerate((0.0, 1.0)):
            sd = model.stance_dynamics(q, qd * scale, STANCE)
            _, _, Lf2, LgLf = gait.io_linearization(sd, q, qd * scale)
            u = -np.linalg.solve(LgLf, Lf2)
            kappa[j, k] = c @ (sd.a + sd.b @ u)
            lam = sd.c + sd.d @ u
            if k == 0:
                u0[j], lam0[j] = u, lam
                l_f[j], h_f[j] = sd.p_sw
            else:
                u1[j], lam1[j] = u - u0[j], lam - lam0[j]
        knees[j] = q[robot.KNEE_QPOS[STANCE]], q[robot.KNEE_QPOS[STANCE.other]]
    k1, k2 = kappa[:, 0], kappa[:, 1] - kappa[:, 0]

    P, Q = _zeta_flow(theta, k1, k2)

    q_minus = gait.configuration(gait.theta_minus, STANCE)
    qd_minus = gait.velocity(gait.theta_minus, 1.0, STANCE)
    q_minus, qd_minus = model.pin(q_minus, qd_minus, STANCE, (0.0, 0.0))
    imp = model.impact(q_minus, qd_minus, STANCE.other)
    delta = float(robot.phase_row(STANCE.other) @ imp.qd_plus)
    poincare = delta**2 * P[-1]
    denom = 1.0 - poincare
    zeta_minus = Q[-1] / denom if abs(denom) > 1e-9 else -1.0
    zeta = P * delta**2 * zeta_minus + Q
    theta_dot = np.sqrt(np.maximum(zeta, 1e-9) * 2)
    u = u0 + u1 * (2 * zeta)[:, None]
    lam = lam0 + lam1 * (2 * zeta)[:, None]
    dth = theta[1] - theta[0]
    simpson = np.ones(n)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    simpson *= dth / 3
    T = float(simpson @ (1.0 / theta_dot))
    effort_total = float(simpson @ (np.sum(u**2, axis=1) / theta_dot))
    _, v_sw = model.swing_foot(q_minus, qd_minus, STANCE)
    L = float(l_f[-1])
    return OrbitEvaluation(
        gait=gait, theta=theta, s=(theta - theta[0]) / (theta[-1] - theta[0]), zeta=zeta,
        u=u, N=lam[:, 1], F=lam[:, 0], h_f=h_f, l_f=l_f, knees=knees, poincare=poincare,
        step_length=L, step_duration=T, impulse=imp.impulse,
        lift_velocity=imp.lifting_velocity, swing_vz_minus=float(v_sw[1]),
        effort=effort_total / max(L, 1e-3),
    )


def constraint_vector(ev: OrbitEvaluation, spec: GaitSpec, mg: float) -> np.ndarray:
    """All inequality constraints as g >= 0 (dimensionless or scaled to O(1))."""
    interior = slice(1, -1)
    g = [
        np.array([(ev.step_length - spec.step_length[0]) * 10,
                  (spec.step_length[1] - ev.step_length) * 10]),
        np.array([spec.max_poincare - ev.poincare, ev.poincare - 0.0]),
        (ev.zeta - 0.5 * spec.min_theta_dot**2) * 10,
        np.array([ev.speed - spec.speed[0], spec.speed[1] - ev.speed]) * 5,
        (spec.max_torque - np.abs(ev.u).ravel()) / spec.max_torque,
        ev.N / mg - spec.min_N_over_mg,
        (spec.max_F_over_N * ev.N - np.abs(ev.F)) / mg,
        (ev.h_f[interior] - spec.clearance * np.sin(np.pi * ev.s[interior])) * 20,
        (ev.knees.ravel() - spec.min_knee) * 5,
        np.array([ev.impulse[1], spec.max_F_over_N * ev.impulse[1] - abs(ev.impulse[0])]),
        np.array([ev.lift_velocity - spec.min_lift_velocity, -ev.swing_vz_minus - 0.05]),
    ]
    return np.concatenate(g)


def initial_guess(degree: int, step_length: float = 0.40) -> np.ndarray:
    """A hand-built symmetric walking posture (0.3 rad knees, 0.05 rad lean)."""
    M = degree
    knee, pitch, L = 0.3, 0.05, step_length
    leg = 2 * robot.FEMUR_LENGTH * np.cos(knee / 2)
    th = float(np.arcsin(L / 2 / leg))
    end = np.array([th - pitch - knee / 2, -th - pitch - knee / 2, knee, knee])
    start = end[SWAP]
    s = np.arange(M + 1) / M
    alpha = start[:, None] + (end - start)[:, None] * s[None, :]
    alpha[3] += 0.6 * np.sin(np.pi * s)  # swing knee flexes for clearance
    x = [th, *alpha[:, M], *alpha[:, M - 1], *alpha[:, 2 : M - 1].ravel(order="F")]
    return np.array(x)


class _Memo:
    """One orbit evaluation per decision vector, shared by objective and constraints."""

    def __init__(self, spec: GaitSpec, model: RabbitModel) -> None:
        self.spec, self.model = spec, model
        self.mg = model.mass * GRAVITY
        self._key: bytes | None = None
        self._val: tuple[float, np.ndarray, np.ndarray] | None = None
        self.best: tuple[float, np.ndarray] | None = None  # best feasible point seen

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key != self._key:
            try:
                gait = impact_invariant_gait(x, self.spec.degree, self.model)
                ev = evaluate_orbit(gait, self.model, self.spec.grid)
            except (ValueError, np.linalg.LinAlgError):
                # A trial point without a gait (phase not monotone, singular outputs):
                # report every constraint violated so that the line search backs off.
                if self._val is None:
                    raise
                self._val = (self._val[0] + 1.0, np.full_like(self._val[1], -1.0),
                             np.ones_like(self._val[2]))
            else:
                q_minus = gait.configuration(gait.theta_minus, STANCE)
                p_sw = self.model.foot_positions(q_minus)
                h_minus = p_sw[STANCE.other, 1] - p_sw[STANCE, 1]
                self._val = (ev.effort / 1e3, constraint_vector(ev, self.spec, self.mg),
                             np.array([h_minus * 10]))
                if _feasible(self._val) and (self.best is None or self._val[0] < self.best[0]):
                    self.best = (self._val[0], x.copy())
            self._key = key
        return self._val


def _feasible(val: tuple[float, np.ndarray, np.ndarray]) -> bool:
    """Whether a memo value meets every design constraint (to 1e-6)."""
    return bool(np.all(val[1] >= -1e-6) and np.all(np.abs(val[2]) < 1e-6))


def optimize_gait(
    spec: GaitSpec | None = None, x0: np.ndarray | None = None, verbose: bool = False
) -> tuple[Gait, OrbitEvaluation, bool]:
    """Optimize a periodic HZD gait.

    Returns:
        The gait, its orbit evaluation and whether every constraint is met.
    """
    spec = spec or GaitSpec()
    model = RabbitModel()
    memo = _Memo(spec, model)
    x0 = (initial_guess(spec.degree, spec.initial_step_length) if x0 is None
          else np.asarray(x0, dtype=float))
    # The objective is scaled to 1 at the hand-built start point, whichever point starts:
    # its effort can be 1e4 times an optimum's, so scaled to 1 there the objective no
    # longer swamps the constraints in SLSQP's first line searches; scaled to 1 at an
    # optimum instead (a continuation start), its gradient makes the first quasi-Newton
    # step (identity Hessian) leave the region where the orbit exists.
    scale = memo(initial_guess(spec.degree, spec.initial_step_length))[0]
    start, iterations = x0, 0
    for _ in range(spec.restarts + 1):
        res = minimize(
            lambda x: memo(x)[0] / scale, start, method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda x: memo(x)[1]},
                         {"type": "eq", "fun": lambda x: memo(x)[2]}],
            options={"maxiter": spec.max_iter, "ftol": 1e-9, "disp": verbose},
        )
        iterations += int(res.nit)
        # SLSQP's finite-difference line search can stall on round-off (exit mode 8,
        # "positive directional derivative"); restart it, with a fresh quasi-Newton
        # matrix, from the best feasible point seen so far.
        if res.success or res.status != 8:
            break
        nxt = res.x if memo.best is None else memo.best[1]
        if np.array_equal(nxt, start):
            break
        start = nxt
    x = res.x
    if not _feasible(memo(x)) and memo.best is not None:
        x = memo.best[1]  # SLSQP ended infeasible: keep the best feasible iterate
    gait = impact_invariant_gait(x, spec.degree, model)
    ev = evaluate_orbit(gait, model, spec.grid)
    ok = _feasible(memo(x))
    info = {
        "design": asdict(spec),
        "optimizer": {"success": bool(res.success), "message": str(res.message),
                      "iterations": iterations},
        "decision_vector": [float(v) for v in x],
        "zeta_minus": float(ev.zeta[-1]),
    }
    gait = Gait(alpha=gait.alpha, theta_plus=gait.theta_plus, theta_minus=gait.theta_minus,
                info=info)
    return gait, ev, ok
