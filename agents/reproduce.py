"""The paper's Section 6 experiment: ten moving stones, an unknown torso load.

The controller's nominal model has no payload; the simulated robot carries
``payload`` kg on its torso. The run goes through the Gymnasium environment (the
controller reads observations only), on either physics backend. ``robust`` uses the
calibrated uncertainty bounds (:mod:`safety_filter.rabbit`), ``nominal`` is the same
CBF-CLF-QP without them (the paper's non-robust comparison). Violations are counted
per control tick on the true robot, independently of the controller's own bookkeeping:

* ``footstep``: ticks where a footstep barrier h1 or h2 (paper eq. 40), evaluated on the
  true swing-foot position and the stone's window, is negative, plus landings outside
  the window;
* ``normal_force``: ``N < 0.1 m g`` with m the TRUE mass (robot + payload);
* ``friction``: ``|F/N| > 0.8``;
* ``torque``: ``|u| > 150 N m``.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from agents.experiment import RunLog, make_env, run_episode, step_table
from agents.gait_library import GaitLibraryAgent, LibraryGait, shipped_library
from agents.hzd import HZDAgent, HZDConfig
from safety_filter.barriers import TwoCircleBarrier
from safety_filter.rabbit import RabbitUncertainty
from stepstone_gym import robot
from stepstone_gym.footstep import footstep_barriers
from stepstone_gym.gait import Gait
from stepstone_gym.model import GRAVITY
from stepstone_gym.stones import StoneSequence, paper_stones

TOL = 1e-6


@dataclass(frozen=True)
class ReproduceSettings:
    """One run of the experiment.

    Attributes:
        controller: "robust" (calibrated bounds) or "nominal" (none).
        payload_kg: the true robot's torso payload, kg (the controller does not know it).
        steps: stones walked.
        delta_N_ratio: the normal-force bound as a fraction of the true m g.
        k_f: the friction bound on |F/N|.
        gait_library: the default agent switches among the shipped gaits
            (:mod:`agents.gait_library`); False: the shipped gait alone, as in the paper.
    """

    controller: str = "robust"  # or "nominal"
    payload_kg: float = 15.0
    steps: int = 10
    delta_N_ratio: float = 0.1
    k_f: float = 0.8
    gait_library: bool = True

    def __post_init__(self) -> None:
        if self.controller not in ("robust", "nominal"):
            raise ValueError(f"controller must be 'robust' or 'nominal', got {self.controller!r}")
        if not (np.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ValueError("payload_kg must be >= 0")
        if self.steps < 1:
            raise ValueError("steps must be >= 1")


def make_agent(kind: str, uncertainty: RabbitUncertainty | None = None,
               backend: str | None = None, gait: Gait | None = None,
               library: Sequence[LibraryGait] | None = None,
               stones: StoneSequence | None = None) -> HZDAgent | GaitLibraryAgent:
    """The paper's unified QP (CLF, footstep ECBFs, contact, torque), robust or not.

    Args:
        kind: "robust" or "nominal".
        uncertainty: bounds of the robust QP (default: the shipped calibration, which
            belongs to the shipped gait: recalibrate for another gait).
        backend: QP backend name (default: DAQP).
        gait: the controller's gait (default: the shipped one).
        library: switch among these gaits (:mod:`agents.gait_library`; their own
            bounds, so ``uncertainty`` and ``gait`` are then ignored).
        stones: the stone profiles the library agent plans on (default: the paper's).
    """
    kw = {} if backend is None else {"backend": backend}
    robust = kind == "robust"
    config = HZDConfig(footstep=True, contact=True, robust=robust, **kw)
    if library is not None:
        if robust and any(e.uncertainty is None for e in library):
            raise ValueError("a robust gait library needs bounds for every gait")
        entries = library if robust else [LibraryGait(e.gait, None) for e in library]
        return GaitLibraryAgent(entries, stones or paper_stones(), config)
    return HZDAgent(config, uncertainty=(uncertainty or RabbitUncertainty.load()) if robust
                    else None, gait=gait)


def settings_agent(settings: ReproduceSettings, stones: StoneSequence | None = None,
                   uncertainty: RabbitUncertainty | None = None, backend: str | None = None,
                   gait: Gait | None = None) -> HZDAgent | GaitLibraryAgent:
    """The agent :func:`reproduce` runs for ``settings``.

    The shipped gait library, or one gait when ``settings.gait_library`` is False; the
    other arguments as for :func:`make_agent`.
    """
    library = (shipped_library(robust=settings.controller == "robust")
               if settings.gait_library else None)
    return make_agent(settings.controller, uncertainty, backend=backend, gait=gait,
                      library=library, stones=stones)


def count_violations(log: RunLog, settings: ReproduceSettings,
                     barrier: TwoCircleBarrier) -> dict[str, int]:
    """Ticks violating each constraint on the true robot (see the module docstring)."""
    mg = log.mass * GRAVITY
    N, F = log.contact[:, 1], log.contact[:, 0]
    out = {
        "normal_force": int(np.sum(N < settings.delta_N_ratio * mg * (1 - TOL))),
        "friction": int(np.sum(np.abs(F) > settings.k_f * N * (1 + TOL) + TOL)),
        "torque": int(np.sum(np.abs(log.u) > robot.U_MAX * (1 + TOL))),
    }
    h = np.array([
        min(footstep_barriers(p[0], p[1], w[0], w[1], barrier.R1, barrier.R2))
        for p, w in zip(log.swing.tolist(), log.windows.tolist(), strict=True)
    ])
    landings_out = sum(td.margin < -TOL for td in log.touchdowns)
    out["footstep"] = int(np.sum(h < -TOL)) + landings_out
    return out


def reproduce(
    settings: ReproduceSettings,
    stones: StoneSequence | None = None,
    agent: HZDAgent | GaitLibraryAgent | None = None,
    physics: str = "hybrid",
    progress: bool = False,
) -> tuple[RunLog, dict]:
    """Run the experiment through the environment; returns the log and the report.

    Args:
        settings: the run.
        stones: the stone profiles (default the paper's ten); the first
            ``settings.steps`` are walked.
        agent: the controller (default: :func:`settings_agent`).
        physics: "hybrid" (the paper's rigid model) or "mujoco".
        progress: show a progress bar.
    """
    stones = stones or paper_stones()
    if len(stones) < settings.steps:
        raise ValueError(f"{settings.steps} steps need as many stones, got {len(stones)}")
    stones = StoneSequence(steps=stones.steps[: settings.steps],
                           half_widths=stones.half_widths[: settings.steps])
    agent = agent or settings_agent(settings, stones)
    if isinstance(agent, GaitLibraryAgent):
        agent.reset()
    # The episode starts on the controller's own gait orbit.
    env = make_env(physics, stones, settings.payload_kg, gait=agent.controller.gait)
    log = run_episode(env, agent, max_steps=settings.steps, progress=progress)
    env.close()
    steps = step_table(log, stones)
    violations = count_violations(log, settings, agent.controller.constraints.barrier)
    failure = None if log.success else (log.termination or "timeout")
    report = {
        "controller": settings.controller,
        "gaits": "gait library" if isinstance(agent, GaitLibraryAgent) else "one gait",
        "physics": physics,
        "payload_kg": settings.payload_kg,
        "steps_requested": settings.steps,
        "steps_completed": len(log.touchdowns),
        "failure": failure,
        "landings_inside": sum(td.margin >= -TOL for td in log.touchdowns),
        "violations": violations,
        "total_violations": int(sum(violations.values())),
        "infeasible_ticks": int(log.relaxed.sum()),
        "simulated_s": float(log.t[-1]) if len(log.t) else 0.0,
        "steps": steps,
    }
    if isinstance(agent, GaitLibraryAgent):
        report["gait_choices"] = list(agent.choices)
    return log, report


_SHORT = {"normal_force": "N", "friction": "friction", "torque": "torque",
          "footstep": "footstep"}


def summary_cell(report: dict) -> str:
    """One run as the README's tables show it.

    "steps completed / landings inside / violating ticks (which)", or "FAILURE in step
    k" when the episode ended in a fall, slip, lift-off or scuff (a missed stone ends
    the episode too, and shows as the landings count).
    """
    failure = report["failure"]
    step = report["steps_completed"] + 1
    v = {k: n for k, n in report["violations"].items() if n}
    if failure not in (None, "missed_stone") and report["steps_completed"] == 0:
        return f"{failure} in step {step}"
    cell = f"{report['steps_completed']} / {report['landings_inside']} / " \
           f"{report['total_violations']}"
    if len(v) == 1:
        cell += f" ({_SHORT[next(iter(v))]})"
    elif v:
        cell += " (" + ", ".join(f"{n} {_SHORT[k]}" for k, n in v.items()) + ")"
    if failure not in (None, "missed_stone"):
        cell += f", {failure} in step {step}"
    return cell


def _sweep_one(job: tuple[ReproduceSettings, str]) -> dict:
    settings, physics = job
    return reproduce(settings, physics=physics)[1]


def sweep(
    payloads: Sequence[float], controllers: Sequence[str] = ("robust", "nominal"),
    physics: Sequence[str] = ("hybrid",), gait_library: bool = True, steps: int = 10,
    workers: int = 1,
) -> list[dict]:
    """``reproduce`` on the paper's stones for every (physics, controller, payload).

    Args:
        payloads: true payloads, kg.
        controllers: "robust" and/or "nominal".
        physics: "hybrid" and/or "mujoco".
        gait_library: switch gaits (else the shipped gait alone).
        steps: stones per run.
        workers: processes (runs are independent and deterministic).

    Returns:
        The reports, in the order physics, controller, payload.
    """
    jobs = [(ReproduceSettings(controller=c, payload_kg=float(p), steps=steps,
                               gait_library=gait_library), ph)
            for ph in physics for c in controllers for p in payloads]
    if workers <= 1:
        return [_sweep_one(job) for job in jobs]
    # spawn: a fresh interpreter per worker (no inherited MuJoCo or torch state).
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        return list(ex.map(_sweep_one, jobs))


def sweep_table(reports: Sequence[dict]) -> str:
    """The reports of :func:`sweep` as a markdown table, and the largest payloads.

    One row per payload, one column per (controller, physics), then the gaits the
    robust controller chose where the library ran.
    """
    columns = list(dict.fromkeys((r["controller"], r["physics"]) for r in reports))
    payloads = list(dict.fromkeys(r["payload_kg"] for r in reports))
    by = {(r["controller"], r["physics"], r["payload_kg"]): r for r in reports}
    gait_cols = [c for c in columns
                 if c[0] == "robust" and any("gait_choices" in by.get((*c, p), {})
                                             for p in payloads)]
    head = ["payload"] + [f"{c}, {ph}" for c, ph in columns] + \
        [f"gaits, {c} {ph}" for c, ph in gait_cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in payloads:
        cells = [f"{p:g} kg"] + [summary_cell(by[(*c, p)]) for c in columns]
        cells += [" ".join(map(str, by[(*c, p)].get("gait_choices", []))) for c in gait_cols]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for c, ph in columns:
        ok = [p for p in payloads
              if by[(c, ph, p)]["total_violations"] == 0 and by[(c, ph, p)]["failure"] is None]
        best = f"{max(ok):g} kg" if ok else "none"
        lines.append(f"largest payload with zero violations, {c} on {ph}: {best}")
    return "\n".join(lines)
