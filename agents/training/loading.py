"""Loading a saved policy as a :class:`~agents.learned.LearnedAgent`, without unpickling.

An SB3 ``.zip`` holds the network's weights (``policy.pth``, torch tensors) and a
``data`` entry of pickled Python objects; ``PPO.load`` unpickles the latter, so a
crafted file runs code on load. Here the model is built from the JSON sidecar's
settings (algorithm, architecture) and the environment's spaces, and only the weights
are read (``set_parameters``: ``torch.load(weights_only=True)``, the ``data`` entry
is never opened).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from agents.learned import LearnedAgent
from agents.training.config import ALGOS, TrainConfig
from stepstone_gym import robot
from stepstone_gym.observation import ObservationLayout

SHIPPED_POLICY = Path(__file__).parent.parent / "data" / "ppo_residual.zip"
#: The shipped PPO residual on the gait library (``make train``; spec
#: ``"ppo-residual-library"``).
SHIPPED_LIBRARY_POLICY = SHIPPED_POLICY.with_name("ppo_residual_library.zip")


@dataclass(frozen=True)
class PolicyFiles:
    """A saved policy's two files, read into memory (shipped to remote workers as is).

    Attributes:
        algo: "ppo" or "sac".
        weights: the SB3 ``.zip``'s bytes (only its tensors are ever read).
        sidecar: the JSON sidecar's text (the :class:`TrainConfig`).
    """

    algo: str
    weights: bytes
    sidecar: str


def read_policy(spec: str) -> PolicyFiles:
    """Read ``"ppo:PATH"``, ``"sac:PATH"`` or ``"ppo"`` (the shipped policy) from disk.

    Raises:
        ValueError: for an unknown algorithm.
        FileNotFoundError: when the model or its sidecar is missing.
    """
    algo, _, path = spec.partition(":")
    if algo not in ALGOS:
        raise ValueError(f"a learned agent is 'ppo:PATH' or 'sac:PATH', got {spec!r}")
    model_path = Path(path) if path else SHIPPED_POLICY
    sidecar = model_path.with_suffix(".json")
    if not model_path.is_file() or not sidecar.is_file():
        raise FileNotFoundError(f"{spec!r} needs {model_path} and its sidecar {sidecar}")
    return PolicyFiles(algo, model_path.read_bytes(), sidecar.read_text())


def load_agent(spec: str | PolicyFiles) -> LearnedAgent:
    """Load a trained policy from a spec (see :func:`read_policy`) or files in memory.

    The sidecar (written by ``train``) gives the mode, action repeat, residual scale,
    HZD kind and network; only the weights are read from the zip (see the module
    docstring). Workers of a parallel evaluation get :class:`PolicyFiles` from the
    driver, never a path of their own.

    Raises:
        ValueError: for an unknown algorithm, or a sidecar of another algorithm.
        FileNotFoundError: when the model or its sidecar is missing.
    """
    from stable_baselines3 import PPO, SAC

    files = spec if isinstance(spec, PolicyFiles) else read_policy(spec)
    config = TrainConfig.from_dict(json.loads(files.sidecar))
    if config.algo != files.algo:
        raise ValueError(f"the policy was trained with {config.algo!r}, not {files.algo!r}")
    env = _SpacesOnly(config.preview)
    if files.algo == "ppo":
        model = PPO("MlpPolicy", env, policy_kwargs=config.policy_kwargs(), device="cpu")
    else:
        model = SAC("MlpPolicy", env, policy_kwargs=config.policy_kwargs(), buffer_size=1,
                    device="cpu")
    model.set_parameters(io.BytesIO(files.weights), exact_match=True, device="cpu")
    return LearnedAgent(model, config)


class _SpacesOnly(gymnasium.Env):
    """The training stack's spaces, to build a model around loaded weights (never run)."""

    def __init__(self, preview: int) -> None:
        layout = ObservationLayout(preview=preview)
        self.observation_space = gymnasium.spaces.Box(layout.low, layout.high,
                                                      dtype=np.float64)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (robot.NU,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        """Not used: the model is never trained here."""
        raise NotImplementedError

    def step(self, action: Any) -> Any:
        """Not used: the model is never trained here."""
        raise NotImplementedError
