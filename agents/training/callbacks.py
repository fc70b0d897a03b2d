"""stable-baselines3 callbacks of a training run: progress, evaluation, checkpoints.

Imported by :func:`agents.training.sb3.train` only (stable-baselines3 is the optional
``rl`` extra). Every figure is logged three ways: a row of the run's CSV tables
(:mod:`agents.training.run`), a line of ``progress.log`` and a TensorBoard scalar.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.training.config import TrainConfig
from agents.training.run import EVAL_COLUMNS, PROGRESS_COLUMNS, RunDir, append_row

#: Reset seeds of the evaluation episodes: EVAL_SEED + j. The training environments are
#: seeded once (seed + i) and draw every later episode from that stream, so these
#: explicitly seeded episodes are held out of training.
EVAL_SEED = 1_000_000


def _episode_means(success: list[bool], interventions: int, ticks: int, rewards: list[float],
                   stones: list[int], filter_on: bool) -> dict[str, float]:
    """The per-episode means of a table row (NaN where nothing was measured)."""
    def mean(values: list) -> float:
        return float(np.mean(values)) if values else float("nan")
    return {"success_rate": mean(success),
            "intervention_rate": interventions / ticks if filter_on and ticks else float("nan"),
            "mean_reward": mean(rewards), "mean_stones": mean(stones)}


class Progress(BaseCallback):
    """Counts ticks, episodes and filter interventions; one log row per rollout.

    A row is written every ``n_steps * n_envs`` policy steps (a PPO rollout; the same
    period for SAC) and at the end of training. ``totals`` (cumulative steps, ticks,
    episodes, wall s) carry over a resumed run.

    Args:
        run: the run's folder.
        config: the run's configuration.
        totals: the counts of :data:`~agents.training.run.TOTALS` so far.
    """

    def __init__(self, run: RunDir, config: TrainConfig, totals: dict[str, float]) -> None:
        super().__init__()
        self.run = run
        self.config = config
        self.totals = totals
        self.period = config.n_steps * config.n_envs
        self._clear()

    def _clear(self) -> None:
        self._ticks = self._interventions = 0
        self._success: list[bool] = []
        self._rewards: list[float] = []
        self._stones: list[int] = []
        self._since = time.perf_counter()
        self._row_steps = self.totals["steps"]

    def _on_training_start(self) -> None:
        self._clear()

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            self._ticks += info["ticks"]
            self._interventions += info.get("filter_interventions", 0)
            if "episode" in info:  # Monitor: the episode ended on this step
                self._success.append(bool(info["success"]))
                self._rewards.append(float(info["episode"]["r"]))
                self._stones.append(int(info["step_index"]))
        self.totals["ticks"] += sum(info["ticks"] for info in self.locals["infos"])
        self.totals["steps"] = self.num_timesteps
        if self.num_timesteps - self._row_steps >= self.period:
            self.write_row()
        return True

    def _on_training_end(self) -> None:
        self.flush()

    def flush(self) -> None:
        """Write a row for the steps since the last one, if any."""
        if self.num_timesteps > self._row_steps:
            self.write_row()

    def pause(self, seconds: float) -> None:
        """Leave ``seconds`` of other work (evaluations, saving) out of ``ticks_per_s``."""
        self._since += seconds

    def write_row(self) -> None:
        """Log the counts since the last row (CSV, progress.log, TensorBoard)."""
        wall = time.perf_counter() - self._since
        self.totals["episodes"] += len(self._success)
        self.totals["wall_s"] += wall
        row = {"steps": self.num_timesteps, "ticks": self.totals["ticks"],
               "episodes": self.totals["episodes"], "wall_s": wall,
               "ticks_per_s": self._ticks / wall if wall > 0 else float("nan"),
               **_episode_means(self._success, self._interventions, self._ticks,
                                self._rewards, self._stones, self.config.filter_on)}
        append_row(self.run.progress_csv, PROGRESS_COLUMNS, row)
        with self.run.progress_log.open("a") as f:
            f.write(" ".join(f"{key}={row[key]:.6g}" for key in PROGRESS_COLUMNS) + "\n")
        for key in PROGRESS_COLUMNS[3:]:
            self.logger.record(f"progress/{key}", row[key])
        self._clear()


class _Periodic(BaseCallback):
    """Calls :meth:`fire` whenever the step count passes the next multiple of ``every``.

    The first firing is the first multiple past the steps at the start of training, so
    a resumed run keeps the original schedule.

    Args:
        run: the run's folder.
        config: the run's configuration.
        progress: the run's :class:`Progress`.
        every: policy steps between firings.
    """

    def __init__(self, run: RunDir, config: TrainConfig, progress: Progress,
                 every: int) -> None:
        super().__init__()
        self.run = run
        self.config = config
        self.progress = progress
        self.every = every
        self._next = 0

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self.fire()
            self._next += self.every
        return True

    def fire(self) -> None:
        """The periodic work."""
        raise NotImplementedError


class Evaluation(_Periodic):
    """Every ``config.eval_every`` policy steps: the deterministic policy, filter on.

    Runs ``config.eval_episodes`` episodes reset with seeds :data:`EVAL_SEED` + j (the
    same episodes at every evaluation) on the training stack with the safety filter,
    and logs success rate, interventions per tick, return and stones reached.

    Args:
        run: the run's folder.
        config: the run's configuration.
        progress: the run's :class:`Progress` (its tick count dates the rows).
        make_env: the evaluation environment (the training stack, filter on).
    """

    def __init__(self, run: RunDir, config: TrainConfig, progress: Progress,
                 make_env: Callable[[], gymnasium.Env]) -> None:
        super().__init__(run, config, progress, config.eval_every)
        self.make_env = make_env
        self.env: gymnasium.Env | None = None

    def fire(self) -> None:
        """Evaluate (the schedule's work)."""
        self.evaluate()

    def _on_training_end(self) -> None:
        if self.env is not None:
            self.env.close()

    def evaluate(self) -> dict[str, float]:
        """Run the evaluation episodes and log their row."""
        start = time.perf_counter()
        if self.env is None:
            self.env = self.make_env()
        stats = evaluate_policy(self.model, self.env, self.config.eval_episodes,
                                filter_on=True)
        self.progress.pause(time.perf_counter() - start)
        row = {"steps": self.num_timesteps, "ticks": self.progress.totals["ticks"], **stats}
        append_row(self.run.eval_csv, EVAL_COLUMNS, row)
        for key in EVAL_COLUMNS[2:]:
            self.logger.record(f"eval/{key}", row[key])
        return row


def evaluate_policy(model: Any, env: gymnasium.Env, episodes: int,
                    filter_on: bool) -> dict[str, float]:
    """Run ``episodes`` deterministic episodes (reset seeds :data:`EVAL_SEED` + j).

    Args:
        model: anything with SB3's ``predict(obs, deterministic=True)``.
        env: the training stack (its steps report ``ticks``, ``success`` and, filtered,
            ``filter_interventions``).
        episodes: number of episodes.
        filter_on: whether ``env`` has the safety filter (else no intervention rate).

    Returns:
        ``episodes`` and the means of :data:`~agents.training.run.EVAL_COLUMNS`.
    """
    success, rewards, stones = [], [], []
    ticks = interventions = 0
    for j in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + j)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            ticks += info["ticks"]
            interventions += info.get("filter_interventions", 0)
            done = terminated or truncated
        success.append(bool(info["success"]))
        rewards.append(total)
        stones.append(int(info["step_index"]))
    return {"episodes": episodes,
            **_episode_means(success, interventions, ticks, rewards, stones, filter_on)}


class Checkpoints(_Periodic):
    """A checkpoint every ``config.checkpoint_every`` policy steps and at the end.

    Args:
        run: the run's folder.
        config: the run's configuration.
        progress: the run's :class:`Progress` (its counts go into the checkpoint).
    """

    def __init__(self, run: RunDir, config: TrainConfig, progress: Progress) -> None:
        super().__init__(run, config, progress, config.checkpoint_every)
        self._saved = -1

    def fire(self) -> None:
        """Save (the schedule's work)."""
        self.save()

    def _on_training_end(self) -> None:
        if self._saved != self.num_timesteps:
            self.save()

    def save(self) -> None:
        """Checkpoint now (the progress row first, so the tables match the counts)."""
        self.progress.flush()
        start = time.perf_counter()
        self.run.save_checkpoint(self.model, self.progress.totals)
        self.progress.pause(time.perf_counter() - start)
        self._saved = self.num_timesteps
