"""Training with stable-baselines3 on the stack of :mod:`agents.training.wrappers`.

torch and stable-baselines3 are optional (the ``rl`` extra): they are imported inside
:func:`make_training_env` and :func:`train` only.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import stepstone_gym
from agents.envs import make_env
from agents.hzd import HZDAgent
from agents.training.config import MODES, TrainConfig
from agents.training.wrappers import ActionRepeat, ResidualHZD
from stepstone_gym.observation import DEFAULT_PREVIEW


def make_training_env(
    mode: str,
    filter_on: bool,
    physics: str = "hybrid",
    scenario: str = "random",
    repeat: int = 10,
    payload_range: tuple[float, float] = (0.0, 15.0),
    seed: int | None = None,
    residual_scale: float = 0.1,
    hzd: str = "robust",
    n_stones: int | None = None,
    max_seconds: float = 10.0,
    filter_config: Any = None,
    preview: int = DEFAULT_PREVIEW,
) -> gymnasium.Env:
    """The training stack of the module docstring, Monitor outermost.

    Args:
        mode: "residual" or "direct".
        filter_on: put the safety filter right around the environment.
        physics: "hybrid" or "mujoco".
        scenario: "random", "paper" or "static".
        repeat: ticks per policy step.
        payload_range: payload mass range, kg.
        seed: if given, the first reset uses it (later resets continue its stream).
        residual_scale: largest residual, normalized torque.
        hzd: the residual's HZD agent, "robust" or "nominal".
        n_stones: stones per episode (None: unbounded).
        max_seconds: episode time limit, simulated s.
        filter_config: the filter's ``FilterConfig`` (None: its defaults).
        preview: the environment's stone preview (next stones observed).
    """
    from stable_baselines3.common.monitor import Monitor

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    env = make_env(physics, scenario=scenario, payload_range=payload_range, n_stones=n_stones,
                   max_seconds=max_seconds, filter_on=filter_on, filter_config=filter_config,
                   preview=preview)
    if mode == "residual":
        env = ResidualHZD(env, residual_scale, HZDAgent.paper(hzd, preview=preview))
    env = Monitor(ActionRepeat(env, repeat))
    if seed is not None:
        env.reset(seed=seed)
    return env


def _callbacks(config: TrainConfig, log_dir: Path) -> list[Any]:
    """SB3 callbacks: safety statistics and checkpoints (SB3 draws the progress bar)."""
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    class SafetyStats(BaseCallback):
        """Per rollout: filter intervention rate, constraint cost, stones reached."""

        def _on_rollout_start(self) -> None:
            self.ticks = self.cost = self.interventions = 0.0
            self.stones: list[int] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                self.ticks += info["ticks"]
                self.cost += info["cost"]
                self.interventions += info.get("filter_interventions", 0)
                if "episode" in info:  # Monitor: the episode ended on this step
                    self.stones.append(info["step_index"])
            return True

        def _on_rollout_end(self) -> None:
            ticks = max(self.ticks, 1.0)
            self.logger.record("safety/constraint_cost_per_1000_ticks", 1000.0 * self.cost / ticks)
            self.logger.record("safety/filter_intervention_rate", self.interventions / ticks)
            if self.stones:
                self.logger.record("rollout/ep_stones_mean", float(np.mean(self.stones)))

    checkpoints = CheckpointCallback(
        save_freq=max(1, config.checkpoint_every // config.n_envs),
        save_path=str(log_dir / "checkpoints"), name_prefix=f"{config.algo}_{config.mode}")
    return [SafetyStats(), checkpoints]


def train(
    out_dir: str | Path,
    algo: str = "ppo",
    mode: str = "residual",
    filter_on: bool = True,
    steps: int = 100_000,
    n_envs: int = 2,
    seed: int = 0,
    log_dir: str | Path | None = None,
    progress: bool = True,
    **config: Any,
) -> Path:
    """Train a policy with stable-baselines3 and save it with its JSON sidecar.

    Writes ``OUT/{algo}_{mode}.zip`` (the SB3 model) and ``OUT/{algo}_{mode}.json``
    (the :class:`TrainConfig`, wall time and versions), TensorBoard logs under
    ``LOG/tensorboard`` and checkpoints under ``LOG/checkpoints``. The TensorBoard
    scalars ``safety/filter_intervention_rate`` and
    ``safety/constraint_cost_per_1000_ticks`` are logged per rollout.

    Args:
        out_dir: folder of the saved policy.
        algo: "ppo" or "sac".
        mode: "residual" or "direct".
        filter_on: train through the safety filter.
        steps: policy steps in total.
        n_envs: parallel environments (DummyVecEnv for 1, SubprocVecEnv above).
        seed: the run's seed.
        log_dir: TensorBoard and checkpoint folder (default ``out_dir``).
        progress: show a progress bar.
        **config: further :class:`TrainConfig` fields.

    Returns:
        The path of the saved model (``.zip``).
    """
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cfg = TrainConfig(algo=algo, mode=mode, filter_on=filter_on, steps=steps, n_envs=n_envs,
                      seed=seed, **config)
    out = Path(out_dir)
    logs = Path(log_dir) if log_dir is not None else out
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = {"mode": cfg.mode, "filter_on": cfg.filter_on, "physics": cfg.physics,
                  "scenario": cfg.scenario, "repeat": cfg.repeat,
                  "payload_range": cfg.payload_range, "residual_scale": cfg.residual_scale,
                  "hzd": cfg.hzd, "n_stones": cfg.n_stones, "max_seconds": cfg.max_seconds,
                  "preview": cfg.preview}
    vec_env = make_vec_env(make_training_env, n_envs=cfg.n_envs, seed=cfg.seed,
                           env_kwargs=env_kwargs,
                           vec_env_cls=SubprocVecEnv if cfg.n_envs > 1 else DummyVecEnv)
    policy_kwargs = cfg.policy_kwargs()
    common = {"learning_rate": cfg.learning_rate, "gamma": cfg.gamma, "seed": cfg.seed,
              "tensorboard_log": str(logs / "tensorboard"), "verbose": 0}
    if cfg.algo == "ppo":
        rollout = cfg.n_steps * cfg.n_envs
        model = PPO("MlpPolicy", vec_env, n_steps=cfg.n_steps, batch_size=min(256, rollout),
                    n_epochs=10, policy_kwargs=policy_kwargs, **common)
    else:
        model = SAC("MlpPolicy", vec_env, learning_starts=min(1000, cfg.steps // 4),
                    buffer_size=min(200_000, cfg.steps), policy_kwargs=policy_kwargs, **common)
    start = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.steps, callback=_callbacks(cfg, logs),
                    tb_log_name=f"{cfg.algo}_{cfg.mode}", progress_bar=progress)
    finally:
        vec_env.close()
    wall = time.perf_counter() - start
    path = out / f"{cfg.algo}_{cfg.mode}.zip"
    model.save(path)
    meta = dict(asdict(cfg), wall_s=wall, policy_steps_done=int(model.num_timesteps),
                versions={"stable_baselines3": stable_baselines3.__version__,
                          "torch": torch.__version__, "stepstone_gym": stepstone_gym.__version__})
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return path
