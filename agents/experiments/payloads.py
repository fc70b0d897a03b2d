"""What the backup's two planning models claim of the payloads between them, checked.

The backup's planner, the predictive filter's verifier and the feasibility tag score a
plan on two rigid models, the ends of the declared payload set (0 and 15 kg), and call
it verified where both land every previewed stone. The true payload lies between the
ends, and the closed loop is not monotone in it, so the two ends' verdict is evidence,
not proof, for the payloads in between. This check measures how much evidence: from the
step starts of walks on seeded stones (one policy per source of states: the gait
library, the one-gait controller, random torques through the safety filter), every plan
of the shipped library is rolled out in full on models over a grid of payloads across
the declared set (:func:`~safety_filter.rabbit.library.model_plan_scores`), and for
every plan the ends verify (score >= 0 on both) it reports the *deficit*, the ends'
score minus the smallest score over the grid (m; > 0 where an interior payload lands
closer to a window edge than either end), on the plans every payload of the grid lands,
and the plans an interior payload misses (falls, slips or lands outside a window) with
the ends' score of each: a floor on the ends' score above every such score would have
excluded them. The misses the grid's centre payload verifies as well are those a third
planning model at the centre would not have caught.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.envs import make_env
from agents.experiments.evaluation import episode_seeds
from agents.experiments.options import PAYLOAD_SOURCES
from agents.factory import make_agent
from safety_filter.rabbit.controller import HZDConfig
from safety_filter.rabbit.library import (
    GaitLibrary,
    RolloutPlanner,
    model_plan_scores,
    shipped_library,
)
from stepstone_gym.validation import check_int, check_payload_range

#: The sources of step-start states (:data:`PAYLOAD_SOURCES`, in order): (agent spec,
#: through the safety filter).
SOURCES: dict[str, tuple[str, bool]] = dict(zip(PAYLOAD_SOURCES, (
    ("hzd-library", False), ("hzd", False), ("random", True)), strict=True))


def _step_starts(agent_spec: str, filter_on: bool, seed: int, difficulty: str,
                 payload_range: tuple[float, float], max_ticks: int
                 ) -> tuple[list[tuple[int, np.ndarray, np.ndarray, Any]], Any]:
    """One episode's step-start states ``(step, q, qd, stance)`` and its stones."""
    env = make_env("hybrid", scenario="random", difficulty=difficulty,
                   payload_range=payload_range, filter_on=filter_on)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    agent = make_agent(agent_spec, seed=seed, preview=base.layout.preview)
    starts = []

    def record(o: np.ndarray, step: int) -> None:
        d = base.layout.decode(o)
        starts.append((step, np.array(d.q), np.array(d.qd), d.stance))

    record(obs, 0)
    for _ in range(max_ticks):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        if terminated or truncated:
            break
        if info["touchdown"]:
            record(obs, len(starts))
    stones = base.stones
    env.close()
    return starts, stones


def check_payloads(sources: Sequence[str] = PAYLOAD_SOURCES, episodes: int = 10,
                   seed: int = 0, difficulty: str = "medium", grid: int = 5,
                   payload_range: tuple[float, float] = (0.0, 15.0),
                   max_ticks: int = 20000) -> dict[str, Any]:
    """Every verified plan's deficit at the interior payloads (module docstring).

    Args:
        sources: names of :data:`SOURCES`.
        episodes: seeded random episodes per source, >= 1.
        seed: the episodes' master seed (:func:`episode_seeds`).
        difficulty: the random stones' difficulty.
        grid: payloads of the grid, evenly spaced over the declared set, ends included,
            odd (its centre is a payload), >= 3.
        payload_range: the declared payload set (the ends), kg; the episodes' payloads
            are drawn from it.
        max_ticks: an episode's tick limit.

    Returns:
        ``payloads_kg`` (the grid), per source (``by_source``) and over all
        (``overall``): ``step_starts``, ``plans_verified`` (plans the ends verify),
        ``interior_misses`` (of those, plans an interior payload misses),
        ``miss_ends_max_m`` (the largest ends' score of a missed plan),
        ``misses_centre_verified`` (the misses the grid's centre payload verifies too:
        what a third planning model there would not have caught), and over the plans
        every payload lands ``deficit_max_m``, ``deficit_p99_m``,
        ``interior_worse_share`` (deficit > 0); and the settings and wall time.

    Raises:
        ValueError: an unknown source, or out-of-range counts.
    """
    for name in sources:
        if name not in SOURCES:
            raise ValueError(f"unknown source {name!r}; one of {tuple(SOURCES)}")
    episodes = check_int("episodes", episodes, minimum=1)
    grid = check_int("grid", grid, minimum=3)
    if grid % 2 == 0:
        raise ValueError(f"grid must be odd (its centre a payload of the grid), got {grid}")
    payload_range = check_payload_range(payload_range)
    payloads = tuple(float(p) for p in np.linspace(*payload_range, grid))
    backup = GaitLibrary(shipped_library(robust=False), HZDConfig.paper(),
                         RolloutPlanner(payloads=payloads), concurrent=False)
    start = time.perf_counter()
    by_source: dict[str, dict[str, Any]] = {}
    every: list[tuple[np.ndarray, np.ndarray, int]] = []
    totals = 0
    for name in sources:
        spec, filter_on = SOURCES[name]
        deficits, missed, n_starts, centre = [], [], 0, 0
        for s in episode_seeds(seed, episodes):
            starts, stones = _step_starts(spec, filter_on, s, difficulty, payload_range,
                                             max_ticks)
            for step, q, qd, stance in starts:
                if step >= len(stones):
                    continue
                n_starts += 1
                S = model_plan_scores(backup.plan_controllers, backup.simulators, stones,
                                      step, q, qd, stance, backup.planner)
                ends, worst = np.minimum(S[0], S[-1]), S.min(axis=0)
                verified = ends >= 0.0
                lands = verified & (worst >= 0.0)
                deficits.extend((ends - worst)[lands].tolist())
                missed.extend(ends[verified & ~lands].tolist())
                # the same misses had the grid's centre been a third planning model
                centre += int((verified & ~lands & (S[grid // 2] >= 0.0)).sum())
        d, m = np.array(deficits), np.array(missed)
        every.append((d, m, centre))
        by_source[name] = _summary(d, m, centre, n_starts)
        totals += n_starts
    overall = _summary(np.concatenate([d for d, _, _ in every]),
                       np.concatenate([m for _, m, _ in every]),
                       sum(c for _, _, c in every), totals)
    return {"payloads_kg": list(payloads), "episodes": episodes, "seed": seed,
            "difficulty": difficulty, "by_source": by_source, "overall": overall,
            "wall_s": time.perf_counter() - start}


def _summary(d: np.ndarray, m: np.ndarray, centre: int, step_starts: int
             ) -> dict[str, Any]:
    """One row of the report.

    Args:
        d: the deficits of the plans every payload lands, m.
        m: the ends' scores of the plans an interior payload misses, m.
        centre: of those, the plans the grid's centre payload verifies too.
        step_starts: the step starts checked.
    """
    return {"step_starts": step_starts, "plans_verified": int(d.size + m.size),
            "interior_misses": int(m.size), "misses_centre_verified": centre,
            "miss_ends_max_m": float(m.max()) if m.size else None,
            "deficit_max_m": float(d.max()) if d.size else None,
            "deficit_p99_m": float(np.quantile(d, 0.99)) if d.size else None,
            "interior_worse_share": float((d > 0.0).mean()) if d.size else None}
