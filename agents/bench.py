"""Benchmarks behind ``stepstone bench``: a table on screen, a JSON dictionary back.

Timings are wall-clock medians and 95th percentiles over many repetitions on whatever
machine runs them; ratios are measured in the same process.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable

import numpy as np

from agents.hzd import HZDController
from agents.walking import start_state, walk
from stepstone_gym.hybrid import HybridSimulator
from stepstone_gym.model import RabbitModel


def _stats_us(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "n": len(a)}


def _time_calls(fn: Callable[[], object], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_controller_tick(controller: HZDController, steps: int) -> tuple[dict, list]:
    """Per-tick time of ``controller.control`` (model query + QP build + solve).

    Measured on the states that a walk of ``steps`` steps visits.
    """
    model = RabbitModel()
    sim = HybridSimulator(model)
    sim.reset(*start_state(controller.gait, model))
    states = []
    while sim.steps < steps and sim.failure is None:
        states.append((sim.q.copy(), sim.qd.copy(), sim.stance))
        sim.step(controller.control(sim.q, sim.qd, sim.stance).u)
    samples = []
    for q, qd, stance in states:
        t0 = time.perf_counter()
        controller.control(q, qd, stance)
        samples.append(time.perf_counter() - t0)
    return _stats_us(samples), states


def bench_hybrid_realtime(controller: HZDController, steps: int) -> float:
    """Simulated seconds per wall second of the closed-loop hybrid walk."""
    model = RabbitModel()
    sim = HybridSimulator(model)
    sim.reset(*start_state(controller.gait, model))
    t0 = time.perf_counter()
    res = walk(controller, sim, steps)
    wall = time.perf_counter() - t0
    return float(res.trajectory.t[-1] / wall)


def run_benchmarks(quick: bool = False) -> dict:
    """Run every benchmark, print a table and return the results."""
    steps = 4 if quick else 20
    results: dict = {"machine": {"python": platform.python_version(),
                                 "processor": platform.processor() or platform.machine()}}
    controller = HZDController()
    tick, _ = bench_controller_tick(controller, steps)
    results["clf_qp_tick_us"] = tick
    results["hybrid_realtime_factor"] = bench_hybrid_realtime(controller, steps)
    _print(results)
    return results


def _print(results: dict) -> None:
    print(f"{'benchmark':<34} {'value':>12} {'p95':>10}")
    print("-" * 58)
    for key, val in results.items():
        if key == "machine":
            continue
        if isinstance(val, dict) and "median" in val:
            print(f"{key:<34} {val['median']:>10.1f}us {val['p95']:>8.1f}us")
        elif isinstance(val, dict):
            for sub, v in val.items():
                if isinstance(v, dict) and "median" in v:
                    print(f"{key + '.' + sub:<34} {v['median']:>10.1f}us {v['p95']:>8.1f}us")
                else:
                    print(f"{key + '.' + sub:<34} {v:>12.3g}")
        else:
            print(f"{key:<34} {val:>12.3g}")
