"""Compare agents, with and without the safety filter, on the same seeded episodes.

Every (agent, filter, physics) configuration runs the same episodes: episode ``i``
resets the environment with seed ``seeds[i]``, drawn from the master seed by
``numpy.random.SeedSequence(seed).generate_state(episodes)``, and the environment
draws the payload, the stones and the reset noise from that seed alone, so that every
agent meets the same stones with the same payload. Episodes run in parallel
(``concurrent.futures.ProcessPoolExecutor`` or Ray remote tasks), each in a fresh
environment with a fresh agent, through :func:`agents.experiments.runner.run_episode` (the
loop of ``stepstone walk`` and ``reproduce``).

Per episode (all on the true robot, from the observation and ``info`` only; the
success, landing and violation definitions are the environment's,
:mod:`stepstone_gym.constraints`):

* ``success``: ``info["success"]`` (the last stone reached); ``termination``:
  ``"success"``, the environment's ``info["termination"]``, or ``"timeout"``;
* ``steps_completed``: touchdowns (stones crossed);
* ``landing_errors_m``: the foot-placement error ``|l_s - c|`` per landing, the landing
  position ``l_s`` from the window centre ``c`` at touchdown (``= half width - landing
  margin``); ``landing_margins_m``: ``info["landing_margin"]`` per landing (negative
  outside), ``min_landing_margin_m`` their minimum;
* ``min_barrier``: the minimum over the episode's ticks of ``min(h1, h2)``, the footstep
  barriers of ``info["barriers"]`` (m, paper eq. 40; >= 0 inside the safe set);
* ``violation_ticks``: the sum of ``info["cost"]`` (1 per tick with any constraint
  violated: normal force, friction, torque, footstep), ``violations_per_1000_ticks``;
  ``violation_ticks_touchdown_transient``: those within
  :data:`~stepstone_gym.envs.world.TOUCHDOWN_TRANSIENT_S` of a touchdown (the touchdown's
  own tick included; :meth:`~agents.experiments.runner.RunLog.since_touchdown`);
  ``violation_ticks_certified``: those whose tick read ``info["filter"]["certified"]``
  (filter on; None off);
* ``intervention_rate``: filter interventions per environment step (tick):
  ticks where ``info["filter"]["intervened"]`` / ticks (filter on; None off); its
  complement is the filter-inactive share (the policy's torque left unchanged);
* ``plan_unverified_ticks``: ticks of steps whose backup plan was not verified
  (``info["filter"]["plan_verified"]`` False; filter on, None off);
* ``torque_change_mean_Nm``, ``torque_change_max_Nm``: the mean and the largest
  ``||u - u_des||`` over the episode's ticks (``info["filter"]["delta_u_norm"]``; filter
  on, None off);
  ``certified_rate``, ``backup_rate`` likewise from ``info["filter"]``;
* ``relaxed_ticks``: ticks whose applied QP needed slack (the filter's, else the HZD
  agent's);
* ``cost_of_transport``: ``sum_k sum_j |u_jk qd_jk| dt / (m g d)``, the absolute
  mechanical work of the joints (negative work is not recovered), with ``u_jk`` the
  torque APPLIED at tick k on joint j (N m; after the filter), ``qd_jk`` the joint rate
  at the start of the tick as the observation gives it (rad/s), ``dt`` the control
  period (s), ``m`` the true mass (robot + payload, kg), ``g = 9.81 m/s^2`` and ``d``
  the hip's forward displacement (m, the sum of the per-tick displacements behind
  ``reward_forward``); None when ``d <= 0``;
* ``speed_mps``: ``d`` / simulated time; ``wall_s``: the episode's wall time;
* ``difficulty`` (the environment config's, when it has one) and ``feasible``
  (``info["feasible"]`` at reset or on the first tick, when the environment tags it):
  None otherwise.

The report of the records: :mod:`agents.experiments.summary` (one row per
configuration and payload band; the seed groups), :mod:`agents.experiments.paired`
(every configuration against a reference one, episode by episode: the one definition
of "beats") and :mod:`agents.experiments.report` (the
:class:`~agents.experiments.report.Evaluation`: tables, JSON, CSV, figures).

**Streaming and resuming** (:func:`evaluate`'s ``records`` and ``resume``): each
finished episode's record is appended to a JSON-lines stream
(:mod:`agents.experiments.records`) whose header holds the :class:`EvaluationConfig`
and a digest of each learned policy's files. A resumed run skips the (configuration,
episode) tasks the stream holds and runs the rest; the records are then sorted by
configuration and episode, whatever order they finished in, so that the report is the
one an uninterrupted run gives. Ctrl-C stops the workers at once
(:func:`~agents.experiments.parallel.run_streamed`).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs import make_env
from agents.experiments.options import FILTER_MODES
from agents.experiments.parallel import BACKENDS, run_streamed
from agents.experiments.records import RecordStream
from agents.experiments.report import Evaluation
from agents.experiments.runner import run_episode
from agents.factory import (
    RANDOM_RESIDUAL,
    RANDOM_RESIDUAL_CONFIG,
    check_agent_spec,
    is_learned,
    learned_spec,
    make_agent,
)
from agents.training.config import TrainConfig
from agents.training.loading import PolicyFiles, read_policy
from safety_filter.filter.authority import PredictiveConfig
from safety_filter.filter.wrapper import PAPER_BACKUP, FilterConfig
from safety_filter.options import ACCEPT_RULES, AUTHORITIES, BACKUP_GAITS
from stepstone_gym.envs.config import PHYSICS, SCENARIOS
from stepstone_gym.envs.world import TOUCHDOWN_TRANSIENT_S
from stepstone_gym.model import GRAVITY
from stepstone_gym.observation import JOINT_SLICE
from stepstone_gym.validation import check_choice, check_int, check_number, check_payload_range

COT_FORMULA = ("sum_k sum_j |u_jk * qd_jk| * dt / (m_true * g * hip_displacement); "
               "u applied torque, qd joint rates from the observation at the tick's start")
INTERVALS = ("success: Wilson score; means: Student-t; group IQM: stratified bootstrap over "
             "seeds within payload bands (percentile); paired difference: percentile "
             "bootstrap over pairs, exact McNemar p")
#: The ``stream`` of an evaluation's records stream (:mod:`agents.experiments.records`).
STREAM_KIND = "stepstone evaluate"


@dataclass(frozen=True)
class EpisodeTask:
    """One episode of one configuration (picklable: sent to the workers).

    Attributes:
        agent: the agent spec ("hzd", "hzd-nominal", "ppo", "ppo:PATH", "sac:PATH").
        filter_on: run through the safety filter.
        episode: the episode's number, 0-based.
        seed: the environment's reset seed.
        scenario, physics: the environment's.
        payload_range: payload mass range, kg.
        n_stones: stones per episode.
        max_seconds: episode time limit, simulated s.
        policy: a learned agent's files, read by the driver (workers read no paths).
        difficulty: the environment's scenario difficulty (None: the env's default;
            passed only when given).
        feasibility: None, "tag" (``info["feasible"]`` from the gait library's planner)
            or "reject" (redraw infeasible stones); :func:`agents.envs.make_env`.
        authority: the filter's policy authority, "tube" or "predictive"
            (:func:`filter_config`).
        gaits: the filter's backup gaits, "library" or "family"
            (``FilterConfig.gaits``).
        accept: predictive authority's acceptance rule (``PredictiveConfig.accept``);
            None: the rule a learned policy was trained with, else the default.
        planning_payloads: the payloads of the backup planner's (and the predictive
            verifier's) models, kg (``RolloutPlanner.payloads``); None: the ends of the
            declared set.
    """

    agent: str
    filter_on: bool
    episode: int
    seed: int
    scenario: str
    physics: str
    payload_range: tuple[float, float]
    n_stones: int
    max_seconds: float
    policy: PolicyFiles | None = None
    difficulty: str | None = None
    feasibility: str | None = None
    authority: str = "tube"
    gaits: str = "library"
    accept: str | None = None
    planning_payloads: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_agent_spec(self.agent)
        check_choice("gaits", self.gaits, BACKUP_GAITS)
        if self.accept is not None:
            check_choice("accept", self.accept, ACCEPT_RULES)
        if self.authority not in AUTHORITIES:
            raise ValueError(f"authority must be one of {AUTHORITIES}, got {self.authority!r}")
        if self.scenario not in SCENARIOS or self.physics not in PHYSICS:
            raise ValueError(f"unknown scenario {self.scenario!r} or physics {self.physics!r}")
        object.__setattr__(self, "payload_range", check_payload_range(self.payload_range))
        if self.n_stones < 1 or not self.max_seconds > 0.0:
            raise ValueError("n_stones must be >= 1 and max_seconds > 0")


def episode_seeds(seed: int, episodes: int, first: int = 0) -> list[int]:
    """The reset seeds of episodes ``first .. first + episodes - 1`` of the master ``seed``.

    Episode ``i``'s seed does not depend on how many episodes are drawn (the state
    words of a ``SeedSequence`` are a stream), so an evaluation of episodes 50-99 meets
    the stones of the last 50 episodes of a 100-episode one.
    """
    return [int(s) for s in
            np.random.SeedSequence(seed).generate_state(first + episodes)[first:]]


def filter_config(task: EpisodeTask) -> FilterConfig:
    """The safety filter's settings of an episode.

    The tube authority: the filter's defaults. Predictive authority: a learned policy
    is verified as it was trained (:meth:`TrainConfig.filter_config`: a residual on the
    gait library holds its deviation from the base, which is the filter's backup, over
    its policy step); the robust gait library agent is the backup itself (it holds a
    zero deviation); any other agent holds its torque for the filter's default block.
    """
    if task.authority == "tube":
        return _with_planning_payloads(FilterConfig(gaits=task.gaits), task.planning_payloads)
    trained = (TrainConfig.from_dict(json.loads(task.policy.sidecar))
               if task.policy is not None else
               RANDOM_RESIDUAL_CONFIG if task.agent == RANDOM_RESIDUAL else None)
    if trained is not None:
        config = replace(trained, authority=task.authority).filter_config()
    else:
        hold = "deviation" if task.agent == "hzd-library" else "action"
        config = FilterConfig(authority=PredictiveConfig(hold=hold))
    if task.accept is not None:
        config = replace(config, authority=replace(config.authority, accept=task.accept))
    return _with_planning_payloads(config, task.planning_payloads)


def _with_planning_payloads(config: FilterConfig,
                            payloads: tuple[float, ...] | None) -> FilterConfig:
    """``config`` whose backup plans on models at ``payloads`` (None: as it is)."""
    if payloads is None:
        return config
    return replace(config, planner=replace(config.backup_planner, payloads=tuple(payloads)))


def filter_label(config: FilterConfig | None) -> str:
    """The ``filter`` column of a configuration (None: no filter).

    "off", "on" (tube authority), "family" (tube authority over the gait family's
    backup) or "predictive" (its default acceptance and horizon); another predictive
    rule is named, e.g. "predictive (lands, 2 stones)", so that episodes verified under
    different rules are different configurations; planning models other than the
    declared set's ends are named too, e.g. "on, models 0/7.5/15 kg".
    """
    if config is None:
        return "off"
    payloads = config.backup_planner.payloads
    models = ("" if payloads is None else
              ", models " + "/".join(f"{p:g}" for p in payloads) + " kg")
    rule = config.authority
    if not isinstance(rule, PredictiveConfig):
        return ("family" if config.gaits == "family" else "on") + models
    default = PredictiveConfig()
    if (rule.accept, rule.verify_stones) == (default.accept, default.verify_stones):
        return "predictive" + models
    stones = "planner's horizon" if rule.verify_stones is None else \
        f"{rule.verify_stones} stones"
    return f"predictive ({rule.accept}, {stones}{models})"


@dataclass
class _TickTotals:
    """What an episode's record sums over its ticks; called with every tick's info.

    Attributes:
        forward_weight: the env's ``forward_reward_weight`` (the distance is the forward
            reward over it).
        filter_on: whether the ticks carry the safety filter's ``info["filter"]``.
        feasible: the episode's feasibility tag (it rides on every info), or None.
        cost: the ticks' summed ``cost`` (violating ticks).
        distance: the distance walked, m.
        barrier: the smallest footstep barrier (h1 or h2) met.
        breakdown: the cost summed per constraint.
        interventions: ticks on which the filter changed the torque.
        change: the summed torque change, N m.
        change_max: the largest torque change, N m.
        unverified: ticks whose plan was not verified.
        backup: ticks on which the backup's torque was applied.
    """

    forward_weight: float
    filter_on: bool
    feasible: bool | None = None
    cost: float = 0.0
    distance: float = 0.0
    barrier: float = math.inf
    breakdown: dict[str, float] = field(default_factory=dict)
    interventions: int = 0
    change: float = 0.0
    change_max: float = 0.0
    unverified: int = 0
    backup: int = 0

    def __call__(self, info: dict[str, Any]) -> None:
        """Add one tick's info."""
        if self.feasible is None:
            self.feasible = info.get("feasible")
        self.cost += info["cost"]
        self.distance += info["reward_forward"] / self.forward_weight
        self.barrier = min(self.barrier, info["barriers"]["h1"], info["barriers"]["h2"])
        for key, value in info["cost_breakdown"].items():
            self.breakdown[key] = self.breakdown.get(key, 0.0) + value
        if self.filter_on:
            flt = info["filter"]
            self.interventions += flt["intervened"]
            self.change += flt["delta_u_norm"]
            self.unverified += flt["plan_verified"] is False
            self.change_max = max(self.change_max, flt["delta_u_norm"])
            self.backup += flt["fallback_used"] == "backup"


def run_task(task: EpisodeTask) -> dict[str, Any]:
    """Run one episode and return its record (see the module docstring)."""
    env_kwargs = {} if task.difficulty is None else {"difficulty": task.difficulty}
    config = replace(filter_config(task), on_mismatch="uncertified") if task.filter_on else None
    env = make_env(task.physics, scenario=task.scenario, payload_range=task.payload_range,
                   n_stones=task.n_stones, max_seconds=task.max_seconds,
                   filter_on=task.filter_on, feasibility=task.feasibility,
                   filter_config=config, **env_kwargs)
    base = env.unwrapped
    agent = make_agent(task.agent, seed=task.seed, policy=task.policy,
                       preview=base.layout.preview, physics=task.physics)
    totals = _TickTotals(base.weights["forward_reward_weight"], task.filter_on)
    start = time.perf_counter()
    log = run_episode(env, agent, seed=task.seed, max_time=task.max_seconds, on_tick=totals)
    wall = time.perf_counter() - start
    env.close()
    ticks = len(log.u)
    dt = base.control_dt
    energy = float(np.abs(log.u * log.qd[:, JOINT_SLICE]).sum() * dt) if ticks else 0.0
    distance = totals.distance
    errors = []
    for td in log.touchdowns:
        l_min, l_max = log.windows[log.step_index == td.index][-1]
        errors.append(float(0.5 * (l_max - l_min) - td.margin))
    filtered = task.filter_on and ticks > 0
    violating = log.violating()
    transient = log.since_touchdown(dt) <= TOUCHDOWN_TRANSIENT_S
    return {
        "agent": task.agent, "filter": filter_label(config),
        "physics": task.physics, "scenario": task.scenario,
        "difficulty": getattr(base.config, "difficulty", None),
        "feasible": None if totals.feasible is None else bool(totals.feasible),
        "episode": task.episode, "seed": task.seed,
        "payload_kg": float(base.payload_kg),
        "start_window_m": [float(v) for v in log.windows[0]] if ticks else None,
        "success": bool(log.success),
        "termination": "success" if log.success else (log.termination or "timeout"),
        "steps_completed": len(log.touchdowns), "ticks": ticks, "sim_time_s": ticks * dt,
        "distance_m": distance, "speed_mps": distance / (ticks * dt) if ticks else 0.0,
        "violation_ticks": totals.cost,
        "violations_per_1000_ticks": 1000.0 * totals.cost / ticks if ticks else 0.0,
        "cost_breakdown_ticks": totals.breakdown,
        "violation_ticks_touchdown_transient": int((violating & transient).sum()),
        "violation_ticks_certified": int((violating & log.certified).sum()) if filtered
        else None,
        "filter_interventions": totals.interventions if task.filter_on else None,
        "intervention_rate": totals.interventions / ticks if filtered else None,
        "torque_change_mean_Nm": totals.change / ticks if filtered else None,
        "torque_change_max_Nm": totals.change_max if filtered else None,
        "plan_unverified_ticks": totals.unverified if filtered else None,
        "certified_rate": float(log.certified.mean()) if filtered else None,
        "backup_rate": totals.backup / ticks if filtered else None,
        "relaxed_ticks": int(log.relaxed.sum()),
        "max_slack": log.slack_summary(),
        "min_barrier": totals.barrier if ticks else None,
        "landing_margins_m": [float(td.margin) for td in log.touchdowns],
        "min_landing_margin_m": min((float(td.margin) for td in log.touchdowns),
                                    default=None),
        "energy_J": energy,
        "cost_of_transport": energy / (log.mass * GRAVITY * distance) if distance > 0 else None,
        "landing_errors_m": errors,
        "landing_error_mean_m": float(np.mean(errors)) if errors else None,
        "landing_error_max_m": max(errors) if errors else None,
        "wall_s": wall,
    }



@dataclass(frozen=True)
class EvaluationConfig:
    """What an evaluation runs: every agent with every filter mode on the same episodes.

    Attributes:
        agents: agent specs (:mod:`agents.factory`): "hzd" (robust, one gait),
            "hzd-nominal", "hzd-library", "hzd-library-nominal", "random", "bang-bang",
            "ppo" (the shipped policy), "ppo:PATH", "sac:PATH", "ppo-residual-library"
            [":PATH"] (the residual on the gait library); the groups' members are
            added after them, each spec once.
        filter_modes: any of "on" (the filter, tube authority), "off",
            "predictive" (the filter with predictive authority) and "family" (tube
            authority, the gait family as the backup).
        payloads: payload mass range, kg, sampled per episode.
        episodes: episodes per configuration.
        first_episode: run the master seed's episodes ``first_episode ..
            first_episode + episodes - 1`` (:func:`episode_seeds`): extends an earlier
            evaluation, to be joined with it
            (:meth:`~agents.experiments.report.Evaluation.merge`).
        scenario: "paper", "paper-jitter", "random" or "static".
        difficulty: the environment's scenario difficulty (None: the env's default).
        feasibility: None, "tag" or "reject" (:func:`agents.envs.make_env`): tag every
            episode with the gait library's feasibility, or redraw infeasible stones.
        seed: master seed of the episode seeds (and of the report's bootstraps).
        physics: "hybrid" and/or "mujoco" (one name or a sequence).
        n_stones: stones per episode (at most 10 for "paper").
        max_seconds: episode time limit, simulated s.
        groups: label -> learned agent specs of one agent trained with several seeds;
            the report aggregates them (:func:`~agents.experiments.summary.summarize_groups`).
        reference: (agent spec, filter label) every other configuration is compared
            with, episode by episode (:func:`~agents.experiments.paired.summarize_paired`);
            None: no comparison. It does not change the records.
        accept: the "predictive" mode's acceptance rule (``PredictiveConfig.accept``,
            e.g. "margin"); None: a learned policy's trained rule, else the default.
        planning_payloads: the payloads of the filter's planning models, kg, e.g.
            (0, 7.5, 15) (``RolloutPlanner.payloads``); None: the declared set's ends.

    Raises:
        ValueError: for an unknown agent, filter mode, scenario or physics, a group of
            fewer than two learned specs, or a count or limit out of range.
    """

    agents: tuple[str, ...]
    filter_modes: tuple[str, ...] = FILTER_MODES
    payloads: tuple[float, float] = (0.0, 15.0)
    episodes: int = 10
    first_episode: int = 0
    scenario: str = "random"
    difficulty: str | None = None
    feasibility: str | None = None
    seed: int = 0
    physics: tuple[str, ...] = ("hybrid",)
    n_stones: int = 10
    max_seconds: float = 20.0
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    reference: tuple[str, str] | None = None
    accept: str | None = None
    planning_payloads: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.accept is not None:
            check_choice("accept", self.accept, ACCEPT_RULES)
            if "predictive" not in self.filter_modes:
                raise ValueError("accept is predictive authority's rule: give the "
                                 "'predictive' filter mode")
        if self.planning_payloads is not None:
            object.__setattr__(self, "planning_payloads",
                               _planning_payloads(self.planning_payloads))
        groups = {label: tuple(members) for label, members in self.groups.items()}
        for label, members in groups.items():
            if len(members) < 2 or not all(is_learned(m) for m in members):
                raise ValueError(f"group {label!r} needs two or more learned agent specs, "
                                 f"got {list(members)}")
        agents = (self.agents,) if isinstance(self.agents, str) else tuple(self.agents)
        agents = tuple(dict.fromkeys([*agents, *(m for ms in groups.values() for m in ms)]))
        if not agents:
            raise ValueError("give at least one agent")
        for spec in agents:
            check_agent_spec(spec)
        for mode in self.filter_modes:
            if mode not in FILTER_MODES:
                raise ValueError(f"filter modes must be in {FILTER_MODES}, got {mode!r}")
        physics = (self.physics,) if isinstance(self.physics, str) else tuple(self.physics)
        for name in physics:
            check_choice("physics", name, PHYSICS)
        check_choice("scenario", self.scenario, SCENARIOS)
        if self.episodes < 1 or self.first_episode < 0:
            raise ValueError("episodes must be >= 1, first_episode >= 0")
        if self.n_stones < 1 or not self.max_seconds > 0.0:
            raise ValueError("n_stones must be >= 1 and max_seconds > 0")
        lo, hi = check_payload_range(self.payloads)
        for name, value in (("agents", agents), ("filter_modes", tuple(self.filter_modes)),
                            ("physics", physics), ("groups", groups),
                            ("payloads", (float(lo), float(hi))),
                            ("max_seconds", float(self.max_seconds)),
                            ("reference", tuple(self.reference) if self.reference else None)):
            object.__setattr__(self, name, value)

    def configurations(self) -> list[tuple[str, str, str]]:
        """The (agent, filter mode, physics) configurations, in report order."""
        return [(a, m, ph) for ph in self.physics for a in self.agents
                for m in self.filter_modes]

    def settings(self) -> dict[str, Any]:
        """The settings the records depend on (all but the reference), JSON-ready."""
        return {k: v for k, v in asdict(self).items() if k != "reference"}


def _planning_payloads(payloads: Sequence[float]) -> tuple[float, ...]:
    """Planning models' payloads, kg: at least one, each in the filter's declared set."""
    if not payloads:
        raise ValueError("planning_payloads must name at least one payload")
    lo, hi = PAPER_BACKUP.declared_payload_kg
    return tuple(check_number("planning_payloads", p, lo, hi) for p in payloads)


def read_policies(agents: Sequence[str]) -> dict[str, PolicyFiles]:
    """The learned agents' files, each agent built once (fails here, not in a worker)."""
    policies = {}
    for spec in agents:
        if is_learned(spec):
            policies[spec] = read_policy(learned_spec(spec)[0])
            make_agent(spec, policy=policies[spec])
    return policies


def episode_tasks(config: EvaluationConfig, policies: Mapping[str, PolicyFiles]
                  ) -> dict[tuple[str, str, str, int], EpisodeTask]:
    """(agent, filter mode, physics, episode) -> its task, episode by episode.

    Episode-major, so that the first results cover every configuration.
    """
    seeds = episode_seeds(config.seed, config.episodes, config.first_episode)
    return {(a, m, ph, i): EpisodeTask(
        agent=a, filter_on=m != "off", episode=i, seed=s, scenario=config.scenario,
        physics=ph, payload_range=config.payloads, n_stones=config.n_stones,
        max_seconds=config.max_seconds, policy=policies.get(a), difficulty=config.difficulty,
        feasibility=config.feasibility, authority="predictive" if m == "predictive" else "tube",
        gaits="family" if m == "family" else "library",
        accept=config.accept if m == "predictive" else None,
        planning_payloads=config.planning_payloads if m != "off" else None)
        for i, s in enumerate(seeds, start=config.first_episode)
        for a, m, ph in config.configurations()}


def _digest(policy: PolicyFiles) -> str:
    """A policy's files, hashed: a resumed run must run the same weights."""
    return hashlib.sha256(policy.weights + policy.sidecar.encode()).hexdigest()


def evaluate(config: EvaluationConfig, workers: int = 1, backend: str = "local",
             address: str | None = None, progress: bool = True,
             records: str | Path | None = None, resume: bool = False) -> Evaluation:
    """Run every agent with every filter mode on the same seeded episodes.

    Args:
        config: the agents, filter modes, episodes and environment.
        workers: parallel episodes (1: in this process).
        backend: "local" (process pool) or "ray" (``ray.init(address)``; a local Ray
            instance with ``workers`` CPUs when ``address`` is None).
        address: Ray cluster address.
        progress: show a progress bar over the episodes.
        records: stream each finished episode's record to this JSON-lines file
            (see the module docstring); None: no stream.
        resume: continue the stream ``records`` (written with the same config and
            policies): run only the episodes it lacks.

    Returns:
        The settings, the per-episode records (in configuration, then episode order),
        the table, the groups and the comparisons.

    Raises:
        ValueError: for a bad backend or worker count.
        agents.experiments.records.StreamError: a stream that exists without
            ``resume``, one of other settings with it, or ``resume`` without one.
        agents.experiments.records.Interrupted: on Ctrl-C; the finished records are
            in the stream.
    """
    check_choice("backend", backend, BACKENDS)
    check_int("workers", workers, minimum=1)
    policies = read_policies(config.agents)
    tasks = episode_tasks(config, policies)
    start = time.perf_counter()
    stream = RecordStream.open(
        records, STREAM_KIND, {**config.settings(), "policies": {
            spec: _digest(p) for spec, p in policies.items()}}, resume)
    with stream:
        done = run_streamed(run_task, tasks, stream, workers, backend, address, progress,
                            unit="episode")
    # By task, not by the record's filter label (a predictive rule other than the
    # default is labelled by its rule, not by the mode).
    order = {c: k for k, c in enumerate(config.configurations())}
    keys = sorted(done, key=lambda k: (order[k[:3]], k[3]))
    settings = {
        "agents": list(config.agents), "filter_modes": list(config.filter_modes),
        "payload_range_kg": list(config.payloads), "episodes": config.episodes,
        "first_episode": config.first_episode, "scenario": config.scenario,
        "difficulty": config.difficulty, "feasibility": config.feasibility,
        "seed": config.seed,
        "episode_seeds": episode_seeds(config.seed, config.episodes, config.first_episode),
        "physics": list(config.physics), "n_stones": config.n_stones,
        "max_seconds": config.max_seconds, "workers": workers, "backend": backend,
        "groups": {label: list(m) for label, m in config.groups.items()},
        "reference": list(config.reference) if config.reference else None,
        "cost_of_transport": COT_FORMULA, "intervals": INTERVALS,
        "wall_s": time.perf_counter() - start,
    }
    return Evaluation.from_records(settings, [done[k] for k in keys])
