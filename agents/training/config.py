"""The configuration of one training run (also the JSON sidecar of a saved policy)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from agents.hzd import CONTROLLERS
from stepstone_gym.observation import DEFAULT_PREVIEW
from stepstone_gym.validation import check_int, check_payload_range

ALGOS = ("ppo", "sac")
MODES = ("residual", "direct")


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
        preview: the environment's stone preview (the policy's observation length; a
            sidecar without it is a policy of v0's 24 entries: preview 0).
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
    preview: int = DEFAULT_PREVIEW

    def __post_init__(self) -> None:
        for name, choices in (("algo", ALGOS), ("mode", MODES), ("hzd", CONTROLLERS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in ("steps", "n_envs", "repeat", "n_steps", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "payload_range", check_payload_range(self.payload_range))
        object.__setattr__(self, "preview", check_int("preview", self.preview, minimum=0))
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
        kw = {"preview": 0, **{k: v for k, v in data.items() if k in names}}
        if "payload_range" in kw:
            kw["payload_range"] = tuple(kw["payload_range"])
        return cls(**kw)

    def policy_kwargs(self) -> dict[str, Any]:
        """The SB3 policy's architecture (training and loading build the same network)."""
        return {"net_arch": [64, 64], "log_std_init": self.log_std_init}
