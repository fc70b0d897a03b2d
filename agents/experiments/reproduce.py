"""The paper's Section 6 experiment: ten moving stones, an unknown torso load.

The controller's nominal model has no payload; the simulated robot carries
``payload`` kg on its torso. The run goes through the Gymnasium environment (the
controller reads observations only), on either physics backend. ``robust`` uses the
calibrated uncertainty bounds (:mod:`safety_filter.rabbit.rows`), ``nominal`` is the same
CBF-CLF-QP without them (the paper's non-robust comparison). Violations are counted
per control tick on the true robot by the environment, with the project's one
definition (:mod:`stepstone_gym.constraints`: normal force with the true mass,
friction, torque before the clip, landings outside the window), independently of the
controller's own bookkeeping. The report also says how often the controller's QP
needed slack (``relaxed_ticks``) and how much (``max_slack``, per group).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.controllers import hzd_agent
from agents.envs import make_env
from agents.experiments.options import GAIT_SETS
from agents.experiments.runner import RunLog, run_episode, step_table
from agents.gait_library import GaitLibraryAgent, shipped_library
from agents.hzd import CONTROLLERS, HZDAgent
from safety_filter.rabbit.library import FAMILY_PLANNER, family_library
from safety_filter.rabbit.rows import BOUNDS, RabbitUncertainty
from stepstone_gym import robot
from stepstone_gym.gait import Gait
from stepstone_gym.stones import StoneSequence, paper_stones
from stepstone_gym.validation import check_choice, check_int, check_number

#: How a report names the gait sets (:data:`~agents.experiments.options.GAIT_SETS`).
GAIT_SET_NAMES = {"single": "one gait", "library": "gait library", "family": "gait family"}


@dataclass(frozen=True)
class ReproduceSettings:
    """One run of the experiment.

    Attributes:
        controller: "robust" (calibrated bounds) or "nominal" (none).
        payload_kg: the true robot's torso payload, kg (the controller does not know it).
        steps: stones walked.
        gaits: the default agent's gaits
            (:data:`~agents.experiments.options.GAIT_SETS`): it switches among the
            shipped library's (:mod:`agents.gait_library`) or the family's members at
            step starts, or walks the shipped gait alone as in the paper.
        bounds: the robust controller's "certified" (default) or "calibrated" bounds
            (the family's members have certified bounds only).
    """

    controller: str = "robust"  # or "nominal"
    payload_kg: float = 15.0
    steps: int = 10
    gaits: str = "library"
    bounds: str = "certified"

    def __post_init__(self) -> None:
        check_choice("controller", self.controller, CONTROLLERS)
        check_choice("bounds", self.bounds, BOUNDS)
        check_choice("gaits", self.gaits, GAIT_SETS)
        if self.gaits == "family" and self.calibrated:
            raise ValueError("the gait family's members have certified bounds only "
                             "(bounds='certified')")
        object.__setattr__(self, "payload_kg", check_number("payload_kg", self.payload_kg,
                                                            minimum=0.0))
        object.__setattr__(self, "steps", check_int("steps", self.steps, minimum=1))

    @property
    def calibrated(self) -> bool:
        """Whether the robust controller runs on calibrated bounds."""
        return self.controller == "robust" and self.bounds == "calibrated"


def settings_agent(settings: ReproduceSettings,
                   uncertainty: RabbitUncertainty | None = None, backend: str | None = None,
                   gait: Gait | None = None, compiled: bool = True, physics: str = "hybrid"
                   ) -> HZDAgent | GaitLibraryAgent:
    """The agent :func:`reproduce` runs for ``settings``.

    The shipped gait library, the gait family (planned with ``FAMILY_PLANNER``) or one
    gait, by ``settings.gaits``; the other arguments as for
    :func:`agents.controllers.hzd_agent` (``physics``: the rows are written for its
    contact).
    """
    library, planner = None, None
    if settings.gaits == "library":
        library = shipped_library(robust=settings.calibrated)
    elif settings.gaits == "family":
        library, planner = family_library(), FAMILY_PLANNER
    return hzd_agent(settings.controller, uncertainty, backend=backend, gait=gait,
                     library=library, planner=planner,
                     bounds="calibrated" if uncertainty is not None else settings.bounds,
                     compiled=compiled, physics=physics)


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
    agent = agent or settings_agent(settings, physics=physics)
    if isinstance(agent, GaitLibraryAgent):
        agent.reset()
    # The episode starts on the controller's own gait orbit.
    env = make_env(physics, stones=stones, payload_kg=settings.payload_kg, max_seconds=60.0,
                   gait=agent.controller.gait)
    log = run_episode(env, agent, max_steps=settings.steps, progress=progress)
    env.close()
    steps = step_table(log, stones)
    violations = log.violation_counts()
    failure = None if log.success else (log.termination or "timeout")
    report = {
        "controller": settings.controller,
        "gaits": GAIT_SET_NAMES[settings.gaits] if isinstance(agent, GaitLibraryAgent)
        else "one gait",
        "physics": physics,
        "payload_kg": settings.payload_kg,
        "steps_requested": settings.steps,
        "steps_completed": len(log.touchdowns),
        "failure": failure,
        "landings_inside": sum(td.margin >= 0.0 for td in log.touchdowns),
        "violations": violations,
        "violating_ticks": int(np.any(list(log.violations.values()), axis=0).sum())
        if log.violations else 0,
        "relaxed_ticks": int(log.relaxed.sum()),
        "max_slack": log.slack_summary(),
        **torque_saturation(log),
        "simulated_s": float(log.t[-1]) if len(log.t) else 0.0,
        "steps": steps,
    }
    if isinstance(agent, GaitLibraryAgent):
        report["gait_choices"] = list(agent.choices)
    return log, report


def torque_saturation(log: RunLog, late_s: float = 0.1) -> dict[str, float | int]:
    """Ticks with some joint at the torque limit, and where in the step they fall.

    Args:
        log: the episode.
        late_s: "late" means within this many seconds before the step's last tick, s.

    Returns:
        ``saturated_ticks`` (some |u_j| >= 150 N m, to round-off), ``saturated_share``
        (of all ticks) and ``saturated_late_share`` (of the saturated ticks, the share
        in the last ``late_s`` of their step; 0 without saturated ticks).
    """
    saturated = np.any(np.abs(log.u) >= robot.U_MAX * (1.0 - 1e-9), axis=1)
    n = int(saturated.sum())
    late = 0
    if n:
        steps = log.step_index
        step_end = np.zeros(int(steps.max()) + 1)
        np.maximum.at(step_end, steps, log.t)
        late = int(np.sum(saturated & (step_end[steps] - log.t < late_s)))
    return {"saturated_ticks": n, "saturated_share": n / max(len(log.u), 1),
            "saturated_late_share": late / n if n else 0.0}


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
           f"{report['violating_ticks']}"
    if len(v) == 1:
        cell += f" ({_SHORT[next(iter(v))]})"
    elif v:
        cell += " (" + ", ".join(f"{n} {_SHORT[k]}" for k, n in v.items()) + ")"
    if failure not in (None, "missed_stone"):
        cell += f", {failure} in step {step}"
    return cell
