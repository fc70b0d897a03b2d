"""The validated, frozen configuration behind ``RabbitStones-v1``'s keyword arguments.

:class:`~stepstone_gym.envs.rabbit_stones.RabbitStonesEnv` takes typed keyword
arguments (as Gymnasium's MuJoCo environments do) and hands them to :class:`EnvConfig`,
which checks every value once, with the messages of :mod:`stepstone_gym.validation`;
the environment then only builds itself from a valid configuration. The meaning of each
field is in the environment's docstring (section "Arguments").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from stepstone_gym.envs.world import PHYSICS_TIMESTEP
from stepstone_gym.gait import Gait
from stepstone_gym.observation import DEFAULT_PREVIEW
from stepstone_gym.options import PHYSICS
from stepstone_gym.rendering import RENDER_MODES
from stepstone_gym.scenarios import DIFFICULTIES, SCENARIOS
from stepstone_gym.stones import RandomStoneConfig, StoneSequence, StoneSpecError, paper_stones
from stepstone_gym.validation import (
    check_choice,
    check_int,
    check_number,
    check_payload_range,
    check_range,
)

#: The reward weights, in the order of the reward terms (see the env's "Rewards").
WEIGHT_NAMES = ("forward_reward_weight", "landing_reward_weight", "alive_reward_weight",
                "torque_cost_weight", "constraint_cost_weight")
MAX_IMAGE_SIZE = 4096  # pixels


@dataclass(frozen=True)
class EnvConfig:
    """Every argument of ``RabbitStones-v1``, validated at construction (SI units).

    Raises ValueError naming the first bad argument. Ranges come back as float pairs
    and counts as ints, so the environment reads them without further checks.
    """

    physics: str = "mujoco"
    scenario: str = "paper"
    difficulty: str = "medium"
    n_stones: int | None = 10
    stones: StoneSequence | str | Mapping[str, Any] | None = None
    random_stone_config: RandomStoneConfig | None = None
    payload_range: tuple[float, float] = (0.0, 15.0)
    payload_offset_range: tuple[float, float] = (0.0, 0.0)
    observe_payload: bool = False
    preview: int = DEFAULT_PREVIEW
    forward_reward_weight: float = 1.0
    landing_reward_weight: float = 1.0
    alive_reward_weight: float = 1e-3
    torque_cost_weight: float = 1e-4
    constraint_cost_weight: float = 0.0
    reset_noise_scale: float = 5e-3
    friction: float = 0.8
    control_dt: float = 1e-3
    min_step_time: float = 0.1
    render_mode: str | None = None
    width: int = 480
    height: int = 480
    render_overlay: bool = True
    gait: Gait | None = None

    def __post_init__(self) -> None:
        check_choice("physics", self.physics, PHYSICS)
        check_choice("scenario", self.scenario, SCENARIOS)
        check_choice("difficulty", self.difficulty, DIFFICULTIES)
        if self.stones is not None:
            # A path, the JSON mapping or the dataclass fields (EnvSpec.to_json) too.
            try:
                self._set("stones", StoneSequence.coerce(self.stones))
            except StoneSpecError as err:
                raise ValueError(f"stones: {err}") from None
        for name, cls in (("gait", Gait), ("random_stone_config", RandomStoneConfig)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise ValueError(f"{name} must be a {cls.__name__} or None, "
                                 f"got {type(value).__name__}")
        if self.n_stones is not None:
            self._set("n_stones", check_int("n_stones", self.n_stones, minimum=1))
        if self.stones is None and self.scenario in ("paper", "paper-jitter"):
            n_paper = len(paper_stones())
            if self.n_stones is None or self.n_stones > n_paper:
                raise ValueError(f"scenario {self.scenario!r} has {n_paper} stones: n_stones "
                                 f"must be 1..{n_paper}, got {self.n_stones!r}")
        self._set("payload_range", check_payload_range(self.payload_range))
        self._set("payload_offset_range",
                  check_range("payload_offset_range", self.payload_offset_range))
        for name in ("observe_payload", "render_overlay"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        self._set("preview", check_int("preview", self.preview, minimum=0))
        for name in WEIGHT_NAMES:
            self._set(name, check_number(name, getattr(self, name), minimum=0.0))
        self._set("reset_noise_scale", check_number("reset_noise_scale", self.reset_noise_scale,
                                                    minimum=0.0, maximum=0.5))
        self._set("friction", check_number("friction", self.friction, minimum=0.0, strict=True))
        self._set("control_dt", check_number("control_dt", self.control_dt, minimum=0.0,
                                             maximum=0.01, strict=True))
        if self.physics == "mujoco":
            ratio = self.control_dt / PHYSICS_TIMESTEP
            if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(f"control_dt must be a multiple of the {PHYSICS_TIMESTEP} s "
                                 f"physics timestep for physics='mujoco', got {self.control_dt}")
        self._set("min_step_time", check_number("min_step_time", self.min_step_time,
                                                minimum=0.0))
        if self.render_mode is not None:
            check_choice("render_mode", self.render_mode, RENDER_MODES)
        for name in ("width", "height"):
            self._set(name, check_int(name, getattr(self, name), minimum=1,
                                      maximum=MAX_IMAGE_SIZE))

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    @property
    def unbounded(self) -> bool:
        """Whether the stone sequence grows without end (no fixed stones, no count)."""
        return self.stones is None and self.n_stones is None

    @property
    def weights(self) -> dict[str, float]:
        """Reward weight name -> value, in the order of the reward terms."""
        return {name: getattr(self, name) for name in WEIGHT_NAMES}

    def kwargs(self) -> dict[str, Any]:
        """The configuration as the environment's keyword arguments."""
        return {f.name: getattr(self, f.name) for f in fields(self)}
