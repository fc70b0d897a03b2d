"""Loading a saved policy as a :class:`~agents.learned.LearnedAgent`."""

from __future__ import annotations

import json
from pathlib import Path

from agents.learned import LearnedAgent
from agents.training.config import ALGOS, TrainConfig

SHIPPED_POLICY = Path(__file__).parent.parent / "data" / "ppo_residual.zip"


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
