"""The one episode runner: an agent in ``RabbitStones-v1``, logged tick by tick.

``stepstone walk``, ``reproduce``, ``sweep``, ``evaluate`` and the tutorial notebook
run their agents through :func:`run_episode` (environments from
:func:`agents.envs.make_env`; ``physics="hybrid"``: the paper's rigid model,
``"mujoco"``: contact physics). It logs each control tick from the observation and
``info`` only, as a real robot's log would be; :class:`RunLog` carries what the per-step
tables, the violation counts and the figures read.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from agents.gait_library import share_plans
from stepstone_gym import robot
from stepstone_gym.observation import DecodedObservation, ObservationLayout
from stepstone_gym.stones import StoneSequence


@dataclass
class Touchdown:
    """One landing, from the environment's info (SI units)."""

    index: int
    t: float
    duration: float
    landing: float
    margin: float


@dataclass
class RunLog:
    """Per-tick log of an episode (state before the tick, torque and contact of it).

    Attributes:
        t: (n,) s. q, qd: (n, 7) relative to the stance foot. u: (n, 4) N m.
        contact: (n, 2) stance contact force (F, N), N. swing: (n, 2) (l_f, h_f), m.
        tau: (n,) s. stance: (n,) int. windows: (n, 2) (l_min, l_max), m.
        step_index: (n,) step number of each tick. touchdowns: the landings.
        termination: the env's termination reason, or None. success: reached the end.
        mass: true robot mass (robot + payload), kg.
        relaxed: (n,) bool: the QP whose solution was applied needed slack (the safety
            filter's when the environment has one, else the HZD agent's; False for
            agents without a QP).
        slacks: group name -> (n,) the largest slack of the group's rows per tick.
        violations: constraint name -> (n,) bool, the environment's
            ``info["cost_breakdown"]`` (:mod:`stepstone_gym.constraints`).
        certified: (n,) bool, the filter's ``certified`` (False without a filter).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    contact: np.ndarray
    swing: np.ndarray
    tau: np.ndarray
    stance: np.ndarray
    windows: np.ndarray
    step_index: np.ndarray
    touchdowns: list[Touchdown] = field(default_factory=list)
    termination: str | None = None
    success: bool = False
    mass: float = 32.0
    relaxed: np.ndarray | None = None
    slacks: dict[str, np.ndarray] = field(default_factory=dict)
    violations: dict[str, np.ndarray] = field(default_factory=dict)
    certified: np.ndarray | None = None

    def violation_counts(self) -> dict[str, int]:
        """Violating ticks per constraint (the one definition of a violation)."""
        return {name: int(v.sum()) for name, v in self.violations.items()}

    def violating(self) -> np.ndarray:
        """(n,) bool: the tick violates some constraint."""
        out = np.zeros(len(self.t), dtype=bool)
        for v in self.violations.values():
            out |= v
        return out

    def since_touchdown(self, dt: float) -> np.ndarray:
        """(n,) s from the latest touchdown to each tick's end (inf before the first).

        The touchdown's own tick reads 0: on MuJoCo the impact and the double support
        happen inside it.

        Args:
            dt: the control period, s.
        """
        ends = self.t + dt
        times = np.array([td.t for td in self.touchdowns])
        k = np.searchsorted(times, ends + 1e-9, side="right") - 1
        return np.where(k >= 0, ends - times[np.maximum(k, 0)] if len(times) else np.inf,
                        np.inf)

    def slack_summary(self) -> dict[str, float]:
        """The largest slack of each group over the episode (0.0: never relaxed)."""
        return {name: float(v.max(initial=0.0)) for name, v in self.slacks.items()}


def step_table(log: RunLog, stones: StoneSequence | None = None) -> list[dict]:
    """Per-step figures of the completed steps (the keys of the JSON outputs)."""
    mg = log.mass * 9.81
    rows = []
    for td in log.touchdowns:
        sel = log.step_index == td.index
        N, F = log.contact[sel, 1], log.contact[sel, 0]
        row = {
            "index": td.index, "step_length_m": td.landing, "duration_s": td.duration,
            "peak_torque_Nm": float(np.abs(log.u[sel]).max()),
            "max_torque_Nm": float(np.abs(log.u[sel]).max()),
            "min_N_over_mg": float(N.min() / mg),
            # Ticks without stance contact (MuJoCo's impact transients) have no ratio.
            "max_F_over_N": float(np.max(np.abs(F[N > 0] / N[N > 0]), initial=0.0)),
            "relaxed_ticks": int(log.relaxed[sel].sum()) if log.relaxed is not None else 0,
        }
        if stones is not None:
            w = stones.window(td.index, td.duration)
            row.update(window_m=[w.l_min, w.l_max], landing_m=td.landing, margin_m=td.margin)
        rows.append(row)
    return rows


def run_episode(
    env: gym.Env,
    agent,
    seed: int = 0,
    max_steps: int | None = None,
    max_time: float = 60.0,
    progress: bool = False,
    on_tick: Callable[[dict], None] | None = None,
) -> RunLog:
    """Run one episode of ``agent`` (SB3-style ``predict``) and log it.

    Args:
        env: the environment (its stones set the number of steps).
        agent: anything with ``predict(obs, deterministic=True) -> (action, state)``.
        seed: reset seed.
        max_steps: stop after this many touchdowns (default: the env's end).
        max_time: stop after this much simulated time, s.
        progress: show a progress bar over the steps.
        on_tick: called with each tick's info.
    """
    base = env.unwrapped
    layout: ObservationLayout = base.layout
    dt = base.control_dt
    obs, info = env.reset(seed=seed)
    share_plans(agent, env)  # a library agent and the filter's backup plan each step once
    ticks = _TickColumns()
    touchdowns: list[Touchdown] = []
    total = max_steps if max_steps is not None else len(base.stones)
    bar = tqdm(total=total, desc="walking", unit="step", disable=not progress)
    t, step_start, termination, success = 0.0, 0.0, None, False
    while t < max_time:
        ticks.observed(t, layout.decode(obs), info)
        action, _ = agent.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        ticks.stepped(info, agent, action)
        t += dt
        if on_tick is not None:
            on_tick(info)
        if info["touchdown"]:
            touchdowns.append(Touchdown(index=len(touchdowns), t=t, duration=t - step_start,
                                        landing=info["landing_position"],
                                        margin=info["landing_margin"]))
            step_start = t
            bar.update(1)
        if terminated or truncated:
            termination, success = info["termination"], bool(info["success"])
            break
        if max_steps is not None and len(touchdowns) >= max_steps:
            success = True
            break
    bar.close()
    return ticks.run_log(touchdowns, termination, success, base.true_mass)


class _TickColumns:
    """The per-tick columns of a :class:`RunLog`, appended to as :func:`run_episode` runs."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in (
            "t", "q", "qd", "u", "lam", "swing", "tau", "stance", "win", "step", "relaxed",
            "certified")}
        self.slacks: dict[str, list] = {}
        self.broken: dict[str, list] = {}

    def observed(self, t: float, d: DecodedObservation, info: dict) -> None:
        """Log the state a tick starts from: its decoded observation and step index."""
        rows = self.rows
        rows["t"].append(t)
        rows["q"].append(d.q)
        rows["qd"].append(d.qd)
        rows["swing"].append(d.p_sw)
        rows["tau"].append(d.tau)
        rows["stance"].append(int(d.stance))
        rows["win"].append((d.window.l_min, d.window.l_max))
        rows["step"].append(info.get("step_index", 0))

    def stepped(self, info: dict, agent, action) -> None:
        """Log what the tick applied (torque, QP status and slacks) and met (contact, costs)."""
        applied, status, tick_slacks, certified = _applied(info, agent, action)
        self.rows["u"].append(applied)
        self.rows["relaxed"].append(status != "optimal")
        self.rows["certified"].append(certified)
        for name, values in tick_slacks.items():
            self.slacks.setdefault(name, []).append(float(np.max(values, initial=0.0)))
        for name, value in info["cost_breakdown"].items():
            self.broken.setdefault(name, []).append(bool(value))
        self.rows["lam"].append((info["F"], info["N"]))

    def run_log(self, touchdowns: list[Touchdown], termination: str | None, success: bool,
                mass: float) -> RunLog:
        """The columns as arrays, with the episode's other fields (:class:`RunLog`'s)."""
        rows = self.rows
        return RunLog(
            t=np.array(rows["t"]), q=np.array(rows["q"]), qd=np.array(rows["qd"]),
            u=np.array(rows["u"]), contact=np.array(rows["lam"]),
            swing=np.array(rows["swing"]), tau=np.array(rows["tau"]),
            stance=np.array(rows["stance"]), windows=np.array(rows["win"]),
            step_index=np.array(rows["step"]), relaxed=np.array(rows["relaxed"]),
            slacks={k: np.array(v) for k, v in self.slacks.items()},
            violations={k: np.array(v) for k, v in self.broken.items()},
            certified=np.array(rows["certified"]), touchdowns=touchdowns,
            termination=termination, success=success, mass=mass,
        )


def _applied(info: dict, agent, action) -> tuple[np.ndarray, str, dict, bool]:
    """The torque applied (N m), its QP's status and slacks, and whether it was certified.

    The safety filter's when the environment has one (``info["filter"]``), else the
    HZD agent's own QP (``agent.last``); agents without a QP count as "optimal".
    """
    flt = info.get("filter")
    if flt is not None:
        return (np.asarray(flt["action"], dtype=float) * robot.U_MAX, flt["status"],
                flt["slacks"], bool(flt["certified"]))
    torque = np.clip(np.asarray(action, dtype=float), -1, 1) * robot.U_MAX
    last = getattr(agent, "last", None)
    if last is None:
        return torque, "optimal", {}, False
    return torque, last.qp.status.value, last.qp.slacks, False
