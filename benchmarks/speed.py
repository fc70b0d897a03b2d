"""Throughput of ``RabbitStones-v1`` (bare, filtered, batched) and of Walker2d-v5, measured alike.

Both functions run uniformly random actions (a seeded NumPy generator, drawn in
batches so that sampling stays out of the figure) through ``gymnasium.make`` with the
environment checker off, reset whenever an episode ends, and time the whole loop
(steps and resets) with ``time.perf_counter``; ``step_only_*`` counts the time inside
``step`` alone. Simulated time is the
number of steps times the environment's ``dt`` (1 ms for RabbitStones, 8 ms for
Walker2d-v5: 4 physics steps of 2 ms), so a benchmark run in one process can compare
``env_vs_walker2d = ours["sim_s_per_wall_s"] / walker["sim_s_per_wall_s"]``.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium
import numpy as np

import stepstone_gym
from safety_filter.filter.vector import SafetyFilterVectorWrapper
from safety_filter.filter.wrapper import FilterConfig, SafetyFilterWrapper

_ACTION_BATCH = 4096  # random actions drawn at once, so that sampling costs ~nothing


def _run(env: gymnasium.Env, seconds: float, seed: int) -> dict[str, float]:
    """Step ``env`` with uniformly random actions for about ``seconds`` of wall time."""
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds}")
    space = env.action_space
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps = episodes = 0
    step_time = 0.0
    start = time.perf_counter()
    end = start + seconds
    clock = start
    while clock < end:
        actions = rng.uniform(space.low, space.high, (_ACTION_BATCH, *space.shape))
        for action in actions.astype(space.dtype):
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            clock = time.perf_counter()
            step_time += clock - t0
            steps += 1
            if terminated or truncated:
                env.reset()
                episodes += 1
                clock = time.perf_counter()
            if clock >= end:
                break
    wall = clock - start
    return {"steps": steps, "episodes": episodes, "wall_s": wall,
            "steps_per_s": steps / wall, "step_only_steps_per_s": steps / step_time}


def measure_env_speed(physics: str = "mujoco", seconds: float = 2.0, seed: int = 0,
                      **kwargs: Any) -> dict[str, Any]:
    """Control ticks per second of ``RabbitStones-v1`` under random actions.

    Args:
        physics: "mujoco" or "hybrid".
        seconds: wall time to run, s.
        seed: seeds the environment and the action sampler.
        **kwargs: further environment arguments.

    Returns:
        ``physics``, ``ticks``, ``episodes``, ``wall_s``, ``ticks_per_s`` (resets
        included), ``step_only_ticks_per_s`` (time inside ``step`` only), ``dt`` (s)
        and ``sim_s_per_wall_s`` (simulated seconds per wall second).
    """
    env = gymnasium.make(stepstone_gym.ENV_ID, physics=physics, disable_env_checker=True,
                         **kwargs)
    try:
        res = _run(env, seconds, seed)
        dt = env.unwrapped.control_dt
    finally:
        env.close()
    return {
        "physics": physics, "ticks": res["steps"], "episodes": res["episodes"],
        "wall_s": res["wall_s"], "ticks_per_s": res["steps_per_s"],
        "step_only_ticks_per_s": res["step_only_steps_per_s"], "dt": dt,
        "sim_s_per_wall_s": res["steps_per_s"] * dt,
    }


def measure_vector_env_speed(num_envs: int, seconds: float = 2.0, seed: int = 0,
                             autoreset_mode: str = "SameStep", filtered: bool = False,
                             warmup_steps: int = 0, **kwargs: Any) -> dict[str, Any]:
    """Robot ticks per second of the batched hybrid ``RabbitStones-v1`` under random actions.

    ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``; uniformly random
    actions for every robot, drawn in batches as in :func:`measure_env_speed`. A tick is
    one robot advanced by one control period: with ``"SameStep"`` autoreset every robot
    ticks every step (ended ones are reset inside it), with ``"NextStep"`` a robot whose
    episode ended spends the next step on its reset, which is not a tick.

    Args:
        num_envs: robots in the batch.
        seconds: wall time to run, s.
        seed: seeds the robots (seed, seed + 1, ...) and the action sampler.
        autoreset_mode: a Gymnasium ``AutoresetMode`` value.
        filtered: every robot's actions through its safety filter
            (:class:`~safety_filter.filter.vector.SafetyFilterVectorWrapper`, defaults).
        warmup_steps: batched steps run before the clock starts (the filters' first
            plans, which every robot makes at once at the first step, outside the figure).
        **kwargs: further environment arguments.

    Returns:
        ``num_envs``, ``autoreset_mode``, ``steps`` (batched calls), ``ticks``,
        ``episodes``, ``wall_s``, ``ticks_per_s`` (resets included) and
        ``sim_s_per_wall_s``.
    """
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds}")
    env = gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=num_envs,
                             vectorization_mode="vector_entry_point", physics="hybrid",
                             autoreset_mode=autoreset_mode, **kwargs)
    if filtered:
        env = SafetyFilterVectorWrapper(env)
    next_step = env.metadata["autoreset_mode"].value == "NextStep"
    rng = np.random.default_rng(seed)
    try:
        env.reset(seed=seed)
        for _ in range(warmup_steps):
            env.step(rng.uniform(-1.0, 1.0, (num_envs, 4)).astype(np.float32))
        ended = np.zeros(num_envs, bool)
        steps = ticks = episodes = 0
        start = time.perf_counter()
        end = start + seconds
        clock = start
        while clock < end:
            batch = rng.uniform(-1.0, 1.0, (_ACTION_BATCH // num_envs + 1, num_envs, 4))
            for actions in batch.astype(np.float32):
                _, _, terminated, truncated, _ = env.step(actions)
                steps += 1
                ticks += num_envs - int(ended.sum()) if next_step else num_envs
                ended = terminated | truncated
                episodes += int(ended.sum())
                clock = time.perf_counter()
                if clock >= end:
                    break
        dt = env.unwrapped.control_dt
    finally:
        env.close()
    wall = clock - start
    return {"num_envs": num_envs, "autoreset_mode": autoreset_mode, "steps": steps,
            "ticks": ticks, "episodes": episodes, "wall_s": wall, "ticks_per_s": ticks / wall,
            "sim_s_per_wall_s": ticks / wall * dt}


def measure_walker2d_speed(seconds: float = 2.0, seed: int = 0) -> dict[str, Any]:
    """Steps per second of Gymnasium's Walker2d-v5 under random actions.

    Returns:
        ``steps``, ``episodes``, ``wall_s``, ``steps_per_s`` (resets included),
        ``step_only_steps_per_s``, ``dt`` (s) and ``sim_s_per_wall_s``.
    """
    env = gymnasium.make("Walker2d-v5", disable_env_checker=True)
    try:
        res = _run(env, seconds, seed)
        dt = env.unwrapped.dt
    finally:
        env.close()
    return {**res, "dt": dt, "sim_s_per_wall_s": res["steps_per_s"] * dt}


def measure_filtered_speed(seconds: float = 5.0, physics: str = "hybrid", seed: int = 0,
                           config: FilterConfig | None = None,
                           **kwargs: Any) -> dict[str, Any]:
    """Ticks per second of the filtered ``RabbitStones-v1`` under random desired actions.

    Uniformly random actions in [-1, 1] run through :class:`SafetyFilterWrapper` (the
    default filter, or ``config``), in the loop of :func:`measure_env_speed` (resets
    included in the rate). The keys are prefixed so that they can join other
    benchmark figures in one dictionary.

    Args:
        seconds: wall time to run, s.
        physics: "mujoco" or "hybrid".
        seed: seeds the environment and the action sampler.
        config: the filter's settings (default: ``FilterConfig()``).
        **kwargs: further environment arguments.

    Returns:
        ``filtered_env_ticks_per_s`` (resets included), ``filter_share_of_tick`` (time in
        the filter / time in the wrapper's ``step``, which includes it),
        ``filter_us_per_tick``, ``filter_planning_us_per_tick`` (of it, the backup's
        planning at step starts) and ``filtered_step_us_per_tick`` (microseconds),
        ``filtered_ticks``, ``filtered_episodes`` and ``filtered_physics``.
    """
    env = SafetyFilterWrapper(gymnasium.make(stepstone_gym.ENV_ID, physics=physics,
                                             disable_env_checker=True, **kwargs), config)
    library = env.filter.library
    plan = library.start_step
    planning = [0.0]

    def timed_plan(*args, **kw):
        t0 = time.perf_counter()
        out = plan(*args, **kw)
        planning[0] += time.perf_counter() - t0
        return out

    library.start_step = timed_plan  # instance attribute: this filter only
    try:
        res = _run(env, seconds, seed)
    finally:
        env.close()
    steps = res["steps"]
    step_s = steps / res["step_only_steps_per_s"]
    return {
        "filtered_env_ticks_per_s": res["steps_per_s"],
        "filter_share_of_tick": env.filter_time_s / step_s,
        "filter_us_per_tick": 1e6 * env.filter_time_s / steps,
        "filter_planning_us_per_tick": 1e6 * planning[0] / steps,
        "filtered_step_us_per_tick": 1e6 * step_s / steps,
        "filtered_ticks": steps,
        "filtered_episodes": res["episodes"],
        "filtered_physics": physics,
    }
