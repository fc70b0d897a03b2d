"""``train_ticks_per_s``: ticks simulated per wall second while training (make bench).

A short PPO run of the residual policy through the safety filter (the per-env stack:
``DummyVecEnv`` / ``SubprocVecEnv`` of filtered environments; the batched vector env
has no filter). The rate is the run's ticks over its wall time, PPO updates included,
from the run's ``progress.csv``, leaving out the first rollout (the workers' start).
"""

from __future__ import annotations

import tempfile
from typing import Any

from agents.training.config import TrainConfig
from agents.training.run import RunDir, read_rows


def measure_train_speed(base: str = "hzd", n_envs: int = 1, rollouts: int = 3,
                        n_steps: int = 256, filter_on: bool = True) -> dict[str, Any]:
    """Train ``rollouts`` PPO rollouts of ``n_steps`` per env and time them.

    Returns:
        ``train_ticks_per_s`` and the run's settings and counts.
    """
    config = TrainConfig(algo="ppo", mode="residual", base=base, filter_on=filter_on,
                         n_envs=n_envs, n_steps=n_steps, steps=rollouts * n_steps * n_envs,
                         checkpoint_every=10**9, eval_every=0, seed=0)
    from agents.training.sb3 import train

    with tempfile.TemporaryDirectory() as out:
        train(out, config)
        rows = read_rows(RunDir(out).progress_csv)
    timed = rows[1:] if len(rows) > 1 else rows
    ticks = rows[-1]["ticks"] - (rows[0]["ticks"] if len(rows) > 1 else 0.0)
    wall = sum(r["wall_s"] for r in timed)
    return {"train_ticks_per_s": ticks / wall, "train_ticks": ticks, "train_wall_s": wall,
            "train_base": base, "train_envs": n_envs, "train_filter_on": filter_on}
