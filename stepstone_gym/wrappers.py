"""Wrappers of the environment that any user stacks: action repeat (and video frame skip).

:class:`ActionRepeat` holds each action for several 1 kHz ticks and sums what the ticks
report, so that no landing, cost or filter intervention is lost; the training stack
(:mod:`agents.training.wrappers`) and videos of the environment (a frame per step) use
it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

__all__ = ["SUMMED_INFO", "ActionRepeat"]

# Per-tick info entries that ActionRepeat adds up over the repeated ticks.
SUMMED_INFO = ("cost", "reward_forward", "reward_landing", "reward_alive", "reward_torque",
               "reward_constraint")


class ActionRepeat(gymnasium.Wrapper):
    """Apply each action for ``repeat`` ticks: the policy runs at 1 kHz / repeat.

    Rewards and the per-tick entries of :data:`SUMMED_INFO` (``cost`` included, and
    each ``cost_breakdown`` entry) are summed over the ticks; the repetition stops at
    the first termination or truncation. The returned info is the last tick's with:

    * the sums above;
    * ``ticks``: the number of ticks applied (<= repeat);
    * ``touchdowns``: one ``{"step_index", "landing_position", "landing_margin"}``
      dict per touchdown among the ticks, and ``touchdown`` / ``landing_position`` /
      ``landing_margin`` of the last one, so that no landing event is lost;
    * ``filter_interventions``: ticks where the safety filter changed the action
      (only when the stack has a filter, i.e. the ticks' info has ``"filter"``).

    ``metadata["render_fps"]`` is the environment's divided by ``repeat``: one frame per
    step, so ``gymnasium.wrappers.RecordVideo(ActionRepeat(env, 20), ...)`` writes a
    real-time 50 fps video of the 1 kHz environment (a frame skip of 20 ticks).

    Args:
        env: the environment (1 kHz ticks).
        repeat: ticks per action, >= 1.
    """

    def __init__(self, env: gymnasium.Env, repeat: int) -> None:
        if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ValueError(f"repeat must be a positive integer, got {repeat!r}")
        super().__init__(env)
        self.repeat = int(repeat)
        fps = env.metadata.get("render_fps")
        self.metadata = dict(env.metadata, render_fps=None if fps is None else fps / repeat)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for up to ``repeat`` ticks (see the class docstring)."""
        total = 0.0
        sums = {}
        breakdown: dict[str, float] = {}
        touchdowns = []
        interventions = 0
        ticks = 0
        while ticks < self.repeat:
            obs, reward, terminated, truncated, info = self.env.step(action)
            ticks += 1
            total += float(reward)
            for key in SUMMED_INFO:
                if key in info:
                    sums[key] = sums.get(key, 0.0) + float(info[key])
            for key, value in info.get("cost_breakdown", {}).items():
                breakdown[key] = breakdown.get(key, 0.0) + float(value)
            if info.get("touchdown"):
                touchdowns.append({key: info[key] for key in
                                   ("step_index", "landing_position", "landing_margin")})
            if "filter" in info:
                interventions += bool(info["filter"]["intervened"])
            if terminated or truncated:
                break
        info = dict(info, **sums, ticks=ticks, touchdowns=touchdowns)
        if breakdown:
            info["cost_breakdown"] = breakdown
        if touchdowns:
            info.update(touchdown=True, landing_position=touchdowns[-1]["landing_position"],
                        landing_margin=touchdowns[-1]["landing_margin"])
        if "filter" in info:
            info["filter_interventions"] = interventions
        return obs, total, terminated, truncated, info
