"""Closed-loop verification of a gait on the rigid hybrid model itself.

Experiments run through the environment (:mod:`agents.experiments.runner`). The
verification needs exact state restarts on the impact surface, so this module drives a
:class:`~stepstone_gym.hybrid.HybridSimulator` directly: :func:`start_state` puts the
robot on the gait's post-impact fixed point, :func:`walk` runs an
:class:`~agents.hzd.HZDController` and logs a :class:`~stepstone_gym.hybrid.Trajectory`,
:func:`step_summaries` reduces it per step,
:func:`poincare_map` and :func:`verify_gait` serve ``stepstone gait verify``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from agents.hzd import HZDController
from stepstone_gym import robot
from stepstone_gym.gait import Gait
from stepstone_gym.hybrid import HybridSimulator, Trajectory
from stepstone_gym.model import GRAVITY, RabbitModel
from stepstone_gym.robot import Leg


def start_state(gait: Gait, model: RabbitModel) -> tuple[np.ndarray, np.ndarray, Leg, float]:
    """Post-impact state of the gait's periodic orbit.

    Returns:
        q (7,), qd (7,), the stance leg (right) and the stance foot x (m); the
        previous stance (left) foot is at x = 0.
    """
    zeta_minus = float(gait.info["zeta_minus"])
    q = gait.configuration(gait.theta_minus, Leg.LEFT)
    qd = gait.velocity(gait.theta_minus, np.sqrt(2.0 * zeta_minus), Leg.LEFT)
    q, qd = model.pin(q, qd, Leg.LEFT, (0.0, 0.0))
    imp = model.impact(q, qd, Leg.RIGHT)
    foot_x = float(model.foot_positions(q)[Leg.RIGHT, 0])
    return q, imp.qd_plus, Leg.RIGHT, foot_x


@dataclass(frozen=True)
class StepSummary:
    """Per-step figures of a walk (SI units)."""

    index: int
    step_length_m: float
    duration_s: float
    peak_torque_Nm: float
    min_N_over_mg: float
    max_F_over_N: float


@dataclass
class WalkResult:
    """A logged walk and whether the controller fell back (QP failed) per tick."""

    trajectory: Trajectory
    qp_failed: np.ndarray  # (n,) bool: fallback torque applied
    mass: float  # of the simulated robot, kg


def walk(
    controller: HZDController,
    sim: HybridSimulator,
    steps: int,
    progress: bool = False,
    max_time: float | None = None,
) -> WalkResult:
    """Walk ``steps`` steps (or until a failure) from the simulator's current state.

    Args:
        controller: the controller (its nominal model, gait, QP), without footstep
            constraints (there are no stones here).
        sim: the simulated robot, already reset.
        steps: number of touchdowns to walk.
        progress: show a progress bar.
        max_time: stop after this much simulated time, s (default 3 s per step).
    """
    max_time = 3.0 * steps if max_time is None else max_time
    log: dict[str, list] = {k: [] for k in
                            ("t", "q", "qd", "u", "lam", "stance", "swing", "tau", "failed")}
    events = []
    bar = tqdm(total=steps, desc="walking", unit="step", disable=not progress)
    while sim.steps < steps and sim.t < max_time:
        out = controller.control(sim.q, sim.qd, sim.stance)
        p_sw, _ = sim.model.swing_foot(sim.q, sim.qd, sim.stance)
        log["t"].append(sim.t)
        log["q"].append(sim.q)
        log["qd"].append(sim.qd)
        log["stance"].append(int(sim.stance))
        log["tau"].append(sim.tau)
        log["swing"].append(p_sw)
        res = sim.step(out.u)
        log["u"].append(out.u)
        log["lam"].append(res.contact)
        log["failed"].append(out.fallback)
        if res.touchdown is not None:
            events.append(res.touchdown)
            bar.update(1)
        if res.failure is not None:
            break
    bar.close()
    traj = Trajectory(
        t=np.array(log["t"]), q=np.array(log["q"]), qd=np.array(log["qd"]),
        u=np.array(log["u"]), contact=np.array(log["lam"]), stance=np.array(log["stance"]),
        swing=np.array(log["swing"]), tau=np.array(log["tau"]), steps=events,
        failure=sim.failure,
    )
    return WalkResult(trajectory=traj, qp_failed=np.array(log["failed"]), mass=sim.model.mass)


def step_summaries(result: WalkResult) -> list[StepSummary]:
    """Per-step figures of the completed steps of a walk."""
    traj = result.trajectory
    mg = result.mass * GRAVITY
    idx = traj.step_index
    out = []
    for k, ev in enumerate(traj.steps):
        sel = idx == k
        N, F = traj.contact[sel, 1], traj.contact[sel, 0]
        out.append(StepSummary(
            index=k, step_length_m=ev.step_length, duration_s=ev.duration,
            peak_torque_Nm=float(np.abs(traj.u[sel]).max()),
            min_N_over_mg=float(N.min() / mg), max_F_over_N=float(np.max(np.abs(F / N))),
        ))
    return out


def post_impact_coordinates(q: np.ndarray, qd: np.ndarray, stance: Leg) -> np.ndarray:
    """Stance-relative (Westervelt) post-impact state, (10,): q_W then its rate."""
    return np.concatenate([robot.to_westervelt(q, stance), robot.to_westervelt(qd, stance)])


def poincare_map(
    controller: HZDController, sim_model: RabbitModel, x: np.ndarray
) -> np.ndarray:
    """One step of the closed-loop restricted Poincare map on post-impact states.

    Args:
        controller: the closed-loop controller.
        sim_model: the simulated robot.
        x: post-impact state in Westervelt coordinates (10,), new stance = right leg.

    Returns:
        The next post-impact state (10,) (legs relabeled), or NaN on failure.
    """
    stance = Leg.RIGHT
    q = robot.from_westervelt(x[:5], stance)
    qd = robot.from_westervelt(x[5:], stance)
    sim = HybridSimulator(sim_model)
    sim.reset(q, qd, stance)
    result = walk(controller, sim, 1, max_time=2.0)
    if not result.trajectory.steps:
        return np.full(10, np.nan)
    return post_impact_coordinates(sim.q, sim.qd, sim.stance)


def verify_gait(
    gait: Gait, controller: HZDController | None = None, warmup_steps: int = 30,
    fd_step: float = 1e-6,
) -> dict:
    """Verify a gait in the closed-loop hybrid simulation (nominal model, no payload).

    1. Walk ``warmup_steps`` from the HZD fixed point: the post-impact state converges to
       the closed-loop fixed point x* (1 kHz ZOH control differs slightly from the ideal
       zero dynamics). Plain iteration keeps every iterate on the impact surface.
       ``fixed_point_residual`` = ||P(x*) - x*||; ``hzd_fixed_point_residual`` is the
       same for the designed HZD fixed point.
    2. Jacobian of P at x* by central differences in the 10 Westervelt coordinates;
       its eigenvalue magnitudes (one is ~0: the impact surface is 9-dimensional).
    3. Figures of the step from x*: step length, speed, duration, peak |u|,
       min N/(m g), max |F/N|, min swing-foot height over the mid-swing phase
       s in [0.25, 0.75].

    Returns:
        A JSON-ready dictionary with the keys of the issue and the eigenvalues.
    """
    controller = controller or HZDController(gait=gait)
    model = RabbitModel()
    q, qd, stance, foot_x = start_state(gait, model)
    x_hzd = post_impact_coordinates(q, qd, stance)
    hzd_residual = float(np.linalg.norm(poincare_map(controller, model, x_hzd) - x_hzd))
    x = x_hzd
    for _ in range(warmup_steps):
        x = poincare_map(controller, model, x)
        if not np.all(np.isfinite(x)):
            raise RuntimeError("the gait fails in closed loop before converging")
    residual = float(np.linalg.norm(poincare_map(controller, model, x) - x))
    J = _jacobian(controller, model, x, fd_step)
    eig = np.sort(np.abs(np.linalg.eigvals(J)))[::-1]

    sim = HybridSimulator(model)
    sim.reset(robot.from_westervelt(x[:5], Leg.RIGHT), robot.from_westervelt(x[5:], Leg.RIGHT),
              Leg.RIGHT)
    result = walk(controller, sim, 1, max_time=2.0)
    summary = step_summaries(result)[0]
    traj = result.trajectory
    theta = np.einsum("ij,j->i", traj.q, robot.phase_row(Leg.RIGHT))
    s = gait.phase(theta)
    mid = (s >= 0.25) & (s <= 0.75)
    return {
        "fixed_point_residual": residual,
        "hzd_fixed_point_residual": hzd_residual,
        "poincare_eig_max": float(eig[0]),
        "poincare_eigenvalue_magnitudes": [float(v) for v in eig],
        "step_length_m": summary.step_length_m,
        "speed_mps": summary.step_length_m / summary.duration_s,
        "step_duration_s": summary.duration_s,
        "peak_torque_Nm": summary.peak_torque_Nm,
        "min_N_over_mg": summary.min_N_over_mg,
        "max_F_over_N": summary.max_F_over_N,
        "min_swing_clearance_m": float(traj.swing[mid, 1].min()),
        "fixed_point": [float(v) for v in x],
    }


def _jacobian(controller: HZDController, model: RabbitModel, x: np.ndarray, h: float):
    """Central-difference Jacobian of the Poincare map at x, (10, 10)."""
    J = np.zeros((10, 10))
    for i in range(10):
        e = np.zeros(10)
        e[i] = h
        J[:, i] = (poincare_map(controller, model, x + e)
                   - poincare_map(controller, model, x - e)) / (2 * h)
    return J
