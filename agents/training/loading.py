"""Loading a saved policy as a :class:`~agents.learned.LearnedAgent`, without unpickling.

An SB3 ``.zip`` holds the network's weights (``policy.pth``, torch tensors) and a
``data`` entry of pickled Python objects; ``PPO.load`` unpickles the latter, so a
crafted file runs code on load. Here the model is built from the JSON sidecar's
settings (algorithm, architecture) and the environment's spaces, and only the weights
are read (``policy.pth`` through ``torch.load(weights_only=True)``; the ``data`` entry
is never opened).

The sidecar (``x.json`` beside ``x.zip``) is a :class:`TrainConfig`'s dictionary:
``train`` writes it. A plain SB3 save (``PPO("MlpPolicy", env).save("x.zip")``) has
none; :func:`write_sidecar` writes one for it, after checking that the weights fit
the network it describes, and from then on ``load_agent("ppo:x.zip")`` loads it like
any trained policy. There is deliberately no option to unpickle instead (no
``trust_pickle``): the pickled ``data`` holds SB3's hyperparameters and spaces, not
how the policy acts in this project (the torque directly, or a residual on which base;
held for how many ticks; on which observation preview), so an unpickled model would
still need these settings; a sidecar, written once, states them and serves every
later load, remote workers included (:class:`PolicyFiles`), while an unpickling spec
would put a code-execution path behind every string a user passes to ``--agents``.
Whoever trusts a file can still ``PPO.load`` it and wrap the model:
``LearnedAgent(model, TrainConfig(mode="direct", repeat=1))``.

Every defect of a policy's files is one :class:`PolicyFileError` (a ValueError, so the
command line prints it in one line) that names the file and what is wrong: a missing
file, not a zip archive, no weights in it, weights of another network than its
sidecar's, an unreadable or invalid sidecar.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from agents.learned import LearnedAgent
from agents.training.config import ALGOS, TrainConfig
from stepstone_gym import robot
from stepstone_gym.observation import DEFAULT_PREVIEW, ObservationLayout

SHIPPED_POLICY = Path(__file__).parent.parent / "data" / "ppo_residual.zip"
#: The shipped PPO residual on the gait library (``make train``; spec
#: ``"ppo-residual-library"``).
SHIPPED_LIBRARY_POLICY = SHIPPED_POLICY.with_name("ppo_residual_library.zip")
#: The weights' entry of an SB3 zip (the only one read).
WEIGHTS_ENTRY = "policy.pth"
#: SB3's default hidden layers of ``"MlpPolicy"`` (a plain save's network), per algorithm.
SB3_NET_ARCH = {"ppo": [64, 64], "sac": [256, 256]}
#: The sidecar key of the network's hidden layers (absent: the training default,
#: :meth:`TrainConfig.policy_kwargs`).
NET_ARCH_KEY = "net_arch"
#: The keys of a dict ``net_arch``: separate actor and critic layers.
NET_ARCH_PARTS = ("pi", "vf", "qf")


class PolicyFileError(ValueError):
    """A policy's files cannot be loaded: ``"PATH: what is wrong"``, one line."""


@dataclass(frozen=True)
class PolicyFiles:
    """A saved policy's two files, read into memory (shipped to remote workers as is).

    Attributes:
        algo: "ppo" or "sac".
        weights: the SB3 ``.zip``'s bytes (only its tensors are ever read).
        sidecar: the JSON sidecar's text (the :class:`TrainConfig`).
        name: the ``.zip``'s path, to name it in errors.
    """

    algo: str
    weights: bytes
    sidecar: str
    name: str = "<policy in memory>"

    @property
    def sidecar_name(self) -> str:
        """The sidecar's path, to name it in errors."""
        return str(Path(self.name).with_suffix(".json"))


def read_policy(spec: str) -> PolicyFiles:
    """Read ``"ppo:PATH"``, ``"sac:PATH"`` or ``"ppo"`` (the shipped policy) from disk.

    Raises:
        ValueError: for an unknown algorithm.
        PolicyFileError: when the model or its sidecar is missing (a plain SB3 save:
            :func:`write_sidecar`).
    """
    algo, _, path = spec.partition(":")
    if algo not in ALGOS:
        raise ValueError(f"a learned agent is 'ppo:PATH' or 'sac:PATH', got {spec!r}")
    model_path = Path(path) if path else SHIPPED_POLICY
    sidecar = model_path.with_suffix(".json")
    if not model_path.is_file():
        raise PolicyFileError(f"{model_path}: no such policy file")
    if not sidecar.is_file():
        raise PolicyFileError(
            f"{model_path}: no sidecar {sidecar} (the settings the loader builds the "
            "network from; for a plain SB3 save write one with "
            "agents.training.loading.write_sidecar)")
    return PolicyFiles(algo, model_path.read_bytes(), sidecar.read_text(), str(model_path))


def load_agent(spec: str | PolicyFiles) -> LearnedAgent:
    """Load a trained policy from a spec (see :func:`read_policy`) or files in memory.

    The sidecar (written by ``train`` or :func:`write_sidecar`) gives the mode, action
    repeat, residual scale, base, HZD kind, preview and network; only the weights are
    read from the zip (see the module docstring). Workers of a parallel evaluation get
    :class:`PolicyFiles` from the driver, never a path of their own.

    Raises:
        ValueError: for an unknown algorithm.
        PolicyFileError: for a missing, broken or mismatched file (module docstring),
            or a sidecar of another algorithm than the spec's.
    """
    files = spec if isinstance(spec, PolicyFiles) else read_policy(spec)
    config, policy_kwargs = _read_sidecar(files)
    state = _read_weights(files)
    model = _new_model(files.algo, config, policy_kwargs)
    _check_fit(files, config, policy_kwargs, state, model.policy.state_dict())
    model.policy.load_state_dict(state)
    return LearnedAgent(model, config)


def write_sidecar(zip_path: str | Path, *, algo: str = "ppo", mode: str = "direct",
                  base: str = "hzd", hzd: str = "robust", repeat: int = 1,
                  residual_scale: float = 0.1, preview: int = DEFAULT_PREVIEW,
                  net_arch: Sequence[int] | Mapping[str, Sequence[int]] | None = None,
                  overwrite: bool = False) -> Path:
    """Write the sidecar that lets :func:`load_agent` read a plain SB3 save.

    For ``model.save("x.zip")`` of a ``PPO("MlpPolicy", env)`` (or SAC) trained by the
    user, on :class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv` observations;
    afterwards ``load_agent("ppo:x.zip")`` (``make_agent``, ``stepstone evaluate
    --agents ppo:x.zip``) loads it without unpickling. The weights are checked against
    the network described before anything is written, and only what the loader uses is
    written (the run's other :class:`TrainConfig` fields are unknown for a plain save).

    Args:
        zip_path: the SB3 ``.zip``; the sidecar is the same path with ``.json``.
        algo: "ppo" or "sac", the model's class.
        mode: "direct" (the policy's action is the normalized torque) or "residual" (a
            correction of the base agent's torque, as trained on
            :class:`~agents.training.wrappers.Residual`).
        base: a residual's base agent, "hzd" or "library" (ignored for "direct").
        hzd: the base's QP, "robust" or "nominal".
        repeat: ticks each action is held (1: trained on the raw 1 kHz environment;
            ``k``: under ``ActionRepeat(env, k)``).
        residual_scale: a residual's largest correction, normalized torque.
        preview: the training environment's stone preview (the observation's length).
        net_arch: the policy's hidden layers as given to SB3 (``policy_kwargs``); None:
            SB3's default for ``algo`` (:data:`SB3_NET_ARCH`).
        overwrite: replace an existing sidecar.

    Returns:
        The sidecar's path.

    Raises:
        ValueError: for an invalid setting.
        PolicyFileError: when the zip is not an SB3 policy file, its weights are not of
            the network described, or a sidecar exists and ``overwrite`` is false.
    """
    zip_path = Path(zip_path)
    sidecar = zip_path.with_suffix(".json")
    if sidecar.exists() and not overwrite:
        raise PolicyFileError(f"{sidecar}: exists already (pass overwrite=True to replace it)")
    config = TrainConfig(algo=algo, mode=mode, base=base, hzd=hzd, repeat=repeat,
                         residual_scale=residual_scale, preview=preview)
    arch = _check_net_arch(SB3_NET_ARCH[algo] if net_arch is None else net_arch,
                           "net_arch")
    fields = ("algo", "mode", "base", "hzd", "repeat", "residual_scale", "preview")
    text = json.dumps({**{name: getattr(config, name) for name in fields},
                       NET_ARCH_KEY: arch}, indent=2) + "\n"
    if not zip_path.is_file():
        raise PolicyFileError(f"{zip_path}: no such policy file")
    load_agent(PolicyFiles(algo, zip_path.read_bytes(), text, str(zip_path)))
    sidecar.write_text(text)
    return sidecar


def _read_sidecar(files: PolicyFiles) -> tuple[TrainConfig, dict[str, Any]]:
    """The sidecar's configuration and the network's ``policy_kwargs``."""
    where = files.sidecar_name
    try:
        data = json.loads(files.sidecar)
    except json.JSONDecodeError as err:
        raise PolicyFileError(f"{where}: not a JSON sidecar ({err})") from None
    if not isinstance(data, dict):
        raise PolicyFileError(f"{where}: not a JSON sidecar (an object of settings "
                              f"expected, got {type(data).__name__})")
    try:
        config = TrainConfig.from_dict(data)
        policy_kwargs = config.policy_kwargs()
        if NET_ARCH_KEY in data:
            policy_kwargs[NET_ARCH_KEY] = _check_net_arch(data[NET_ARCH_KEY], NET_ARCH_KEY)
    except (TypeError, ValueError) as err:
        raise PolicyFileError(f"{where}: {err}") from None
    if config.algo != files.algo:
        raise PolicyFileError(f"{where}: the policy was trained with {config.algo!r}, "
                              f"not {files.algo!r}")
    return config, policy_kwargs


def _check_net_arch(value: Any, name: str) -> list[int] | dict[str, list[int]]:
    """SB3's ``net_arch``, a list of layer widths or a dict of such lists by part.

    Raises:
        ValueError: for anything else.
    """
    def widths(layers: Any) -> list[int]:
        if (not isinstance(layers, (list, tuple)) or not all(
                isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in layers)):
            raise ValueError(f"{name} must be a list of positive layer widths or a dict "
                             f"of them by {NET_ARCH_PARTS}, got {value!r}")
        return list(layers)

    if isinstance(value, Mapping):
        if not value or set(value) - set(NET_ARCH_PARTS):
            raise ValueError(f"{name} keys must be among {NET_ARCH_PARTS}, got {value!r}")
        return {part: widths(layers) for part, layers in value.items()}
    return widths(value)


def _read_weights(files: PolicyFiles) -> dict[str, Any]:
    """The policy's tensors, from the zip's :data:`WEIGHTS_ENTRY` only."""
    import torch

    where = files.name
    archive = io.BytesIO(files.weights)
    if not zipfile.is_zipfile(archive):
        raise PolicyFileError(f"{where}: not an SB3 policy file (not a zip archive)")
    try:
        with zipfile.ZipFile(archive) as zf:
            if WEIGHTS_ENTRY not in zf.namelist():
                raise PolicyFileError(f"{where}: not an SB3 policy file (no {WEIGHTS_ENTRY} "
                                      "in the archive)")
            raw = zf.read(WEIGHTS_ENTRY)
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except (zipfile.BadZipFile, RuntimeError, EOFError, pickle.UnpicklingError) as err:
        raise PolicyFileError(f"{where}: unreadable {WEIGHTS_ENTRY} "
                              f"({type(err).__name__})") from None
    if not isinstance(state, Mapping) or not all(
            isinstance(t, torch.Tensor) for t in state.values()):
        raise PolicyFileError(f"{where}: {WEIGHTS_ENTRY} holds no tensors by name")
    return dict(state)


def _check_fit(files: PolicyFiles, config: TrainConfig, policy_kwargs: dict[str, Any],
               state: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    """Raise a :class:`PolicyFileError` unless ``state`` has ``expected``'s names and shapes."""
    def network() -> str:
        return (f"{files.algo}, net_arch={policy_kwargs[NET_ARCH_KEY]}, "
                f"{ObservationLayout(preview=config.preview).size} observations "
                f"(preview={config.preview})")

    missing = [k for k in expected if k not in state]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        what = (f"no tensor {missing[0]!r} in the file" if missing
                else f"a tensor {extra[0]!r} the network lacks")
        raise PolicyFileError(f"{files.name}: weights of another network than its sidecar "
                              f"describes ({network()}): {what}")
    for key, tensor in expected.items():
        got, want = tuple(state[key].shape), tuple(tensor.shape)
        if got != want:
            raise PolicyFileError(f"{files.name}: weights of another network than its "
                                  f"sidecar describes ({network()}): {key} is {got} in "
                                  f"the file, {want} in the network")


def _new_model(algo: str, config: TrainConfig, policy_kwargs: dict[str, Any]) -> Any:
    """An untrained SB3 model of the sidecar's network on the training spaces."""
    from stable_baselines3 import PPO, SAC

    env = _SpacesOnly(config.preview)
    if algo == "ppo":
        return PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, device="cpu")
    return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, buffer_size=1, device="cpu")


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
