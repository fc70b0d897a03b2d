"""Learned policies on ``RabbitStones-v0``: wrappers, SB3 training and a loader.

The training stack, innermost first::

    RabbitStonesEnv (1 kHz ticks, TimeLimit)
      -> SafetyFilterWrapper   (filter on: replaces every 1 kHz action by the robust-QP one)
      -> ResidualHZD           (residual mode: u = u_HZD(obs) + scale * a, each tick)
      -> ActionRepeat          (the policy acts every ``repeat`` ticks: 1 kHz / repeat)
      -> Monitor               (SB3 episode statistics)

The filter sits right around the environment, so it acts at every 1 kHz tick even
under action repeat, and it filters the torque actually sent to the robot (the HZD
torque plus the residual). In ``direct`` mode there is no :class:`ResidualHZD`: the
policy's action is the normalized torque itself.

:func:`load_agent` gives back an agent with the HZD agent's interface
(``predict(obs, deterministic=True) -> (action, None)`` on RAW 1 kHz observations):
it holds the policy output for ``repeat`` ticks and composes it with the HZD torque
itself, so the evaluation runs HZD and learned agents through the same loop.

torch and stable-baselines3 are optional: this module imports without them; only
:func:`make_training_env`, :func:`train` and :func:`load_agent` need them.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

import stepstone_gym
from agents.hzd import HZDAgent
from stepstone_gym import robot

ALGOS = ("ppo", "sac")
MODES = ("residual", "direct")
HZD_KINDS = ("robust", "nominal")
SHIPPED_POLICY = Path(__file__).with_name("data") / "ppo_residual.zip"
# Per-tick info entries that ActionRepeat adds up over the repeated ticks.
SUMMED_INFO = ("cost", "reward_forward", "reward_landing", "reward_alive", "reward_torque",
               "reward_constraint")


def hzd_agent(kind: str = "robust") -> HZDAgent:
    """The paper's HZD agent (the unified CBF-CLF-QP), "robust" or "nominal"."""
    from agents.reproduce import make_agent

    if kind not in HZD_KINDS:
        raise ValueError(f"kind must be one of {HZD_KINDS}, got {kind!r}")
    return make_agent(kind)


def compose_residual(u_hzd: np.ndarray, action: np.ndarray, residual_scale: float) -> np.ndarray:
    """Normalized torque ``clip(u_hzd + residual_scale * clip(action, -1, 1), -1, 1)``.

    Args:
        u_hzd: the HZD agent's normalized torque, (4,), in [-1, 1] (x 150 N m).
        action: the policy's correction, (4,).
        residual_scale: largest correction, in normalized torque (x 150 N m).

    Returns:
        (4,) float32 in [-1, 1].
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.clip(u_hzd + residual_scale * a, -1.0, 1.0).astype(np.float32)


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

    Args:
        env: the environment (1 kHz ticks).
        repeat: ticks per action, >= 1.
    """

    def __init__(self, env: gymnasium.Env, repeat: int) -> None:
        if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ValueError(f"repeat must be a positive integer, got {repeat!r}")
        super().__init__(env)
        self.repeat = int(repeat)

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


class ResidualHZD(gymnasium.Wrapper):
    """The policy's action is a bounded correction of the HZD torque.

    Every tick: ``u = clip(u_HZD(obs) + residual_scale * a, -1, 1)``
    (:func:`compose_residual`), with ``u_HZD`` the HZD agent's normalized torque for the
    current observation and ``a`` in [-1, 1]^4 the policy's action. A zero action
    reproduces the HZD agent exactly.

    Args:
        env: the environment (1 kHz ticks; possibly already safety-filtered).
        residual_scale: largest correction, normalized torque (0.1 = 15 N m), in (0, 2].
        hzd: the HZD agent, reading the environment's observation layout; default
            :func:`hzd_agent` ("robust", 24-entry observations).
    """

    def __init__(self, env: gymnasium.Env, residual_scale: float = 0.1,
                 hzd: HZDAgent | None = None) -> None:
        if not (np.isfinite(residual_scale) and 0.0 < residual_scale <= 2.0):
            raise ValueError(f"residual_scale must be in (0, 2], got {residual_scale!r}")
        super().__init__(env)
        self.residual_scale = float(residual_scale)
        self.hzd = hzd or hzd_agent()
        self.action_space = spaces.Box(-1.0, 1.0, (robot.NU,), dtype=np.float32)
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment and remember the observation for the HZD agent."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One tick with the HZD torque plus the scaled correction ``action``."""
        u_hzd, _ = self.hzd.predict(self._obs)
        obs, reward, terminated, truncated, info = self.env.step(
            compose_residual(u_hzd, action, self.residual_scale))
        self._obs = obs
        return obs, reward, terminated, truncated, info


def make_env(
    physics: str = "hybrid",
    scenario: str = "random",
    payload_range: tuple[float, float] = (0.0, 15.0),
    n_stones: int | None = 10,
    max_seconds: float = 20.0,
    filter_on: bool = False,
    filter_config: Any = None,
    **env_kwargs: Any,
) -> gymnasium.Env:
    """``RabbitStones-v0`` (1 kHz), safety-filtered when ``filter_on``.

    Args:
        physics: "hybrid" or "mujoco".
        scenario: "random", "paper" or "static".
        payload_range: payload mass range, kg.
        n_stones: stones per episode (None: unbounded; "paper" takes at most 10).
        max_seconds: episode time limit, simulated s (TimeLimit truncation).
        filter_on: wrap in :class:`safety_filter.wrapper.SafetyFilterWrapper`.
        filter_config: the filter's ``FilterConfig`` (None: its defaults).
        **env_kwargs: further environment arguments.
    """
    if not (np.isfinite(max_seconds) and max_seconds > 0.0):
        raise ValueError(f"max_seconds must be > 0, got {max_seconds!r}")
    control_dt = env_kwargs.get("control_dt", 1e-3)
    env = gymnasium.make(stepstone_gym.ENV_ID, physics=physics, scenario=scenario,
                         n_stones=n_stones, payload_range=tuple(payload_range),
                         max_episode_steps=max(1, int(round(max_seconds / control_dt))),
                         **env_kwargs)
    if filter_on:
        from safety_filter.wrapper import SafetyFilterWrapper

        env = SafetyFilterWrapper(env, config=filter_config)
    return env


@dataclass(frozen=True)
class TrainConfig:
    """One training run (also the JSON sidecar of the saved policy).

    Attributes:
        algo: "ppo" or "sac".
        mode: "residual" (correction of the HZD torque) or "direct" (the policy alone).
        filter_on: train through the safety filter.
        steps: policy steps in total (each ``repeat`` ticks), all envs together.
        n_envs: parallel environments (> 1: one subprocess each).
        seed: seeds the model and the environments (env i: seed + i).
        repeat: ticks per policy step (policy rate 1 kHz / repeat).
        residual_scale: largest residual, normalized torque (x 150 N m).
        hzd: the residual's HZD agent, "robust" or "nominal".
        physics, scenario: the environment's.
        payload_range: payload mass range, kg.
        n_stones: stones per episode, None = unbounded.
        max_seconds: episode time limit, simulated s.
        n_steps: PPO rollout length per env, policy steps.
        learning_rate: optimizer step size.
        gamma: discount per policy step.
        log_std_init: initial log standard deviation of the Gaussian policy.
        checkpoint_every: policy steps between checkpoints (all envs together).
    """

    algo: str = "ppo"
    mode: str = "residual"
    filter_on: bool = True
    steps: int = 100_000
    n_envs: int = 2
    seed: int = 0
    repeat: int = 10
    residual_scale: float = 0.1
    hzd: str = "robust"
    physics: str = "hybrid"
    scenario: str = "random"
    payload_range: tuple[float, float] = (0.0, 15.0)
    n_stones: int | None = None
    max_seconds: float = 10.0
    n_steps: int = 512
    learning_rate: float = 3e-4
    gamma: float = 0.99
    log_std_init: float = -1.0
    checkpoint_every: int = 20_000

    def __post_init__(self) -> None:
        for name, choices in (("algo", ALGOS), ("mode", MODES), ("hzd", HZD_KINDS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in ("steps", "n_envs", "repeat", "n_steps", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        lo, hi = self.payload_range
        if not 0.0 <= lo <= hi:
            raise ValueError(f"payload_range must satisfy 0 <= lo <= hi, got {(lo, hi)!r}")
        object.__setattr__(self, "payload_range", (float(lo), float(hi)))
        for name in ("residual_scale", "max_seconds", "learning_rate"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """The configuration from a sidecar dictionary (unknown keys are ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in data.items() if k in names}
        if "payload_range" in kw:
            kw["payload_range"] = tuple(kw["payload_range"])
        return cls(**kw)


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
    """
    from stable_baselines3.common.monitor import Monitor

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    env = make_env(physics, scenario, payload_range, n_stones, max_seconds, filter_on,
                   filter_config)
    if mode == "residual":
        env = ResidualHZD(env, residual_scale, hzd_agent(hzd))
    env = Monitor(ActionRepeat(env, repeat))
    if seed is not None:
        env.reset(seed=seed)
    return env


def _callbacks(config: TrainConfig, log_dir: Path, progress: bool) -> list[Any]:
    """SB3 callbacks: safety statistics, checkpoints and a tqdm progress bar."""
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
    from tqdm import tqdm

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

    class Progress(BaseCallback):
        """A tqdm bar over the policy steps."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=config.steps, desc=f"train {config.algo}", unit="step",
                            disable=not progress)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    checkpoints = CheckpointCallback(
        save_freq=max(1, config.checkpoint_every // config.n_envs),
        save_path=str(log_dir / "checkpoints"), name_prefix=f"{config.algo}_{config.mode}")
    return [SafetyStats(), checkpoints, Progress()]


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
                  "hzd": cfg.hzd, "n_stones": cfg.n_stones, "max_seconds": cfg.max_seconds}
    vec_env = make_vec_env(make_training_env, n_envs=cfg.n_envs, seed=cfg.seed,
                           env_kwargs=env_kwargs,
                           vec_env_cls=SubprocVecEnv if cfg.n_envs > 1 else DummyVecEnv)
    policy_kwargs = {"net_arch": [64, 64], "log_std_init": cfg.log_std_init}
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
        model.learn(total_timesteps=cfg.steps, callback=_callbacks(cfg, logs, progress),
                    tb_log_name=f"{cfg.algo}_{cfg.mode}")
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


class LearnedAgent:
    """A trained policy as an agent on raw 1 kHz observations (HZD agent interface).

    The policy runs every ``config.repeat`` ticks on that tick's observation and its
    output is held in between, as under :class:`ActionRepeat` in training; in residual
    mode each tick's torque is :func:`compose_residual` of the HZD agent's torque for
    the current observation and the held output. It keeps per-episode state: pass
    ``episode_start=True`` on an episode's first observation (or call :meth:`reset`).

    Args:
        model: the SB3 model (anything with ``predict(obs, deterministic=...)``).
        config: the training configuration (repeat, mode, residual scale, HZD kind).
    """

    def __init__(self, model: Any, config: TrainConfig) -> None:
        self.model = model
        self.config = config
        self.hzd = hzd_agent(config.hzd) if config.mode == "residual" else None
        self._held: np.ndarray | None = None
        self._age = 0

    def reset(self) -> None:
        """Forget the held policy output (a new episode starts)."""
        self._held = None

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Normalized torques for one observation (24,).

        ``state`` is unused (SB3 signature); a true ``episode_start`` calls :meth:`reset`.

        Returns:
            (action, None): action (4,) float32 in [-1, 1] (x 150 N m).

        Raises:
            ValueError: for a batch (the held output is per episode).
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim != 1:
            raise ValueError(f"LearnedAgent takes one observation at a time, got {obs.shape}")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        if self._held is None or self._age >= self.config.repeat:
            self._held, _ = self.model.predict(obs, deterministic=deterministic)
            self._age = 0
        self._age += 1
        if self.hzd is None:
            return np.clip(self._held, -1.0, 1.0).astype(np.float32), None
        u_hzd, _ = self.hzd.predict(obs)
        return compose_residual(u_hzd, self._held, self.config.residual_scale), None


def load_agent(spec: str) -> LearnedAgent:
    """Load a trained policy: ``"ppo:PATH"``, ``"sac:PATH"`` or ``"ppo"`` (the shipped one).

    PATH is the SB3 ``.zip``; its ``.json`` sidecar (written by :func:`train`) gives the
    mode, action repeat, residual scale and HZD kind.

    Raises:
        ValueError: for an unknown algorithm, or a sidecar of another algorithm.
        FileNotFoundError: when the model or its sidecar is missing.
    """
    from stable_baselines3 import PPO, SAC

    algo, _, path = spec.partition(":")
    if algo not in ALGOS:
        raise ValueError(f"a learned agent is 'ppo:PATH' or 'sac:PATH', got {spec!r}")
    model_path = Path(path) if path else SHIPPED_POLICY
    sidecar = model_path.with_suffix(".json")
    if not model_path.is_file() or not sidecar.is_file():
        raise FileNotFoundError(f"{spec!r} needs {model_path} and its sidecar {sidecar}")
    config = TrainConfig.from_dict(json.loads(sidecar.read_text()))
    if config.algo != algo:
        raise ValueError(f"{model_path} was trained with {config.algo!r}, not {algo!r}")
    model = (PPO if algo == "ppo" else SAC).load(model_path, device="cpu")
    return LearnedAgent(model, config)
