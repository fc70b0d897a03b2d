"""The configuration of one training run (also the JSON sidecar of a saved policy)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any

from safety_filter.options import ACCEPT_RULES, AUTHORITIES, CONTROLLERS
from stepstone_gym.options import DEFAULT_PREVIEW, DIFFICULTIES, SCENARIOS
from stepstone_gym.validation import check_choice, check_int, check_number, check_payload_range

if TYPE_CHECKING:
    from safety_filter.filter.wrapper import FilterConfig

ALGOS = ("ppo", "sac")
MODES = ("residual", "direct")
#: The agent a residual policy corrects: the HZD agent on one gait, or the gait library.
BASES = ("hzd", "library", "family")
#: Fields a resumed run may change: only how long it runs.
RESUMABLE_CHANGES = ("steps",)


@dataclass(frozen=True)
class TrainConfig:
    """One training run (also the JSON sidecar of the saved policy).

    Attributes:
        algo: "ppo" or "sac".
        mode: "residual" (correction of the base agent's torque) or "direct" (the
            policy alone).
        filter_on: train through the safety filter.
        authority: the filter's policy authority, "tube" or "predictive"
            (:class:`~safety_filter.filter.wrapper.FilterConfig`; :meth:`filter_config`).
        verify_stones, accept: predictive authority's verification horizon (None: the
            backup planner's) and acceptance rule ("ratchet" or "lands").
        steps: policy steps in total (each ``repeat`` ticks), all envs together.
        n_envs: parallel environments (> 1: one subprocess each).
        seed: seeds the model and the environments (env i: seed + i).
        repeat: ticks per policy step (policy rate 1 kHz / repeat).
        residual_scale: largest residual, normalized torque (x 150 N m).
        base: the residual's base agent, "hzd" (one gait) or "library" (the gait
            library, planning gaits at step starts).
        hzd: the base agent's QP, "robust" or "nominal".
        physics, scenario, difficulty: the environment's (``difficulty`` for
            "random": :mod:`stepstone_gym.scenarios`).
        payload_range: payload mass range, kg.
        n_stones: stones per episode, None = unbounded.
        max_seconds: episode time limit, simulated s.
        preview: the environment's stone preview (the policy's observation length; a
            sidecar without it is a policy of v0's 24 entries: preview 0).
        n_steps: PPO rollout length per env, policy steps (also the progress log's
            period, ``n_steps * n_envs`` policy steps, for both algorithms).
        learning_rate: optimizer step size.
        gamma: discount per policy step.
        log_std_init: initial log standard deviation of the Gaussian policy.
        checkpoint_every: policy steps between checkpoints (all envs together).
        eval_every: policy steps between evaluations on held-out episodes (0: none).
        eval_episodes: episodes per evaluation (filter on, deterministic policy).
    """

    algo: str = "ppo"
    mode: str = "residual"
    filter_on: bool = True
    authority: str = "tube"
    verify_stones: int | None = None
    accept: str = "ratchet"
    steps: int = 100_000
    n_envs: int = 2
    seed: int = 0
    repeat: int = 10
    residual_scale: float = 0.1
    base: str = "hzd"
    hzd: str = "robust"
    physics: str = "hybrid"
    scenario: str = "random"
    difficulty: str = "medium"
    payload_range: tuple[float, float] = (0.0, 15.0)
    n_stones: int | None = None
    max_seconds: float = 10.0
    n_steps: int = 512
    learning_rate: float = 3e-4
    gamma: float = 0.99
    log_std_init: float = -1.0
    checkpoint_every: int = 20_000
    preview: int = DEFAULT_PREVIEW
    eval_every: int = 20_000
    eval_episodes: int = 10

    def __post_init__(self) -> None:
        for name, choices in (("algo", ALGOS), ("mode", MODES), ("base", BASES),
                              ("hzd", CONTROLLERS), ("scenario", SCENARIOS),
                              ("difficulty", DIFFICULTIES), ("authority", AUTHORITIES),
                              ("accept", ACCEPT_RULES)):
            check_choice(name, getattr(self, name), choices)
        for name in ("steps", "n_envs", "repeat", "n_steps", "checkpoint_every",
                     "eval_episodes"):
            object.__setattr__(self, name, check_int(name, getattr(self, name), minimum=1))
        object.__setattr__(self, "eval_every", check_int("eval_every", self.eval_every,
                                                         minimum=0))
        object.__setattr__(self, "seed", check_int("seed", self.seed))
        if self.verify_stones is not None:
            object.__setattr__(self, "verify_stones", check_int(
                "verify_stones", self.verify_stones, minimum=1))
        if self.n_stones is not None:
            object.__setattr__(self, "n_stones", check_int("n_stones", self.n_stones,
                                                           minimum=1))
        object.__setattr__(self, "payload_range", check_payload_range(self.payload_range))
        object.__setattr__(self, "preview", check_int("preview", self.preview, minimum=0))
        for name, maximum in (("residual_scale", 2.0), ("max_seconds", None),
                              ("learning_rate", None)):
            object.__setattr__(self, name, check_number(name, getattr(self, name), minimum=0.0,
                                                        maximum=maximum, strict=True))
        object.__setattr__(self, "gamma", check_number("gamma", self.gamma, minimum=0.0,
                                                       maximum=1.0, strict=True))
        object.__setattr__(self, "log_std_init", check_number("log_std_init",
                                                              self.log_std_init))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """The configuration from a sidecar dictionary (unknown keys are ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {"preview": 0, **{k: v for k, v in data.items() if k in names}}
        if "payload_range" in kw:
            kw["payload_range"] = tuple(kw["payload_range"])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dictionary (the inverse of :meth:`from_dict`)."""
        return dict(asdict(self), payload_range=list(self.payload_range))

    def changed(self, other: TrainConfig) -> list[str]:
        """The fields, other than :data:`RESUMABLE_CHANGES`, where ``other`` differs.

        A resumed run must be the same run: a checkpoint continues only under the
        configuration it was trained with, except for its length.
        """
        return [f.name for f in fields(self) if f.name not in RESUMABLE_CHANGES
                and getattr(self, f.name) != getattr(other, f.name)]

    def filter_config(self) -> FilterConfig:
        """The safety filter's settings of this run's environments.

        With predictive authority, a residual on the gait library holds its correction
        of the base's torque over a policy step (the base is the filter's backup: the
        same library, plans shared), so the filter verifies that deviation; any other
        policy holds its torque (:attr:`PredictiveConfig.hold`).
        """
        # The filter's solvers: imported on use.
        from safety_filter.filter.authority import PredictiveConfig
        from safety_filter.filter.wrapper import FilterConfig

        if self.authority == "tube":
            return FilterConfig()
        residual_on_backup = self.mode == "residual" and self.base == "library"
        return FilterConfig(authority=PredictiveConfig(
            hold="deviation" if residual_on_backup else "action", verify_ticks=self.repeat,
            verify_stones=self.verify_stones, accept=self.accept))

    def policy_kwargs(self) -> dict[str, Any]:
        """The SB3 policy's architecture (training and loading build the same network)."""
        return {"net_arch": [64, 64], "log_std_init": self.log_std_init}
