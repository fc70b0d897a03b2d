"""Falsification campaign of the robust rows' bounds (``stepstone check-bounds``).

The certified bounds of :mod:`safety_filter.rabbit.rows` claim that every robust row is a
lower bound of the true row, for every payload of the declared set, at every state.
This module tries to break the claim. Each sample draws a state, a payload and a
virtual input ``mu``, builds the rows exactly as the controller and the filter do
(:func:`~safety_filter.rabbit.rows.assemble_tick`, the QP core's worst-case kernels), and
compares each row's bound with the row's true value at ``u = u* + U mu``.

The truth (:class:`MujocoTruth`, :func:`true_rows`) is computed from MuJoCo's own
dynamics, not from the code it checks. A separate ``mujoco.MjModel`` of the MJCF carries
the payload mass in its ``body_mass`` (``mj_setConst`` after each change); at each state
``mj_forward`` gives the mass matrix (``mj_fullM``), the unconstrained generalized force
``qfrc_smooth`` (MuJoCo's actuator model applied to u, minus ``qfrc_bias``) and the feet
sites' Jacobians and their time derivatives (``mj_jacSite``, ``mj_jacDot``). The pinned
stance foot is solved as its own KKT system::

    [[M, -J'], [J, 0]] [qdd; lam] = [qfrc_smooth; -Jdot qd]

(``numpy.linalg.solve``) for the true accelerations and the true contact force
``lam = (F, N)``. Each row's true value follows from its definition: the contact rows
from lam (``N - delta_N``, ``k_f N -/+ F``); the footstep ECBFs from the two circles'
distances and their first two time derivatives along the swing foot's true motion
(``J_sw qdd + Jdot_sw qd`` relative to the stance foot); the CLF row from ``V`` and
``V_dot = 2 eta' P_eps eta_dot`` with the true output accelerations
``y_ddot = H qdd - h_d'' theta_dot^2 - h_d' theta_ddot``. None of it goes through
:class:`~stepstone_gym.model.RabbitModel`, :mod:`stepstone_gym.planar`, the payload
response, the controller's row coefficients or its ``Lf``/``Lg`` terms, so an error in
any of those (a wrong mass, a wrong Jacobian, a wrong chain rule) shows as exceedances.
What the truth still shares with the controller: the MJCF itself, the gait's curves
(:meth:`~stepstone_gym.gait.Gait.desired`: data), the coordinate bookkeeping of
:mod:`stepstone_gym.robot` and the rows' *definitions* (barriers, poles, ``delta_N``,
``k_f``, the CLF's ``P_eps`` and decay rate).

States come from four sources, in equal shares:

* ``gait``: a tube around the orbits of the shipped gaits (the calibration's tube);
* ``far``: far from any gait (angles within +/-0.6 rad of a gait configuration, rates
  within +/-4 rad/s), both stance legs;
* ``random``: visited by uniformly random torques in the environment (hybrid physics);
* ``bang_bang``: visited by a bang-bang adversary (each joint +/-1, switching at random
  every 20-100 ms).

Payloads: the two ends of the declared range in a third of the samples each, uniform
inside it otherwise. ``mu`` is zero in a tenth of the samples and normal with a
standard deviation of 200 rad/s^2 otherwise (the controllers' ``|mu|`` reach ~100).

A row's exceedance is ``(bound - true) / max(1, |true|)``: positive means the bound
failed. The report counts exceedances above ``tolerance`` (relative round-off).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any, NamedTuple

import mujoco
import numpy as np

from safety_filter.core import kernels
from safety_filter.core.clf import RESCLF
from safety_filter.rabbit.controller import HZDConfig, HZDController
from safety_filter.rabbit.library import shipped_library
from safety_filter.rabbit.rows import ConstraintSettings, TickRows, assemble_tick
from stepstone_gym import robot
from stepstone_gym.gait import Gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow
from stepstone_gym.validation import check_int, check_payload_range

SOURCES = ("gait", "far", "random", "bang_bang")
ROWS = ("footstep_upper", "footstep_lower", "normal_force", "friction_forward",
        "friction_backward", "clf")
MU_SCALE = 200.0  # rad/s^2, standard deviation of the sampled virtual inputs
DEFAULT_TOLERANCE = 1e-9
_XZ = [0, 2]  # the sagittal rows of MuJoCo's 3-D point Jacobians


class PinnedMotion(NamedTuple):
    """The true motion at one state and torque, stance foot pinned.

    Attributes:
        qdd: generalized accelerations, (7,), m/s^2 and rad/s^2.
        lam: the ground's force on the stance foot (F, N), (2,), N.
        p_sw: swing foot position relative to the stance foot (l_f, h_f), (2,), m.
        v_sw: its velocity, (2,), m/s.
        a_sw: its acceleration, (2,), m/s^2.
    """

    qdd: np.ndarray
    lam: np.ndarray
    p_sw: np.ndarray
    v_sw: np.ndarray
    a_sw: np.ndarray


class MujocoTruth:
    """The true robot: MuJoCo's dynamics of the MJCF with a point payload, foot pinned.

    A model of its own (never shared with a :class:`~stepstone_gym.model.RabbitModel`),
    with contacts and constraints off (the pinned foot is solved here, exactly) and
    control clamping off (the sampled torques exceed the actuators' range).

    Args:
        xml_path: MJCF file, default the packaged ``rabbit.xml``.
    """

    def __init__(self, xml_path: str | None = None) -> None:
        self.model = m = mujoco.MjModel.from_xml_path(xml_path or robot.XML_PATH)
        m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_CONTACT
                               | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
                               | mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
        self.data = mujoco.MjData(m)
        self._payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
        self._feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in robot.FOOT_SITE]
        self._M = np.zeros((m.nv, m.nv))
        self._jac = np.zeros((3, m.nv))
        self._kkt = np.zeros((m.nv + 2, m.nv + 2))
        self._rhs = np.zeros(m.nv + 2)

    def set_payload(self, mass: float) -> None:
        """Put ``mass`` kg on the payload body (at the MJCF's payload point, no inertia)."""
        self.model.body_mass[self._payload] = mass
        # The subtree masses (and the other derived constants) follow the new mass.
        mujoco.mj_setConst(self.model, self.data)

    def _site(self, leg: Leg, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A foot site's (x, z), Jacobian (2, 7) and ``Jdot qd`` (2,), after mj_forward."""
        m, d, site = self.model, self.data, self._feet[leg]
        mujoco.mj_jacSite(m, d, self._jac, None, site)
        J = self._jac[_XZ].copy()
        mujoco.mj_jacDot(m, d, self._jac, None, d.site_xpos[site], m.site_bodyid[site])
        return d.site_xpos[site, _XZ].copy(), J, self._jac[_XZ] @ qd

    def motion(self, q: np.ndarray, qd: np.ndarray, stance: Leg, u: np.ndarray) -> PinnedMotion:
        """The pinned-foot accelerations, contact force and swing-foot motion under u.

        Args:
            q: qpos, (7,).
            qd: qvel, (7,).
            stance: the pinned leg.
            u: actuator controls (torques), (4,), N m.
        """
        m, d = self.model, self.data
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, u
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self._M)
        x_st, J_st, jd_st = self._site(stance, qd)
        x_sw, J_sw, jd_sw = self._site(stance.other, qd)
        nv = m.nv
        K, rhs = self._kkt, self._rhs
        K[:nv, :nv], K[:nv, nv:], K[nv:, :nv] = self._M, -J_st.T, J_st
        rhs[:nv], rhs[nv:] = d.qfrc_smooth, -jd_st
        sol = np.linalg.solve(K, rhs)
        qdd = sol[:nv]
        return PinnedMotion(qdd=qdd, lam=sol[nv:], p_sw=x_sw - x_st, v_sw=(J_sw - J_st) @ qd,
                            a_sw=(J_sw @ qdd + jd_sw) - (J_st @ qdd + jd_st))


def _norm_rates(x: np.ndarray, x_dot: np.ndarray,
                x_ddot: np.ndarray) -> tuple[float, float, float]:
    """``rho = |x|`` and its first two time derivatives along x(t)."""
    rho = float(np.hypot(*x))
    xv = float(x @ x_dot)
    return rho, xv / rho, (float(x_dot @ x_dot) + float(x @ x_ddot)) / rho - xv**2 / rho**3


def true_rows(motion: PinnedMotion, q: np.ndarray, qd: np.ndarray, stance: Leg, gait: Gait,
              settings: ConstraintSettings, clf: RESCLF, window: StoneWindow) -> np.ndarray:
    """Every row's true value at one state from the true motion, in :data:`ROWS` order.

    Each row is written from its definition (module docstring), not with the
    controller's row builders: the ECBF rows ``h_ddot + (gamma1 + gamma) h_dot +
    gamma gamma1 h`` of the two circles (:mod:`safety_filter.core.barriers`), the contact
    rows, and the CLF row ``-(V_dot + lambda V)``.

    Args:
        motion: the true motion at (q, qd) under the sample's torque.
        q: qpos, (7,).
        qd: qvel, (7,).
        stance: the stance leg.
        gait: the gait whose virtual constraints define the outputs.
        settings: the constraint set (poles, radii, delta_N, k_f).
        clf: the CLF (``P_eps`` and the decay rate).
        window: the landing window relative to the stance foot.
    """
    s = settings
    p, v, a = motion.p_sw, motion.v_sw, motion.a_sw
    # h1 = R1 + l_max - |(R1 + l_f, h_f)|: inside O1.
    rho1 = _norm_rates(p + (s.R1, 0.0), v, a)
    h1 = (s.R1 + window.l_max - rho1[0], window.l_max_dot - rho1[1],
          window.l_max_ddot - rho1[2])
    # h2 = |(l_f - l_min/2, R2 + h_f)| - |(R2, l_min/2)|: outside O2, whose centre moves.
    half = np.array([window.l_min, window.l_min_dot, window.l_min_ddot]) / 2
    rho2 = _norm_rates(p + (-half[0], s.R2), v - (half[1], 0.0), a - (half[2], 0.0))
    r0 = _norm_rates(np.array([s.R2, half[0]]), np.array([0.0, half[1]]),
                     np.array([0.0, half[2]]))
    h2 = np.subtract(rho2, r0)
    # B = h_dot + gamma1 h and the row B_dot + gamma B >= 0 (safety_filter.core.ecbf).
    ecbf = [h_ddot + (s.gamma1 + s.gamma) * h_dot + s.gamma * s.gamma1 * h
            for h, h_dot, h_ddot in (h1, h2)]
    F, N = motion.lam
    # Outputs y = H q - h_d(theta) and their true second derivative.
    H, c = robot.output_matrix(stance), robot.phase_row(stance)
    h_d, dh_d, ddh_d = gait.desired(float(c @ q))
    theta_dot = float(c @ qd)
    y = H @ q - h_d
    y_dot = H @ qd - dh_d * theta_dot
    y_ddot = H @ motion.qdd - ddh_d * theta_dot**2 - dh_d * float(c @ motion.qdd)
    eta, eta_dot = np.concatenate((y, y_dot)), np.concatenate((y_dot, y_ddot))
    V = float(eta @ clf.P_eps @ eta)
    V_dot = 2.0 * float(eta @ clf.P_eps @ eta_dot)
    return np.array([*ecbf, N - s.delta_N, s.k_f * N - F, s.k_f * N + F,
                     -(V_dot + clf.lam * V)])


def _window(rng: np.random.Generator) -> StoneWindow:
    """A landing window around typical step lengths, moving at up to 0.5 m/s."""
    center = rng.uniform(0.25, 0.6)
    rate = rng.uniform(-0.5, 0.5)
    accel = rng.uniform(-5.0, 5.0)
    return StoneWindow(l_min=center - 0.025, l_max=center + 0.025, l_min_dot=rate,
                       l_max_dot=rate, l_min_ddot=accel, l_max_ddot=accel, center=center)


def _policy_states(rng: np.random.Generator, n: int, kind: str,
                   payload_range: tuple[float, float]) -> list[tuple]:
    """``n`` (q, qd, stance) states visited by a random or bang-bang policy (hybrid)."""
    import gymnasium

    import stepstone_gym

    env = gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid", scenario="random",
                         payload_range=payload_range, disable_env_checker=True)
    layout = env.unwrapped.layout
    states: list[tuple] = []
    try:
        while len(states) < n:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            action = np.sign(rng.uniform(-1, 1, robot.NU))
            hold = 0
            while len(states) < n:
                if kind == "random":
                    action = rng.uniform(-1.0, 1.0, robot.NU)
                elif hold <= 0:
                    action = np.sign(rng.uniform(-1, 1, robot.NU))
                    hold = int(rng.integers(20, 101))
                hold -= 1
                d = layout.decode(obs)
                states.append((d.q, d.qd, d.stance))
                obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
                if terminated or truncated:
                    break
    finally:
        env.close()
    return states


def _states(rng: np.random.Generator, n: int, payload_range: tuple[float, float],
            gaits: list) -> Iterator[tuple[str, np.ndarray, np.ndarray, Leg]]:
    """Yield (source, q, qd, stance) for ``n`` samples, the sources in equal shares."""
    model = RabbitModel()
    share = -(-n // len(SOURCES))
    tube = {"angle": 0.1, "rate": 1.0}
    for k in range(min(share, n)):
        gait = gaits[k % len(gaits)]
        s = rng.uniform(-0.25, 1.15)
        theta = gait.theta_plus + s * gait.dtheta
        stance = Leg(int(rng.integers(2)))
        q = gait.configuration(theta, stance)
        qd = gait.velocity(theta, rng.uniform(0.2, 1.2) * np.sqrt(2 * gait.info["zeta_minus"]),
                           stance)
        q[2:] += rng.uniform(-tube["angle"], tube["angle"], robot.NQ - 2)
        qd[2:] += rng.uniform(-tube["rate"], tube["rate"], robot.NQ - 2)
        yield ("gait", *model.pin(q, qd, stance, (0.0, 0.0)), stance)
    for k in range(min(share, max(n - share, 0))):
        gait = gaits[k % len(gaits)]
        theta = gait.theta_plus + rng.uniform(-0.3, 1.3) * gait.dtheta
        stance = Leg(int(rng.integers(2)))
        q = gait.configuration(theta, stance)
        q[2:] += rng.uniform(-0.6, 0.6, robot.NQ - 2)
        qd = np.zeros(robot.NQ)
        qd[2:] = rng.uniform(-4.0, 4.0, robot.NQ - 2)
        yield ("far", *model.pin(q, qd, stance, (0.0, 0.0)), stance)
    for j, kind in enumerate(("random", "bang_bang")):
        count = min(share, max(n - (2 + j) * share, 0))
        for q, qd, stance in _policy_states(rng, count, kind, payload_range):
            yield (kind, q, qd, stance)


def check_bounds(samples: int = 10000, seed: int = 0,
                 payload_range: tuple[float, float] = (0.0, 15.0), bounds: str = "certified",
                 tolerance: float = DEFAULT_TOLERANCE,
                 true_payload_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """Compare every robust row's bound with the true row on sampled states.

    Args:
        samples: number of (state, payload, mu) samples, >= 1.
        seed: seeds every draw.
        payload_range: the declared payload set, kg (certified bounds); the calibrated
            bounds are the shipped calibration's (0-15 kg) whatever this says.
        bounds: "certified" or "calibrated".
        tolerance: relative exceedance above which a bound counts as broken.
        true_payload_range: where the true payloads are drawn, kg; default the declared
            set (a wider one shows what a mis-declared set costs).

    Returns:
        ``samples``, ``rows_checked``, ``exceedances``, ``max_exceedance`` (<= 0 means
        every bound held), ``by_row`` (row name -> the same three figures),
        ``by_source``, the settings and the wall time.
    """
    samples = check_int("samples", samples, minimum=1)
    payload_range = check_payload_range(payload_range)
    drawn = (payload_range if true_payload_range is None
             else check_payload_range(true_payload_range, "true_payload_range"))
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    library = shipped_library(robust=bounds == "calibrated")
    gaits = [e.gait for e in library]
    config = HZDConfig(footstep=True, contact=True, robust=True, bounds=bounds,
                       declared_payload_kg=payload_range)
    controllers = [HZDController(config, gait=e.gait, uncertainty=e.uncertainty)
                   for e in library]
    truth = MujocoTruth()
    clf = RESCLF(robot.NU, config.epsilon)
    stats = {name: [0, 0, -np.inf] for name in ROWS}  # checked, exceedances, max
    by_source = {name: [0, 0, -np.inf] for name in SOURCES}
    for k, (source, q, qd, stance) in enumerate(_states(rng, samples, drawn, gaits)):
        g = k % len(controllers)
        ctrl = controllers[g]
        pick = rng.uniform()
        mass = drawn[0] if pick < 1 / 3 else drawn[1] if pick < 2 / 3 else rng.uniform(*drawn)
        mu = np.zeros(robot.NU) if rng.uniform() < 0.1 else rng.normal(0, MU_SCALE, robot.NU)
        truth.set_payload(mass)
        rows = _row_checks(ctrl, clf, truth, q, qd, stance, _window(rng), mu)
        if rows is None:
            continue
        for name, (bound, true) in rows.items():
            excess = (bound - true) / max(1.0, abs(true))
            for entry in (stats[name], by_source[source]):
                entry[0] += 1
                entry[1] += int(excess > tolerance)
                entry[2] = max(entry[2], excess)

    def figures(entry):
        return {"rows_checked": entry[0], "exceedances": entry[1],
                "max_exceedance": float(entry[2]) if entry[0] else None}

    total = [sum(e[0] for e in stats.values()), sum(e[1] for e in stats.values()),
             max(e[2] for e in stats.values())]
    return {"samples": samples, "bounds": bounds, "payload_range_kg": list(payload_range),
            "true_payload_range_kg": list(drawn), "seed": seed, "tolerance": tolerance,
            **figures(total),
            "by_row": {name: figures(e) for name, e in stats.items()},
            "by_source": {name: figures(e) for name, e in by_source.items()},
            "wall_s": time.perf_counter() - start}


def _row_checks(ctrl: HZDController, clf: RESCLF, truth: MujocoTruth, q: np.ndarray,
                qd: np.ndarray, stance: Leg, window: StoneWindow,
                mu: np.ndarray) -> dict[str, tuple[float, float]] | None:
    """Row name -> (robust bound, true value) at one sample; None if not IO-linearizable."""
    sd, response = ctrl.query(q, qd, stance)
    phase = ctrl.gait.phase(float(robot.phase_row(stance) @ q))
    try:
        tick = assemble_tick(ctrl.constraints, ctrl.qp, ctrl.gait, sd, q, qd, phase, window,
                             TickRows(footstep=True, contact=True, clf=clf, robust=True),
                             response)
    except np.linalg.LinAlgError:
        return None
    motion = truth.motion(q, qd, stance, tick.u_star + tick.U @ mu)
    true = true_rows(motion, q, qd, stance, ctrl.gait, ctrl.constraints.settings, clf, window)
    blocks = (("swing", tick.rows["footstep"], 1.0),
              ("contact", tick.rows["contact"], 1.0),
              ("output", tuple(np.atleast_2d(np.asarray(x, dtype=float)) if i
                               else np.atleast_1d(float(x))
                               for i, x in enumerate(tick.clf_row)), -1.0))
    bounds = np.concatenate([
        _bound(ctrl, tick, phase, channel, np.atleast_1d(a), np.atleast_2d(b),
               np.atleast_2d(w), sign, mu) for channel, (a, b, w), sign in blocks])
    return {name: (float(lo), float(tr))
            for name, lo, tr in zip(ROWS, bounds, true, strict=True)}


def _bound(ctrl: HZDController, tick, phase: float, channel: str, a: np.ndarray,
           b: np.ndarray, w: np.ndarray, sign: float, mu: np.ndarray) -> np.ndarray:
    """The rows' worst case at ``mu``, by the QP core's own kernels."""
    n_g, m_in = b.shape
    if tick.factors is not None:
        fac = tick.factors
        n_f = fac.zeta0.shape[0]
        A, l = np.zeros((n_g, m_in + n_f)), np.zeros(n_g)
        kernels.factor_rows(A, l, 0, m_in, a, b, w, sign, fac.sensitivity[channel],
                            fac.theta_lo, fac.theta_hi, fac.zeta0, fac.Zeta)
        z = np.r_[mu, np.abs(fac.zeta0 + fac.Zeta @ mu)]
        return A @ z - l
    box = ctrl.constraints.box(channel, phase)
    A, l = np.zeros((n_g, 2 * m_in)), np.zeros(n_g)
    kernels.robust_rows(A, l, 0, m_in, a, b, w, sign, box.Delta1_center, box.Delta2_center,
                        box.Delta1_max, box.Delta2_max, True)
    return A @ np.r_[mu, np.abs(mu)] - l

