"""Training with stable-baselines3 on the stack of :mod:`agents.training.wrappers`.

torch and stable-baselines3 are optional (the ``rl`` extra): they are imported inside
:func:`make_training_env` and :func:`train` only. Both set torch to one intra-op thread
(:func:`~agents.training.run.limit_torch_threads`: several times faster for these small
networks; ``OMP_NUM_THREADS`` overrides it), so a user's own
``PPO("MlpPolicy", make_training_env(config)).learn(...)`` trains at full speed too.

A run lives in one folder (:mod:`agents.training.run`): it checkpoints every
``checkpoint_every`` policy steps and ``train(..., resume=True)`` continues from the
newest checkpoint under the same configuration.

The safety filter runs per environment (one :class:`SafetyFilterWrapper` per env: one
compiled call a tick for its two QPs, and its backup's planning at every step start,
which is most of a filtered tick's time), so filtered training vectorizes over processes
(``n_envs`` > 1: ``SubprocVecEnv``), not over the batched hybrid vector env of
:mod:`stepstone_gym.envs.vector`: its filter twin
(:class:`~safety_filter.filter.vector.SafetyFilterVectorWrapper`) runs one such filter per
robot in the same process, which saves nothing on the planning.
"""

from __future__ import annotations

import contextlib
import json
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium

import stepstone_gym
from agents.envs import make_env
from agents.training.base import make_base
from agents.training.config import TrainConfig
from agents.training.run import (
    TOTALS,
    Checkpoint,
    RunDir,
    TrainingInterrupted,
    limit_torch_threads,
)
from agents.training.wrappers import ActionRepeat, Residual


def make_training_env(config: TrainConfig, filter_on: bool | None = None,
                      seed: int | None = None, filter_config: Any = None) -> gymnasium.Env:
    """The training stack of :mod:`agents.training.wrappers`, Monitor outermost.

    Also sets torch's threads for training (:func:`~agents.training.run.limit_torch_threads`):
    a model built on this environment by the caller trains at full speed.

    Args:
        config: the run's configuration (environment, mode, base, repeat).
        filter_on: put the safety filter right around the environment (None: the
            configuration's ``filter_on``).
        seed: if given, the first reset uses it (later resets continue its stream).
        filter_config: the filter's ``FilterConfig`` (None: the configuration's,
            :meth:`TrainConfig.filter_config`).
    """
    from stable_baselines3.common.monitor import Monitor

    limit_torch_threads()
    env = make_env(config.physics, scenario=config.scenario, difficulty=config.difficulty,
                   payload_range=config.payload_range, n_stones=config.n_stones,
                   max_seconds=config.max_seconds,
                   filter_on=config.filter_on if filter_on is None else filter_on,
                   filter_config=filter_config or config.filter_config(),
                   preview=config.preview)
    if config.mode == "residual":
        env = Residual(env, config.residual_scale,
                       partial(make_base, config.base, config.hzd, config.preview))
    env = Monitor(ActionRepeat(env, config.repeat))
    if seed is not None:
        env.reset(seed=seed)
    return env


def train(out_dir: str | Path, config: TrainConfig | None = None, *, resume: bool = False,
          progress: bool = False, **fields: Any) -> Path:
    """Train a policy with stable-baselines3 in the run folder ``out_dir``.

    Writes the run's folder (:mod:`agents.training.run`): ``config.json``,
    checkpoints, ``progress.csv`` / ``progress.log`` (one row per rollout),
    ``eval.csv`` (every ``eval_every`` steps), TensorBoard logs, and at the end
    ``OUT/{algo}_{mode}.zip`` with its JSON sidecar (the :class:`TrainConfig`, wall
    time, steps done, versions), which :func:`~agents.training.loading.load_agent`
    reads as ``"ppo:OUT/ppo_residual.zip"``. torch runs on one intra-op thread
    (:func:`~agents.training.run.limit_torch_threads`).

    Args:
        out_dir: the run's folder.
        config: the run's configuration (or give its fields as keywords).
        resume: continue the run of ``out_dir`` from its newest checkpoint (a folder
            without a checkpoint starts from scratch). Only ``steps`` may differ from
            the saved configuration.
        progress: show SB3's progress bar.
        **fields: :class:`TrainConfig` fields, when ``config`` is None.

    Returns:
        The path of the saved model (``.zip``).

    Raises:
        ValueError: ``out_dir`` holds a run and ``resume`` is false, or it holds a run
            of another configuration.
        TrainingInterrupted: Ctrl-C; the run's checkpoints stay, ``resume`` continues
            from the newest.
    """
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if config is None:
        config = TrainConfig(**fields)
    elif fields:
        raise ValueError(f"give a TrainConfig or its fields, not both: {sorted(fields)}")
    limit_torch_threads()
    run = RunDir(out_dir)
    checkpoint = _resume_point(run, config, resume)
    run.write_config(config)
    algo = PPO if config.algo == "ppo" else SAC
    vec_cls = SubprocVecEnv if config.n_envs > 1 else DummyVecEnv
    vec_env = vec_cls([partial(make_training_env, config) for _ in range(config.n_envs)])
    model = None
    try:
        if checkpoint is None:
            run.rewind(0)
            totals = dict.fromkeys(TOTALS, 0.0)
            vec_env.seed(config.seed)
            model = _new_model(algo, config, vec_env, run)
        else:
            run.rewind(checkpoint.state["steps"])
            totals = {key: float(checkpoint.state[key]) for key in TOTALS}
            model = algo.load(checkpoint.model, env=vec_env, device="cpu")
            # Loading reseeds everything with the run's seed: reseed with the step count
            # for fresh episodes and draws (not the first segment's again).
            model.set_random_seed(config.seed + int(totals["steps"]))
            if checkpoint.replay_buffer.is_file():
                model.load_replay_buffer(checkpoint.replay_buffer)
        callbacks = _callbacks(run, config, totals)
        remaining = config.steps - model.num_timesteps
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                        tb_log_name=f"{config.algo}_{config.mode}", progress_bar=progress,
                        reset_num_timesteps=checkpoint is None)
    except KeyboardInterrupt:
        steps = 0 if model is None else int(model.num_timesteps)
        raise TrainingInterrupted(run.root, steps, run.newest_checkpoint()) from None
    finally:
        with contextlib.suppress(EOFError, BrokenPipeError):  # workers hit by the same ^C
            vec_env.close()
    return _save_policy(run, config, model, totals)


def _callbacks(run: RunDir, config: TrainConfig, totals: dict[str, float]) -> list[Any]:
    """The run's SB3 callbacks: progress, evaluation (if ``eval_every``), checkpoints."""
    from agents.training.callbacks import Checkpoints, Evaluation, Progress

    watch = Progress(run, config, totals)
    callbacks = [watch, Checkpoints(run, config, watch)]
    if config.eval_every:
        callbacks.insert(1, Evaluation(run, config, watch,
                                       partial(make_training_env, config, True)))
    return callbacks


def _save_policy(run: RunDir, config: TrainConfig, model: Any,
                 totals: dict[str, float]) -> Path:
    """Save the trained model as ``OUT/{algo}_{mode}.zip`` with its JSON sidecar.

    Returns:
        The path of the saved model.
    """
    import stable_baselines3
    import torch

    path = run.root / f"{config.algo}_{config.mode}.zip"
    model.save(path)
    meta = dict(config.to_dict(), wall_s=totals["wall_s"], ticks=totals["ticks"],
                episodes=totals["episodes"], policy_steps_done=int(model.num_timesteps),
                versions={"stable_baselines3": stable_baselines3.__version__,
                          "torch": torch.__version__, "stepstone_gym": stepstone_gym.__version__})
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return path


def _resume_point(run: RunDir, config: TrainConfig, resume: bool) -> Checkpoint | None:
    """The checkpoint to continue from (None: start anew), after checking the folder.

    Raises:
        ValueError: a run is there and ``resume`` is false, or its configuration
            differs from ``config`` in more than ``steps``.
    """
    saved = run.saved_config()
    if saved is None:
        return None
    if not resume:
        raise ValueError(f"{run.root} already holds a training run: resume it (--resume) "
                         "or choose another folder")
    changed = saved.changed(config)
    if changed:
        diffs = ", ".join(f"{name}: saved {getattr(saved, name)!r}, given "
                          f"{getattr(config, name)!r}" for name in changed)
        raise ValueError(f"cannot resume {run.root} with another configuration ({diffs})")
    return run.newest_checkpoint()


def _new_model(algo: type, config: TrainConfig, vec_env: Any, run: RunDir) -> Any:
    """A fresh PPO or SAC model of the configuration on ``vec_env``."""
    common = {"learning_rate": config.learning_rate, "gamma": config.gamma,
              "seed": config.seed, "tensorboard_log": str(run.tensorboard), "verbose": 0,
              "policy_kwargs": config.policy_kwargs(), "device": "cpu"}
    if config.algo == "ppo":
        rollout = config.n_steps * config.n_envs
        return algo("MlpPolicy", vec_env, n_steps=config.n_steps,
                    batch_size=min(256, rollout), n_epochs=10, **common)
    return algo("MlpPolicy", vec_env, learning_starts=min(1000, config.steps // 4),
                buffer_size=min(200_000, config.steps), **common)
