"""The one factory of the environment stacks that agents run in.

Experiments (``walk``, ``reproduce``, ``sweep``, ``evaluate``, ``render``), the
benchmarks and the training stack all build their ``RabbitStones-v1`` here: the
registered environment with a time limit in simulated seconds, optionally behind the
safety filter (:class:`safety_filter.filter.wrapper.SafetyFilterWrapper`).
"""

from __future__ import annotations

from typing import Any

import gymnasium

import stepstone_gym
from stepstone_gym.stones import StoneSequence
from stepstone_gym.validation import check_choice, check_number

FEASIBILITY = ("tag", "reject")  # the feasibility settings besides None


def make_env(
    physics: str = "hybrid",
    *,
    stones: StoneSequence | None = None,
    scenario: str = "random",
    difficulty: str = "medium",
    payload_range: tuple[float, float] = (0.0, 15.0),
    payload_kg: float | None = None,
    n_stones: int | None = 10,
    max_seconds: float = 20.0,
    filter_on: bool = False,
    filter_config: Any = None,
    feasibility: str | None = None,
    **env_kwargs: Any,
) -> gymnasium.Env:
    """``RabbitStones-v1`` with a time limit, safety-filtered when ``filter_on``.

    The stack, inside out: the environment, ``TimeLimit``, the feasibility tag
    (:class:`~safety_filter.rabbit.feasibility.FeasibilityTag`), the safety filter.

    Args:
        physics: "hybrid" or "mujoco".
        stones: fixed stone profiles (replace ``scenario`` and ``n_stones``).
        scenario: "random", "paper", "paper-jitter" or "static".
        difficulty: "easy", "medium" or "hard", for "random"
            (:mod:`stepstone_gym.scenarios`).
        payload_range: payload mass range, kg, sampled per episode.
        payload_kg: a fixed payload, kg, instead of ``payload_range``; the reset noise
            then defaults to 0 (an exact experiment, as the paper's).
        n_stones: stones per episode (None: unbounded; "paper" takes at most 10).
        max_seconds: episode time limit, simulated s (``TimeLimit`` truncation).
        filter_on: wrap in :class:`~safety_filter.filter.wrapper.SafetyFilterWrapper`.
        filter_config: the filter's ``FilterConfig`` (None: its defaults).
        feasibility: None (no tag), "tag" (``info["feasible"]``) or "reject" (the tag,
            and infeasible draws are redrawn).
        **env_kwargs: further environment arguments.
    """
    max_seconds = check_number("max_seconds", max_seconds, minimum=0.0, strict=True)
    if feasibility is not None:
        check_choice("feasibility", feasibility, FEASIBILITY)
    if payload_kg is not None:
        payload_kg = check_number("payload_kg", payload_kg, minimum=0.0)
        payload_range = (payload_kg, payload_kg)
        env_kwargs.setdefault("reset_noise_scale", 0.0)
    control_dt = env_kwargs.get("control_dt", 1e-3)
    if stones is not None:
        env_kwargs["stones"] = stones
    else:
        env_kwargs.update(scenario=scenario, difficulty=difficulty, n_stones=n_stones)
    env = gymnasium.make(stepstone_gym.ENV_ID, physics=physics,
                         payload_range=tuple(payload_range),
                         max_episode_steps=max(1, int(round(max_seconds / control_dt))),
                         **env_kwargs)
    if feasibility is not None:
        from safety_filter.rabbit.feasibility import FeasibilityTag

        env = FeasibilityTag(env, reject_infeasible=feasibility == "reject")
    if filter_on:
        from safety_filter.filter.wrapper import SafetyFilterWrapper

        env = SafetyFilterWrapper(env, config=filter_config)
    return env
