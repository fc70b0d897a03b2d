"""The benchmarks of ``make bench`` (``python -m benchmarks``): a table and a JSON file.

Timings are wall-clock medians and 95th percentiles over many repetitions on whatever
machine runs them; ratios are measured in the same process.
"""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from agents.envs import make_env
from agents.experiments.reproduce import ReproduceSettings, reproduce, settings_agent
from agents.gait_design.verify import start_state, walk
from agents.hzd import HZDController
from agents.training.base import make_base
from benchmarks.speed import (
    measure_env_speed,
    measure_filtered_speed,
    measure_vector_env_speed,
    measure_walker2d_speed,
)
from benchmarks.train import measure_train_speed
from safety_filter.core.qp import available_backends
from safety_filter.filter.wrapper import FilterConfig
from safety_filter.rabbit.rows import io_map
from stepstone_gym import robot
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneSequence, paper_stones


@contextlib.contextmanager
def _c_stdout_silenced():
    """Send file descriptor 1 to /dev/null for the duration.

    OSQP 1.x prints "Polishing not needed" from C on every solve without an active
    constraint, whatever its verbose setting (osqp/osqp#785); it would bury the table.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _stats_us(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "n": len(a)}


def _walk_states(controller: HZDController, steps: int) -> list[tuple]:
    """(q, qd, stance) of every tick of a closed-loop hybrid walk of ``steps`` steps."""
    model = RabbitModel()
    sim = HybridSimulator(model)
    sim.reset(*start_state(controller.gait, model))
    states = []
    while sim.steps < steps and sim.failure is None:
        states.append((sim.q.copy(), sim.qd.copy(), sim.stance))
        sim.step(controller.control(sim.q, sim.qd, sim.stance).u)
    return states


def _time_each(fn: Callable[..., object], args: list[tuple]) -> dict:
    samples = []
    for a in args:
        t0 = time.perf_counter()
        fn(*a)
        samples.append(time.perf_counter() - t0)
    return _stats_us(samples)


def bench_controller_tick(controller: HZDController, steps: int) -> dict:
    """Per-tick time of ``controller.control`` (model query + QP build + solve).

    Measured on the states that a walk of ``steps`` steps visits.
    """
    return _time_each(controller.control, _walk_states(controller, steps))


def bench_stance_query(controller: HZDController, steps: int) -> dict:
    """Per-call time of ``RabbitModel.stance_dynamics`` on the states of a walk."""
    return _time_each(RabbitModel().stance_dynamics, _walk_states(controller, steps))


def bench_hybrid_realtime(controller: HZDController, steps: int) -> float:
    """Simulated seconds per wall second of the closed-loop hybrid walk."""
    model = RabbitModel()
    sim = HybridSimulator(model)
    sim.reset(*start_state(controller.gait, model))
    t0 = time.perf_counter()
    res = walk(controller, sim, steps)
    wall = time.perf_counter() - t0
    return float(res.trajectory.t[-1] / wall)


def _reproduce_ticks(backend: str | None, n_steps: int, compiled: bool = True):
    """A reproduction walk (paper stones, 15 kg, hybrid, the gait library).

    Args:
        backend: QP backend name (default: the default backend).
        n_steps: stones walked.
        compiled: the agent's controllers are the compiled ones where supported.

    Returns:
        The agent, its log and per tick (controller of the gait that ran it, q, qd,
        stance, window).
    """

    settings = ReproduceSettings(payload_kg=15.0, steps=n_steps)
    agent = settings_agent(settings, backend=backend, compiled=compiled)
    log, _ = reproduce(settings, agent=agent)
    stones = paper_stones()
    ticks = [(agent.controllers[agent.choices[min(int(k), len(agent.choices) - 1)]], q, qd,
              Leg(int(st)), stones.window(int(k), float(tau)))
             for q, qd, st, k, tau in zip(log.q, log.qd, log.stance, log.step_index, log.tau,
                                          strict=True)]
    return agent, log, ticks


def bench_robust_tick(backend: str | None, n_steps: int, compiled: bool = True) -> dict:
    """Per-tick time of the robust unified QP (model query + build + solve).

    Measured on the states of a reproduction walk (:func:`_reproduce_ticks`), each with
    the controller of the gait that ran it; the library's step-start rollouts are not
    ticks (they count in the realtime factor). ``compiled``: the compiled controller
    (:mod:`safety_filter.rabbit.fastpath`) where the backend has one, else the Python path.
    """
    _, _, ticks = _reproduce_ticks(backend, n_steps, compiled)
    return _time_each(lambda ctrl, *state: ctrl.control(*state), ticks)


def bench_robust_stages(n_steps: int) -> dict:
    """Median time of each stage of a robust tick and of the env around it, us.

    Same states as :func:`bench_robust_tick` (default backend). ``qp_solve`` is the QP
    core's whole ``solve`` (assembly, checks, backend, result), ``qp_backend`` the part
    inside the solver library's call(s); ``env_step`` and
    ``obs_decode`` replay the walk's torques through the environment.
    """

    agent, log, ticks = _reproduce_ticks(None, n_steps, compiled=False)
    stages: dict[str, list[float]] = {k: [] for k in (
        "stance_query", "io_map", "footstep_rows", "contact_rows", "clf_row", "qp_solve",
        "qp_backend", "env_step", "obs_decode")}

    def timed(name: str, fn: Callable[..., object], *args):
        t0 = time.perf_counter()
        out = fn(*args)
        stages[name].append(time.perf_counter() - t0)
        return out

    def clf_row(ctrl: HZDController, y: np.ndarray, y_dot: np.ndarray):
        cv = ctrl.clf(y, y_dot)
        return ctrl.constraints.clf(cv.Lf_V, cv.Lg_V, cv.V, cv.lam)

    for ctrl, q, qd, stance, window in ticks:
        sd = timed("stance_query", ctrl.model.stance_dynamics, q, qd, stance)
        y, y_dot, u_star, U = timed("io_map", io_map, sd, ctrl.gait, q, qd)
        timed("footstep_rows", ctrl.constraints.footstep, sd, u_star, U, window)
        timed("contact_rows", ctrl.constraints.contact, sd, u_star, U)
        timed("clf_row", clf_row, ctrl, y, y_dot)
        res = ctrl.control(q, qd, stance, window).qp
        stages["qp_solve"].append(res.solve_time_s)
        stages["qp_backend"].append(res.backend_time_s)
    stones = paper_stones()
    env = make_env("hybrid", stones=StoneSequence(steps=stones.steps[:n_steps],
                                                  half_widths=stones.half_widths[:n_steps]),
                   payload_kg=15.0, max_seconds=60.0, gait=agent.controllers[0].gait)
    layout = env.unwrapped.layout
    obs, _ = env.reset(seed=0)
    for u in log.u:
        timed("obs_decode", layout.decode, obs)
        obs, _, terminated, truncated, _ = timed("env_step", env.step, u / robot.U_MAX)
        if terminated or truncated:
            break
    env.close()
    return {k: float(np.median(v) * 1e6) for k, v in stages.items()}


def bench_reproduce_realtime(steps: int, gaits: str = "library", compiled: bool = True) -> float:
    """Simulated seconds per wall second of ``stepstone reproduce`` (hybrid, 15 kg).

    Args:
        steps: stones walked.
        gaits: the gaits walked (``ReproduceSettings.gaits``).
        compiled: the compiled controllers and rollouts (else the Python path).
    """

    settings = ReproduceSettings(payload_kg=15.0, steps=steps, gaits=gaits)
    # Built outside the timing, as the CLI does first.
    agent = settings_agent(settings, compiled=compiled)
    t0 = time.perf_counter()
    log, _ = reproduce(settings, agent=agent)
    return float(log.t[-1] / (time.perf_counter() - t0))


def bench_planner(steps: int, concurrent: bool = True, gaits: str = "library") -> dict:
    """Wall time of the gait library's planning at each step start, ms per step.

    The compiled rollouts of ``stepstone reproduce`` (paper stones, 15 kg, hybrid):
    each step start rolls out the library's plans on both ends of the declared payload
    set over the previewed stones (branch and bound).

    Args:
        steps: stones walked.
        concurrent: the two planning models' rollouts in threads (else one after the
            other; the same plans).
        gaits: "library" (the shipped three gaits) or "family" (the gait family's
            members, the nearest three to each window rolled out).
    """
    settings = ReproduceSettings(payload_kg=15.0, steps=steps)
    agent = settings_agent(settings) if gaits == "library" else make_base("family")
    library = agent.library
    library.concurrent = concurrent and library.concurrent
    plan = library.start_step
    times: list[float] = []

    def timed_plan(*args, **kwargs):
        t0 = time.perf_counter()
        out = plan(*args, **kwargs)
        times.append(time.perf_counter() - t0)
        return out

    library.start_step = timed_plan  # instance attribute: this agent only
    reproduce(settings, agent=agent)
    ms = np.array(times) * 1e3
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
            "steps": len(times)}


def bench_cold_start() -> float:
    """Seconds from a fresh interpreter to the first ``gymnasium.make`` + ``step``.

    Run in a subprocess (imports included) with the compiled kernels already cached,
    as after ``make``; the first run after a fresh install also pays the compilation
    (``python -m benchmarks.warm`` prints that).
    """
    code = ("import time; t0 = time.perf_counter(); import gymnasium, numpy, stepstone_gym; "
            "env = gymnasium.make(stepstone_gym.ENV_ID); env.reset(seed=0); "
            "env.step(numpy.zeros(4, dtype=numpy.float32)); "
            "print(time.perf_counter() - t0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def bench_env(seconds: float) -> dict:
    """Env ticks per second per physics backend (random actions), and env_vs_walker2d.

    The ratio is our MuJoCo env's simulated seconds per wall second over Walker2d-v5's,
    both measured in this process. ``vector_env_ticks_per_s``: the batched hybrid env at
    1, 16 and 64 robots (same-step autoreset), in the same process;
    ``vector_filtered_ticks_per_s``: the same through the vector filter at 4 and 64.
    """

    out = {}
    ticks = {}
    for physics in ("hybrid", "mujoco"):
        r = measure_env_speed(physics, seconds=seconds)
        ticks[physics] = r["ticks_per_s"]
        if physics == "mujoco":
            ours = r["ticks_per_s"] * r["dt"]
    walker = measure_walker2d_speed(seconds=seconds)
    out["env_ticks_per_s"] = ticks
    measure_vector_env_speed(4, seconds=0.2)  # compile outside the figure
    out["vector_env_ticks_per_s"] = {
        str(n): measure_vector_env_speed(n, seconds=seconds)["ticks_per_s"] for n in (1, 16, 64)
    }
    # Each robot's filter runs in Python: the figure is per-robot filter bound. Every
    # robot's filter plans its first step at the first tick (~0.15 s each, 64 of them
    # at once): that tick runs before the clock; the later step starts' plans count.
    out["vector_filtered_ticks_per_s"] = {
        str(n): measure_vector_env_speed(n, seconds=s * seconds, filtered=True,
                                         warmup_steps=1)["ticks_per_s"]
        for n, s in ((4, 3.0), (64, 10.0))
    }
    out["walker2d_steps_per_s"] = walker["steps_per_s"]
    out["env_vs_walker2d"] = ours / walker["sim_s_per_wall_s"]
    return out


def run_benchmarks(quick: bool = False) -> dict:
    """Run every benchmark, print a table and return the results."""
    steps = 4 if quick else 20
    results: dict = {"machine": {"python": platform.python_version(),
                                 "processor": platform.processor() or platform.machine()}}
    controller = HZDController()
    results["stance_query_us"] = bench_stance_query(controller, steps)
    results["clf_qp_tick_us"] = bench_controller_tick(controller, steps)
    results["hybrid_realtime_factor"] = bench_hybrid_realtime(controller, steps)
    n = 3 if quick else 10
    results["robust_qp_tick_us"] = bench_robust_tick(None, n)
    results["robust_qp_tick_python_us"] = bench_robust_tick(None, n, compiled=False)
    results["robust_tick_stages_us"] = bench_robust_stages(n)
    by_backend = {}
    for b in available_backends():  # the Python path, the same for every backend
        with _c_stdout_silenced():
            by_backend[b] = bench_robust_tick(b, 2 if quick else 4, compiled=False)
    results["robust_qp_tick_us_by_backend"] = by_backend
    results["reproduce_realtime_factor"] = bench_reproduce_realtime(n)
    results["reproduce_python_realtime_factor"] = bench_reproduce_realtime(n, compiled=False)
    results["reproduce_single_gait_realtime_factor"] = bench_reproduce_realtime(n, "single")
    results["planner_ms_per_step"] = bench_planner(n)
    results["planner_sequential_ms_per_step"] = bench_planner(n, concurrent=False)
    results["planner_family_ms_per_step"] = bench_planner(n, gaits="family")
    results["cold_start_s"] = bench_cold_start()
    results.update(bench_env(1.0 if quick else 3.0))
    results.update(measure_filtered_speed(seconds=1.0 if quick else 3.0))
    # The invariant filter (default: backup QP + filter QP per tick, planning at step
    # starts) against the pointwise filter of the rows alone, same process.
    pointwise = measure_filtered_speed(seconds=1.0 if quick else 3.0,
                                       config=FilterConfig(authority="pointwise"))
    # Predictive authority: one verification (the remaining step and the next on both
    # planning models) per 10-tick block of these per-tick random actions.
    predictive = measure_filtered_speed(seconds=2.0 if quick else 6.0,
                                        config=FilterConfig(authority="predictive"))
    results["filter_us_per_tick_by_mode"] = {
        "invariant": results["filter_us_per_tick"],
        "pointwise": pointwise["filter_us_per_tick"],
        "predictive": predictive["filter_us_per_tick"]}
    results["predictive_filtered_env_ticks_per_s"] = predictive["filtered_env_ticks_per_s"]
    # Training through the filter, residual on the HZD agent, one env (PPO updates in).
    results.update(measure_train_speed(rollouts=2 if quick else 3))
    # The shipped learned gait's stack: residual on the gait library (its base shares
    # the filter's plans).
    results["train_library_ticks_per_s"] = measure_train_speed(
        base="library", rollouts=2 if quick else 3)["train_ticks_per_s"]
    _print(results)
    return results


def _print(results: dict) -> None:
    print(f"{'benchmark':<42} {'value':>12} {'p95':>10}")
    print("-" * 66)
    for key, val in results.items():
        if key == "machine":
            continue
        if isinstance(val, dict) and "median" in val:
            unit = "ms" if "_ms_" in key else "us"
            print(f"{key:<42} {val['median']:>10.1f}{unit} {val['p95']:>8.1f}{unit}")
        elif isinstance(val, dict):
            for sub, v in val.items():
                if isinstance(v, dict) and "median" in v:
                    print(f"{key + '.' + sub:<42} {v['median']:>10.1f}us {v['p95']:>8.1f}us")
                elif isinstance(v, (int, float)):
                    print(f"{key + '.' + sub:<42} {v:>12.3g}")
        elif isinstance(val, (int, float)):
            print(f"{key:<42} {val:>12.3g}")
