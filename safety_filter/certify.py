"""Falsification campaign of the robust rows' bounds (``stepstone check-bounds``).

The certified bounds of :mod:`safety_filter.rabbit` claim that every robust row is a
lower bound of the true row, for every payload of the declared set, at every state.
This module tries to break the claim. Each sample draws a state, a payload and a
virtual input ``mu``, builds the rows exactly as the controller and the filter do
(:func:`~safety_filter.rabbit.assemble_tick`, the QP core's worst-case kernels), and
compares each row's bound with the row evaluated on an independently built true model
(:class:`~stepstone_gym.model.RabbitModel` carrying the payload) at ``u = u* + U mu``.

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
from typing import Any

import numpy as np

from safety_filter import kernels
from safety_filter.clf import RESCLF
from safety_filter.controller import HZDConfig, HZDController
from safety_filter.library import shipped_library
from safety_filter.rabbit import assemble_tick, contact_rows_matrix
from stepstone_gym import robot
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow
from stepstone_gym.validation import check_int, check_payload_range

SOURCES = ("gait", "far", "random", "bang_bang")
ROWS = ("footstep_upper", "footstep_lower", "normal_force", "friction_forward",
        "friction_backward", "clf")
MU_SCALE = 200.0  # rad/s^2, standard deviation of the sampled virtual inputs
DEFAULT_TOLERANCE = 1e-9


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
                       payload_range=payload_range)
    controllers = [HZDController(config, gait=e.gait, uncertainty=e.uncertainty)
                   for e in library]
    true_model = RabbitModel()
    clf = RESCLF(robot.NU, config.epsilon)
    W = contact_rows_matrix(config.k_f)
    stats = {name: [0, 0, -np.inf] for name in ROWS}  # checked, exceedances, max
    by_source = {name: [0, 0, -np.inf] for name in SOURCES}
    for k, (source, q, qd, stance) in enumerate(_states(rng, samples, drawn, gaits)):
        g = k % len(controllers)
        ctrl = controllers[g]
        pick = rng.uniform()
        mass = drawn[0] if pick < 1 / 3 else drawn[1] if pick < 2 / 3 else rng.uniform(*drawn)
        mu = np.zeros(robot.NU) if rng.uniform() < 0.1 else rng.normal(0, MU_SCALE, robot.NU)
        true_model.set_payload(mass)
        rows = _row_checks(ctrl, clf, W, true_model, q, qd, stance, _window(rng), mu)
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


def _row_checks(ctrl: HZDController, clf: RESCLF, W: np.ndarray, true_model: RabbitModel,
                q: np.ndarray, qd: np.ndarray, stance: Leg, window: StoneWindow,
                mu: np.ndarray) -> dict[str, tuple[float, float]] | None:
    """Row name -> (robust bound, true value) at one sample; None if not IO-linearizable."""
    cons = ctrl.constraints
    if ctrl.certified:
        sd, response = ctrl.model.stance_and_payload(q, qd, stance)
    else:
        sd, response = ctrl.model.stance_dynamics(q, qd, stance), None
    phase = ctrl.gait.phase(float(robot.phase_row(stance) @ q))
    try:
        tick = assemble_tick(cons, ctrl.qp, ctrl.gait, sd, q, qd, phase, window, True, True,
                             clf, True, response)
    except np.linalg.LinAlgError:
        return None
    u = tick.u_star + tick.U @ mu
    st = true_model.stance_dynamics(q, qd, stance)
    _, _, Lf2_t, LgLf_t = ctrl.gait.io_linearization(st, q, qd)
    true_rows = {
        "footstep": tick.rows["footstep"][0] + tick.rows["footstep"][1] @ mu
        + tick.rows["footstep"][2] @ ((st.e + st.E @ u) - (sd.e + sd.E @ u)),
        "contact": W @ (st.c + st.d @ u) - np.array([cons.settings.delta_N, 0.0, 0.0]),
    }
    cv = clf(tick.y, tick.y_dot)
    true_rows["clf"] = np.array([-(cv.Lf_V + cv.Lg_V @ (Lf2_t + LgLf_t @ u) + cv.lam * cv.V)])
    blocks = {"footstep": ("swing", tick.rows["footstep"], 1.0),
              "contact": ("contact", tick.rows["contact"], 1.0),
              "clf": ("output", tuple(np.atleast_2d(np.asarray(x, dtype=float))
                                      if i else np.atleast_1d(float(x))
                                      for i, x in enumerate(tick.clf_row)), -1.0)}
    names = {"footstep": ROWS[:2], "contact": ROWS[2:5], "clf": ROWS[5:]}
    out = {}
    for key, (channel, (a, b, w), sign) in blocks.items():
        bound = _bound(ctrl, tick, phase, channel, np.atleast_1d(a), np.atleast_2d(b),
                       np.atleast_2d(w), sign, mu)
        for name, lo, tr in zip(names[key], bound, true_rows[key], strict=True):
            out[name] = (float(lo), float(tr))
    return out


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

