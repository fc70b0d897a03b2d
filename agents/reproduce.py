"""The paper's Section 6 experiment: ten moving stones, an unknown torso load.

The controller's nominal model has no payload; the simulated robot carries
``payload`` kg on its torso. ``robust`` uses the calibrated uncertainty bounds
(:mod:`safety_filter.rabbit`), ``nominal`` is the same CBF-CLF-QP without them (the
paper's non-robust comparison). Violations are counted per control tick on the true
robot, independently of the controller's own bookkeeping:

* ``footstep``: ticks where a footstep barrier h1 or h2 (paper eq. 40), evaluated on the
  true swing-foot position and the stone's window, is negative, plus landings outside
  the window;
* ``normal_force``: ``N < 0.1 m g`` with m the TRUE mass (robot + payload);
* ``friction``: ``|F/N| > 0.8``;
* ``torque``: ``|u| > 150 N m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.hzd import HZDConfig, HZDController
from agents.walking import WalkResult, start_state, step_summaries, walk
from safety_filter.barriers import TwoCircleBarrier
from safety_filter.rabbit import RabbitUncertainty
from stepstone_gym import robot
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import GRAVITY, RabbitModel
from stepstone_gym.stones import StoneSequence, paper_stones

TOL = 1e-6


@dataclass(frozen=True)
class ReproduceSettings:
    """One run of the experiment."""

    controller: str = "robust"  # or "nominal"
    payload_kg: float = 15.0
    steps: int = 10
    delta_N_ratio: float = 0.1
    k_f: float = 0.8

    def __post_init__(self) -> None:
        if self.controller not in ("robust", "nominal"):
            raise ValueError(f"controller must be 'robust' or 'nominal', got {self.controller!r}")
        if not (np.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ValueError("payload_kg must be >= 0")
        if self.steps < 1:
            raise ValueError("steps must be >= 1")


def make_controller(kind: str, uncertainty: RabbitUncertainty | None = None,
                    backend: str | None = None) -> HZDController:
    """The paper's unified QP (CLF, footstep ECBFs, contact, torque), robust or not."""
    kw = {} if backend is None else {"backend": backend}
    if kind == "robust":
        unc = uncertainty or RabbitUncertainty.load()
        return HZDController(HZDConfig(footstep=True, contact=True, robust=True, **kw),
                             uncertainty=unc)
    return HZDController(HZDConfig(footstep=True, contact=True, robust=False, **kw))


def count_violations(result: WalkResult, stones: StoneSequence, settings: ReproduceSettings,
                     barrier: TwoCircleBarrier) -> dict[str, int]:
    """Ticks violating each constraint on the true robot (see the module docstring)."""
    tr = result.trajectory
    mg = result.mass * GRAVITY
    N, F = tr.contact[:, 1], tr.contact[:, 0]
    out = {
        "normal_force": int(np.sum(N < settings.delta_N_ratio * mg * (1 - TOL))),
        "friction": int(np.sum(np.abs(F) > settings.k_f * N * (1 + TOL) + TOL)),
        "torque": int(np.sum(np.abs(tr.u) > robot.U_MAX * (1 + TOL))),
    }
    h = np.array([
        min(barrier.upper(p, w[1], 0.0, 0.0).h, barrier.lower(p, w[0], 0.0, 0.0).h)
        for p, w in zip(tr.swing, result.windows, strict=True)
    ])
    landings_out = sum(
        not (w.l_min - TOL <= e.step_length <= w.l_max + TOL)
        for e, w in ((e, stones.window(e.index, e.duration)) for e in tr.steps)
    )
    out["footstep"] = int(np.sum(h < -TOL)) + landings_out
    return out


def reproduce(
    settings: ReproduceSettings,
    stones: StoneSequence | None = None,
    controller: HZDController | None = None,
    progress: bool = False,
) -> tuple[WalkResult, dict]:
    """Run the experiment on the hybrid model; returns the walk and the report."""
    stones = stones or paper_stones()
    if len(stones) < settings.steps:
        raise ValueError(f"{settings.steps} steps need as many stones, got {len(stones)}")
    controller = controller or make_controller(settings.controller)
    sim = HybridSimulator(RabbitModel(payload_mass=settings.payload_kg))
    sim.reset(*start_state(controller.gait, controller.model))
    result = walk(controller, sim, settings.steps, stones=stones, progress=progress)
    summaries = step_summaries(result, stones)
    tr = result.trajectory
    violations = count_violations(result, stones, settings, controller.constraints.barrier)
    steps = [{
        "index": s.index, "window_m": list(s.window_m), "landing_m": s.landing_m,
        "margin_m": s.margin_m, "duration_s": s.duration_s,
        "min_N_over_mg": s.min_N_over_mg, "max_F_over_N": s.max_F_over_N,
        "max_torque_Nm": s.peak_torque_Nm, "infeasible_ticks": s.infeasible_ticks,
    } for s in summaries]
    report = {
        "controller": settings.controller,
        "payload_kg": settings.payload_kg,
        "steps_requested": settings.steps,
        "steps_completed": len(tr.steps),
        "failure": tr.failure.value if tr.failure is not None else None,
        "landings_inside": sum(s.margin_m >= -TOL for s in summaries),
        "violations": violations,
        "total_violations": int(sum(violations.values())),
        "infeasible_ticks": int(result.qp_relaxed.sum() + result.qp_failed.sum()),
        "qp_solve_us_median": float(np.median(result.solve_time_s) * 1e6),
        "simulated_s": float(tr.t[-1]) if len(tr.t) else 0.0,
        "steps": steps,
    }
    return result, report
