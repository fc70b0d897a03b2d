"""A training run's folder: configuration, checkpoints, progress and evaluation tables.

Layout of ``DIR`` (``stepstone train --out DIR``)::

    DIR/config.json                 the TrainConfig (a resumed run must match it)
    DIR/checkpoints/step_<N>/       model.zip, replay_buffer.pkl (SAC), state.json
    DIR/progress.csv, progress.log  one row / line per rollout (PROGRESS_COLUMNS)
    DIR/eval.csv                    one row per evaluation (EVAL_COLUMNS)
    DIR/tensorboard/                SB3's TensorBoard logs (the same scalars)
    DIR/<algo>_<mode>.zip, .json    the final policy and its sidecar (``ppo:DIR/...``)

A checkpoint is written into a temporary folder and renamed, so a run killed while
saving leaves the previous checkpoint as the newest complete one.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.training.config import TrainConfig
from stepstone_gym.validation import check_int

#: Columns of ``progress.csv``: cumulative policy steps, ticks and episodes, then the
#: rollout's wall time, ticks per wall second, and per-episode means of the episodes
#: that ended in it (success rate, filter interventions per tick, return, stones).
PROGRESS_COLUMNS = ("steps", "ticks", "episodes", "wall_s", "ticks_per_s", "success_rate",
                    "intervention_rate", "mean_reward", "mean_stones")
#: Columns of ``eval.csv``: the step and tick counts at the evaluation, then the means
#: over its held-out episodes.
EVAL_COLUMNS = ("steps", "ticks", "episodes", "success_rate", "intervention_rate",
                "mean_reward", "mean_stones")
#: The cumulative counts a checkpoint stores beside the model.
TOTALS = ("steps", "ticks", "episodes", "wall_s")
#: torch's intra-op threads for training the project's 64x64 MLPs.
TORCH_THREADS = 1


def limit_torch_threads(threads: int = TORCH_THREADS) -> int:
    """Set torch's intra-op threads for training, unless ``OMP_NUM_THREADS`` chose them.

    A 64x64 MLP gains nothing from intra-op threads, and they contend with the
    environments for the cores: a default PPO's ``learn(2000)`` on the registered
    environment took 76-98 s with torch's default 2 threads and 20-24 s with one on a
    loaded 2-core machine (SAC's updates were 20x slower with 2 threads).
    :func:`~agents.training.sb3.train` and
    :func:`~agents.training.sb3.make_training_env` call it, so a model trained through
    the project's API gets one thread by itself; a user's ``OMP_NUM_THREADS`` (which
    torch's default follows) is left as chosen. The environment never imports torch:
    a model built on ``gymnasium.make(...)`` alone keeps torch's default unless this
    is called.

    Args:
        threads: the thread count, >= 1.

    Returns:
        torch's intra-op thread count after the call.

    Raises:
        ValueError: for fewer than one thread.
        ImportError: without torch (the ``rl`` extra).
    """
    import torch

    threads = check_int("threads", threads, minimum=1)
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(threads)
    return torch.get_num_threads()


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by Ctrl-C: the run folder and its newest checkpoint stay.

    Attributes:
        root: the run's folder.
        steps: policy steps done when it stopped.
        checkpoint: the newest checkpoint on disk (None: none yet).
    """

    def __init__(self, root: Path, steps: int, checkpoint: Checkpoint | None) -> None:
        self.root, self.steps, self.checkpoint = root, steps, checkpoint
        super().__init__(root, steps, checkpoint)

    def __str__(self) -> str:
        if self.checkpoint is None:
            return (f"interrupted at {self.steps} policy steps, before the first checkpoint "
                    f"of {self.root} (nothing to resume from)")
        return (f"interrupted at {self.steps} policy steps; {self.root} keeps the checkpoint "
                f"at {int(self.checkpoint.state['steps'])} steps: run the same command with "
                "--resume to continue from it")


@dataclass(frozen=True)
class Checkpoint:
    """One complete checkpoint.

    Attributes:
        path: its folder.
        state: the counts of :data:`TOTALS` at the checkpoint.
    """

    path: Path
    state: dict[str, float]

    @property
    def model(self) -> Path:
        """The SB3 model file."""
        return self.path / "model.zip"

    @property
    def replay_buffer(self) -> Path:
        """The SAC replay buffer file (absent for PPO)."""
        return self.path / "replay_buffer.pkl"


class RunDir:
    """The files of one training run (see the module docstring).

    Args:
        root: the run's folder (created on :meth:`write_config`).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.config_path = self.root / "config.json"
        self.checkpoints = self.root / "checkpoints"
        self.progress_csv = self.root / "progress.csv"
        self.progress_log = self.root / "progress.log"
        self.eval_csv = self.root / "eval.csv"
        self.tensorboard = self.root / "tensorboard"

    def saved_config(self) -> TrainConfig | None:
        """The run's configuration, None for a folder without a run."""
        if not self.config_path.is_file():
            return None
        return TrainConfig.from_dict(json.loads(self.config_path.read_text()))

    def write_config(self, config: TrainConfig) -> None:
        """Write ``config.json`` (creating the folder)."""
        self.root.mkdir(parents=True, exist_ok=True)
        self.config_path.write_text(json.dumps(config.to_dict(), indent=2) + "\n")

    def newest_checkpoint(self) -> Checkpoint | None:
        """The complete checkpoint of the most steps, None when there is none."""
        found = [Checkpoint(p, json.loads((p / "state.json").read_text()))
                 for p in self.checkpoints.glob("step_*") if (p / "state.json").is_file()]
        return max(found, key=lambda c: c.state["steps"], default=None)

    def save_checkpoint(self, model: Any, totals: Mapping[str, float]) -> Checkpoint:
        """Save the model (and SAC's replay buffer) with the counts of :data:`TOTALS`.

        Older checkpoints keep their models but lose their replay buffers (the large
        part: only the newest is ever resumed from).
        """
        steps = int(totals["steps"])
        final = self.checkpoints / f"step_{steps:012d}"
        partial = final.with_name(final.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        model.save(partial / "model.zip")
        if hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(partial / "replay_buffer.pkl")
        state = {key: totals[key] for key in TOTALS}
        (partial / "state.json").write_text(json.dumps(state, indent=2) + "\n")
        shutil.rmtree(final, ignore_errors=True)
        os.replace(partial, final)
        for old in self.checkpoints.glob("step_*/replay_buffer.pkl"):
            if old.parent != final:
                old.unlink()
        return Checkpoint(final, state)

    def rewind(self, steps: float) -> None:
        """Drop the table rows logged after ``steps`` (a resume repeats them)."""
        for path, columns in ((self.progress_csv, PROGRESS_COLUMNS),
                              (self.eval_csv, EVAL_COLUMNS)):
            rows = [r for r in read_rows(path) if r["steps"] <= steps]
            if path.is_file():
                path.unlink()
            for row in rows:
                append_row(path, columns, row)
        if self.progress_log.is_file():
            lines = [line for line in self.progress_log.read_text().splitlines()
                     if int(line.split()[0].partition("=")[2]) <= steps]
            self.progress_log.write_text("".join(line + "\n" for line in lines))


def append_row(path: Path, columns: Sequence[str], row: Mapping[str, float]) -> None:
    """Append one row to a CSV table, writing the header to a new file."""
    new = not path.is_file()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns))
        if new:
            writer.writeheader()
        # %.12g: counts read back as integers, rates with 12 digits.
        writer.writerow({c: f"{float(row[c]):.12g}" for c in columns})


def read_rows(path: Path) -> list[dict[str, float]]:
    """The rows of a CSV table of numbers (empty when the file does not exist)."""
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return [{k: float(v) if v not in ("", None) else math.nan for k, v in row.items()}
                for row in csv.DictReader(f)]
