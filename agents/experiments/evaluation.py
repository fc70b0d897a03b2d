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
* ``intervention_rate``: filter interventions per environment step (tick):
  ticks where ``info["filter"]["intervened"]`` / ticks (filter on; None off);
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

The report (:func:`summarize`) has one row per configuration (agent, filter, physics,
scenario, and difficulty and feasibility when the records carry them) and payload band
(``"all"`` and 0-5, 5-10, 10-15 kg: ``[lo, hi)``, the last band closed): episodes,
successes with the 95 % Wilson score interval, termination counts, the mean of each
per-episode value with its 95 % Student-t half width (:mod:`agents.experiments.stats`),
the mean and max foot-placement error over all landings, and the minimum barrier and
landing margins. For a learned agent trained with several seeds
(:func:`evaluate`'s ``groups``), :func:`summarize_groups` aggregates the per-seed
success rates by their interquartile mean with a stratified bootstrap interval
(Agarwal et al. 2021: runs = the policies, tasks = the payload bands).

**Comparisons** (:func:`summarize_paired`): every configuration against a reference
one (by default the gait library through the filter), episode by episode. Two records
are a pair when they have the same reset seed in the same physics, scenario and
difficulty, hence the same stones and payload (checked). Per comparison: the pairs,
the four counts (both succeed, only the agent, only the reference, neither), the
paired difference of the success rates with its 95 % percentile bootstrap interval
over the pairs, and the exact McNemar p-value of the discordant pairs
(:func:`~agents.experiments.stats.mcnemar_exact`). This is the one definition of
"beats" in this project: an agent **beats** the reference (verdict ``"better"``) when
it succeeds alone on more pairs than the reference does and the exact McNemar test
rejects equal success at :data:`PAIRED_ALPHA` (two-sided); ``"worse"`` the other way
round, ``"no difference"`` otherwise. Pairing removes the episodes' own difficulty
from the comparison (a hard draw is hard for both), which unpaired intervals on
the two success rates do not: two overlapping Wilson intervals can still be a
significant paired difference, and the other way round. Beside success, each
comparison gives the paired mean difference (agent minus reference) of a few
per-episode values (:data:`PAIRED_METRICS`) with its 95 % percentile bootstrap
interval over the pairs: stones crossed over every pair, and the cost of transport,
the mean foot-placement error and the smallest landing margin over the pairs both
succeed in. They describe how two gaits differ where success ties (on medium stones
every agent succeeds on every episode); they do not enter the verdict.
"""

from __future__ import annotations

import bisect
import csv
import json
import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.envs import make_env
from agents.experiments.options import DEFAULT_REFERENCE, FILTER_MODES
from agents.experiments.parallel import BACKENDS, parallel_map
from agents.experiments.runner import run_episode
from agents.experiments.stats import (
    bootstrap_interval,
    iqm,
    mcnemar_exact,
    stratified_bootstrap_interval,
    t_interval,
    wilson_interval,
)
from agents.experiments.tables import format_table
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
from safety_filter.wrapper import AUTHORITIES, FilterConfig
from stepstone_gym.envs.config import PHYSICS, SCENARIOS
from stepstone_gym.model import GRAVITY
from stepstone_gym.observation import JOINT_SLICE
from stepstone_gym.validation import check_payload_range

REPORTS = ("compact", "full")
COT_FORMULA = ("sum_k sum_j |u_jk * qd_jk| * dt / (m_true * g * hip_displacement); "
               "u applied torque, qd joint rates from the observation at the tick's start")
#: Payload band edges, kg: bands [0, 5), [5, 10), [10, 15] (and "> 15" beyond).
PAYLOAD_BANDS_KG = (0.0, 5.0, 10.0, 15.0)
#: The band row over every payload.
ALL_BANDS = "all"
#: Record fields that make a configuration; the last two only when some record has them.
CONFIG_KEYS = ("agent", "filter", "physics", "scenario", "difficulty", "feasible")
_OPTIONAL_KEYS = ("difficulty", "feasible")
#: (key, table header, format): the per-episode values averaged with a Student-t
#: interval, in table order.
METRICS = (
    ("steps_completed", "stones", ".2f"),
    ("violation_ticks", "viol ticks", ".2f"),
    ("violations_per_1000_ticks", "viol/1000 ticks", ".2f"),
    ("intervention_rate", "interv/tick", ".3f"),
    ("certified_rate", "certified", ".4f"),
    ("backup_rate", "backup", ".3f"),
    ("relaxed_ticks", "relaxed", ".2f"),
    ("cost_of_transport", "CoT", ".3f"),
    ("speed_mps", "speed m/s", ".3f"),
    ("wall_s", "wall s", ".2f"),
)
#: The compact table's metrics (the full table and the JSON/CSV have all).
COMPACT_METRICS = ("steps_completed", "violation_ticks", "intervention_rate",
                   "relaxed_ticks", "cost_of_transport")
#: The level of the paired test behind a comparison's verdict (:func:`summarize_paired`).
PAIRED_ALPHA = 0.05
#: The record fields that must agree for two episodes to be a pair (with the seed).
PAIR_CONTEXT = ("physics", "scenario", "difficulty")
#: (key, header, format, pairs): the per-episode values whose paired difference
#: (agent minus reference) a comparison reports beside success; over every pair
#: ("all"), or only the pairs both succeed in ("both"), where the gaits' quality is
#: compared on the same completed walk (a fall's energy and landings are not).
PAIRED_METRICS = (
    ("steps_completed", "stones diff", "+.2f", "all"),
    ("cost_of_transport", "CoT diff, both succeed", "+.4f", "both"),
    ("landing_error_mean_m", "land err diff m, both", "+.4f", "both"),
    ("min_landing_margin_m", "min land margin diff m, both", "+.4f", "both"),
)
#: (key, header, format) of the landing and barrier columns (no interval).
LANDING_COLUMNS = (
    ("landing_error_mean_m", "land err mean m", ".4f"),
    ("landing_error_max_m", "land err max m", ".4f"),
    ("min_landing_margin_m", "min land margin m", ".4f"),
    ("min_barrier", "min barrier", ".4f"),
)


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

    def __post_init__(self) -> None:
        check_agent_spec(self.agent)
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
        return FilterConfig()
    trained = (TrainConfig.from_dict(json.loads(task.policy.sidecar))
               if task.policy is not None else
               RANDOM_RESIDUAL_CONFIG if task.agent == RANDOM_RESIDUAL else None)
    if trained is not None:
        return replace(trained, authority=task.authority).filter_config()
    hold = "deviation" if task.agent == "hzd-library" else "action"
    return FilterConfig(authority=task.authority, hold=hold)


def filter_label(config: FilterConfig | None) -> str:
    """The ``filter`` column of a configuration (None: no filter).

    "off", "on" (tube authority) or "predictive" (its default acceptance and horizon);
    another predictive rule is named, e.g. "predictive (lands, 2 stones)", so that
    episodes verified under different rules are different configurations.
    """
    if config is None:
        return "off"
    if config.authority == "tube":
        return "on"
    default = FilterConfig(authority=config.authority)
    if (config.accept, config.verify_stones) == (default.accept, default.verify_stones):
        return config.authority
    stones = "planner's horizon" if config.verify_stones is None else \
        f"{config.verify_stones} stones"
    return f"{config.authority} ({config.accept}, {stones})"


def run_task(task: EpisodeTask) -> dict[str, Any]:
    """Run one episode and return its record (see the module docstring)."""
    env_kwargs = {} if task.difficulty is None else {"difficulty": task.difficulty}
    config = filter_config(task) if task.filter_on else None
    env = make_env(task.physics, scenario=task.scenario, payload_range=task.payload_range,
                   n_stones=task.n_stones, max_seconds=task.max_seconds,
                   filter_on=task.filter_on, feasibility=task.feasibility,
                   filter_config=config, **env_kwargs)
    base = env.unwrapped
    agent = make_agent(task.agent, seed=task.seed, policy=task.policy,
                       preview=base.layout.preview)
    forward_weight = base.weights["forward_reward_weight"]
    totals = {"cost": 0.0, "distance": 0.0, "interventions": 0, "backup": 0,
              "barrier": math.inf}
    first: dict[str, Any] = {"feasible": None}  # the tag rides on every info
    breakdown: dict[str, float] = {}

    def on_tick(info: dict[str, Any]) -> None:
        if first["feasible"] is None:
            first["feasible"] = info.get("feasible")
        totals["cost"] += info["cost"]
        totals["distance"] += info["reward_forward"] / forward_weight
        totals["barrier"] = min(totals["barrier"], info["barriers"]["h1"],
                                info["barriers"]["h2"])
        for key, value in info["cost_breakdown"].items():
            breakdown[key] = breakdown.get(key, 0.0) + value
        if task.filter_on:
            totals["interventions"] += info["filter"]["intervened"]
            totals["backup"] += info["filter"]["fallback_used"] == "backup"

    start = time.perf_counter()
    log = run_episode(env, agent, seed=task.seed, max_time=task.max_seconds, on_tick=on_tick)
    wall = time.perf_counter() - start
    env.close()
    ticks = len(log.u)
    dt = base.control_dt
    energy = float(np.abs(log.u * log.qd[:, JOINT_SLICE]).sum() * dt) if ticks else 0.0
    distance = totals["distance"]
    errors = []
    for td in log.touchdowns:
        l_min, l_max = log.windows[log.step_index == td.index][-1]
        errors.append(float(0.5 * (l_max - l_min) - td.margin))
    filtered = task.filter_on and ticks > 0
    return {
        "agent": task.agent, "filter": filter_label(config),
        "physics": task.physics, "scenario": task.scenario,
        "difficulty": getattr(base.config, "difficulty", None),
        "feasible": None if first["feasible"] is None else bool(first["feasible"]),
        "episode": task.episode, "seed": task.seed,
        "payload_kg": float(base.payload_kg),
        "start_window_m": [float(v) for v in log.windows[0]] if ticks else None,
        "success": bool(log.success),
        "termination": "success" if log.success else (log.termination or "timeout"),
        "steps_completed": len(log.touchdowns), "ticks": ticks, "sim_time_s": ticks * dt,
        "distance_m": distance, "speed_mps": distance / (ticks * dt) if ticks else 0.0,
        "violation_ticks": totals["cost"],
        "violations_per_1000_ticks": 1000.0 * totals["cost"] / ticks if ticks else 0.0,
        "cost_breakdown_ticks": breakdown,
        "filter_interventions": totals["interventions"] if task.filter_on else None,
        "intervention_rate": totals["interventions"] / ticks if filtered else None,
        "certified_rate": float(log.certified.mean()) if filtered else None,
        "backup_rate": totals["backup"] / ticks if filtered else None,
        "relaxed_ticks": int(log.relaxed.sum()),
        "max_slack": log.slack_summary(),
        "min_barrier": totals["barrier"] if ticks else None,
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


def short_name(spec: str) -> str:
    """A label for an agent spec: a learned policy's file name and its folder's name.

    The folder tells apart the runs of one study (``runs/train/s0/ppo_residual.zip``,
    ``runs/train/s1/ppo_residual.zip`` -> ``ppo:s0/ppo_residual.zip``, ...).
    """
    algo, sep, path = spec.partition(":")
    if not sep:
        return spec
    p = Path(path)
    return f"{algo}:{p.parent.name}/{p.name}" if p.parent.name else f"{algo}:{p.name}"


def payload_band(payload_kg: float, edges: Sequence[float] = PAYLOAD_BANDS_KG) -> str:
    """The band label of a payload: ``"lo-hi"`` for ``[lo, hi)`` (the last band closed).

    Args:
        payload_kg: the payload, kg.
        edges: increasing band edges, kg.
    """
    if payload_kg < edges[0]:
        return f"< {edges[0]:g}"
    if payload_kg > edges[-1]:
        return f"> {edges[-1]:g}"
    i = min(bisect.bisect_right(edges, payload_kg), len(edges) - 1)
    return f"{edges[i - 1]:g}-{edges[i]:g}"


def _band_labels(records: Sequence[dict[str, Any]]) -> list[str]:
    """The bands the records fall in, in payload order."""
    lightest: dict[str, float] = {}
    for r in records:
        band = payload_band(r["payload_kg"])
        lightest[band] = min(lightest.get(band, math.inf), r["payload_kg"])
    return sorted(lightest, key=lightest.__getitem__)


def config_keys(records: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    """The configuration fields of these records: difficulty, feasible only when present."""
    return tuple(k for k in CONFIG_KEYS if k not in _OPTIONAL_KEYS
                 or any(r.get(k) is not None for r in records))


def _config(record: dict[str, Any], keys: Sequence[str]) -> tuple[Any, ...]:
    """The configuration of an episode record."""
    return tuple(record.get(k) for k in keys)


def _stats(eps: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A report row's figures over some episodes (see the module docstring)."""
    n = len(eps)
    k = sum(bool(r["success"]) for r in eps)
    row: dict[str, Any] = {
        "episodes": n, "successes": k, "success_rate": k / n,
        "success_ci95": list(wilson_interval(k, n)),
        "terminations": dict(Counter(r["termination"] for r in eps)),
    }
    for key, _, _ in METRICS:
        values = [float(r[key]) for r in eps if r.get(key) is not None]
        row[key] = float(np.mean(values)) if values else None
        row[f"{key}_ci95"] = t_interval(values)
    errors = [e for r in eps for e in r["landing_errors_m"]]
    row["landings"] = len(errors)
    row["landing_error_mean_m"] = float(np.mean(errors)) if errors else None
    row["landing_error_max_m"] = max(errors) if errors else None
    for key in ("min_landing_margin_m", "min_barrier"):
        values = [r[key] for r in eps if r.get(key) is not None]
        row[key] = min(values) if values else None
    return row


def summarize(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Report rows: per configuration, one row over all payloads and one per band.

    Args:
        records: episode records (:func:`run_task`).

    Returns:
        Rows in configuration order, each with the configuration fields
        (:func:`config_keys`), ``payload_band`` and the figures of the module docstring.
    """
    keys = config_keys(records)
    rows = []
    for config in dict.fromkeys(_config(r, keys) for r in records):
        eps = [r for r in records if _config(r, keys) == config]
        for band in (ALL_BANDS, *_band_labels(eps)):
            sel = eps if band == ALL_BANDS else [r for r in eps
                                                 if payload_band(r["payload_kg"]) == band]
            rows.append({**dict(zip(keys, config, strict=True)), "payload_band": band,
                         **_stats(sel)})
    return rows


def summarize_groups(records: Sequence[dict[str, Any]], groups: Mapping[str, Sequence[str]],
                     n_boot: int = 2000, seed: int = 0) -> list[dict[str, Any]]:
    """Per-seed success of agents trained with several seeds: IQM and its interval.

    For each group and configuration (filter, physics, scenario[, difficulty,
    feasible]), the score matrix holds each member policy's (run's) success rate per
    payload band (task); the row gives the per-seed success rates over all bands,
    their mean, the IQM of the matrix and its 95 % stratified bootstrap interval
    (:func:`~agents.experiments.stats.stratified_bootstrap_interval`, ``seed``).

    Args:
        records: episode records.
        groups: label -> the member agent specs (one per training seed).
        n_boot: bootstrap resamples.
        seed: seeds the bootstrap.
    """
    keys = config_keys(records)[1:]  # the agent is the group's member
    rows = []
    for label, members in groups.items():
        mine = [r for r in records if r["agent"] in members]
        bands = _band_labels(mine)
        for config in dict.fromkeys(_config(r, keys) for r in mine):
            eps = [r for r in mine if _config(r, keys) == config]
            scores = np.array([[np.mean([r["success"] for r in eps if r["agent"] == m
                                         and payload_band(r["payload_kg"]) == b] or [np.nan])
                                for b in bands] for m in members])
            # A band some member has no episode in (another configuration's) is no task.
            kept = ~np.isnan(scores).any(axis=0)
            scores = scores[:, kept]
            per_seed = [float(np.mean([r["success"] for r in eps if r["agent"] == m]))
                        for m in members]
            rows.append({"group": label, **dict(zip(keys, config, strict=True)),
                         "seeds": len(members), "members": list(members),
                         "tasks": [b for b, k in zip(bands, kept, strict=True) if k],
                         "per_seed_success": per_seed,
                         "mean_success": float(np.mean(per_seed)),
                         "iqm_success": iqm(scores),
                         "iqm_ci95": list(stratified_bootstrap_interval(
                             scores, iqm, n_boot=n_boot, seed=seed))})
    return rows


def summarize_paired(records: Sequence[dict[str, Any]], reference: Sequence[str],
                     seed: int = 0) -> list[dict[str, Any]]:
    """Every configuration against a reference one, on the episodes they share.

    See the module docstring (**Comparisons**) for the pairing, the figures and the
    verdict.

    Args:
        records: episode records (:func:`run_task`).
        reference: (agent spec, filter label), e.g. ``("hzd-library", "on")``.
        seed: seeds the bootstrap.

    Returns:
        One row per other configuration with a pair (agent, filter and
        :data:`PAIR_CONTEXT`; none when the reference is not in the records): ``pairs``,
        ``both``, ``only_agent``, ``only_reference``, ``neither``, ``success_diff``
        (agent minus reference), ``success_diff_ci95``, ``p_value``, ``verdict``,
        and for each key of ``success`` and :data:`PAIRED_METRICS`: ``{key}_diff``,
        ``{key}_diff_ci95`` and ``{key}_diff_pairs`` (the pairs it is over).

    Raises:
        ValueError: when two episodes of one seed and context differ in payload or
            first stone (records of evaluations that did not run the same episodes).
    """
    ref_agent, ref_filter = reference
    keys = ("agent", "filter", *PAIR_CONTEXT)
    ref = {(_config(r, PAIR_CONTEXT), r["seed"]): r for r in records
           if r["agent"] == ref_agent and r["filter"] == ref_filter}
    by_config: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in records:
        by_config.setdefault(_config(r, keys), []).append(r)
    rows = []
    for config, eps in by_config.items():
        if config[:2] == (ref_agent, ref_filter):
            continue
        pairs = []
        for r in eps:
            other = ref.get((config[2:], r["seed"]))
            if other is None:
                continue
            if (other["payload_kg"] != r["payload_kg"]
                    or other.get("start_window_m") != r.get("start_window_m")):
                raise ValueError(f"seed {r['seed']} of {r['agent']} and of the reference "
                                 "have different payloads or stones: not the same episode")
            pairs.append((r, other))
        if not pairs:
            continue
        counts = Counter((bool(a["success"]), bool(b["success"])) for a, b in pairs)
        only_agent, only_ref = counts[True, False], counts[False, True]
        p = mcnemar_exact(only_agent, only_ref)
        verdict = ("no difference" if p >= PAIRED_ALPHA
                   else "better" if only_agent > only_ref else "worse")
        row = {**dict(zip(keys, config, strict=True)),
               "reference": f"{ref_agent} ({ref_filter})", "pairs": len(pairs),
               "both": counts[True, True], "only_agent": only_agent,
               "only_reference": only_ref, "neither": counts[False, False],
               **_paired_difference(pairs, "success", seed),
               "p_value": p, "verdict": verdict}
        over = {"all": pairs, "both": [(a, b) for a, b in pairs
                                       if a["success"] and b["success"]]}
        for key, _, _, which in PAIRED_METRICS:
            row.update(_paired_difference(over[which], key, seed))
        rows.append(row)
    return rows


def _paired_difference(pairs: Sequence[tuple[dict[str, Any], dict[str, Any]]], key: str,
                       seed: int) -> dict[str, Any]:
    """The paired difference of one per-episode value, agent minus reference.

    Returns:
        ``{key}_diff``: its mean over the pairs where both records have the value,
        ``{key}_diff_ci95``: its percentile bootstrap interval (both None without
        such a pair), ``{key}_diff_pairs``: how many pairs.
    """
    diff = [float(a[key]) - float(b[key]) for a, b in pairs
            if a.get(key) is not None and b.get(key) is not None]
    return {f"{key}_diff": float(np.mean(diff)) if diff else None,
            f"{key}_diff_ci95": list(bootstrap_interval(diff, seed=seed)) if diff else None,
            f"{key}_diff_pairs": len(diff)}


def _interval(lo_hi: Sequence[float], fmt: str = ".2f") -> str:
    return f"[{lo_hi[0]:{fmt}}, {lo_hi[1]:{fmt}}]"


def _metric_cells(row: dict[str, Any], metrics: Sequence[tuple[str, str, str]]
                  ) -> dict[str, str | None]:
    """A table row's metric cells (mean +- interval) and its landing cells."""
    cells = {key: _mean_cell(row, key, fmt) for key, _, fmt in metrics}
    for key, _, fmt in LANDING_COLUMNS:
        cells[key] = None if row[key] is None else format(row[key], fmt)
    return cells


def _diff_cell(row: dict[str, Any], key: str, fmt: str) -> str | None:
    """A comparison's paired difference with its interval (None without a pair)."""
    diff, ci = row.get(f"{key}_diff"), row.get(f"{key}_diff_ci95")
    if diff is None:
        return None
    return f"{diff:{fmt}} " + _interval(ci, fmt.lstrip("+"))


def _mean_cell(row: dict[str, Any], key: str, fmt: str) -> str | None:
    mean, half = row[key], row[f"{key}_ci95"]
    if mean is None:
        return None
    return format(mean, fmt) + ("" if half is None else f"±{half:{fmt}}")


@dataclass(frozen=True)
class Evaluation:
    """An evaluation's settings, per-episode records and report.

    Attributes:
        settings: the arguments, the episode seeds, the CoT formula and the wall time.
        records: one dict per episode (see the module docstring), in configuration
            then episode order.
        table: one row per configuration and payload band (:func:`summarize`).
        groups: one row per seed group and configuration (:func:`summarize_groups`).
        paired: one row per configuration against the reference
            (:func:`summarize_paired`; ``settings["reference"]``).
    """

    settings: dict[str, Any]
    records: tuple[dict[str, Any], ...]
    table: tuple[dict[str, Any], ...]
    groups: tuple[dict[str, Any], ...] = field(default=())
    paired: tuple[dict[str, Any], ...] = field(default=())

    @classmethod
    def from_records(cls, settings: dict[str, Any], records: Sequence[dict[str, Any]]
                     ) -> Evaluation:
        """The report of these records under ``settings``.

        ``settings`` gives the bootstrap's ``seed``, and the ``groups`` and the
        comparisons' ``reference`` when it has them.
        """
        records = tuple(records)
        seed = settings.get("seed", 0)
        reference = settings.get("reference")
        return cls(settings=settings, records=records, table=tuple(summarize(records)),
                   groups=tuple(summarize_groups(records, settings.get("groups") or {},
                                                 seed=seed)),
                   paired=tuple(summarize_paired(records, reference, seed=seed)
                                if reference else ()))

    @classmethod
    def merge(cls, evaluations: Sequence[Evaluation],
              reference: Sequence[str] | None = DEFAULT_REFERENCE) -> Evaluation:
        """One report over the records of several evaluations (e.g. run separately).

        Args:
            evaluations: evaluations whose records are joined (their seed groups too).
            reference: (agent spec, filter label) of the comparisons, or None.

        Raises:
            ValueError: for no evaluation, or an episode (configuration and seed) in
                two of them.
        """
        if not evaluations:
            raise ValueError("give at least one evaluation to merge")
        records = [r for ev in evaluations for r in ev.records]
        keys = (*CONFIG_KEYS[:2], *PAIR_CONTEXT, "seed")
        twice = [k for k, n in Counter(_config(r, keys) for r in records).items() if n > 1]
        if twice:
            raise ValueError(f"{len(twice)} episodes are in two evaluations, e.g. {twice[0]}")
        groups: dict[str, list[str]] = {}
        for ev in evaluations:
            for label, members in (ev.settings.get("groups") or {}).items():
                groups.setdefault(label, list(members))
        settings = {"merged": [ev.settings for ev in evaluations],
                    "seed": evaluations[0].settings.get("seed", 0), "groups": groups,
                    "reference": list(reference) if reference else None}
        return cls.from_records(settings, records)

    def _config_columns(self) -> list[tuple[str, str, str]]:
        keys = config_keys(self.records)
        return [(k, k, "s") for k in keys]

    def _config_cells(self, row: dict[str, Any]) -> dict[str, Any]:
        cells = {k: str(row[k]) for k in config_keys(self.records)}
        cells["agent"] = short_name(row["agent"])
        return cells

    def format_table(self, markdown: bool = False, report: str = "compact") -> str:
        """The report as fixed-width text (or markdown).

        Args:
            markdown: a markdown table.
            report: "compact": one row per configuration, success with its Wilson
                interval and per payload band (successes / episodes), the main means
                with their t half widths; "full": one row per configuration and band,
                every figure.
        """
        if report not in REPORTS:
            raise ValueError(f"report must be one of {REPORTS}, got {report!r}")
        config = self._config_columns()
        if report == "full":
            return self._full_table(config, markdown)
        keys = [c for c, _, _ in config]
        by_band = {(_config(r, keys), r["payload_band"]): r for r in self.table}
        bands = list(dict.fromkeys(band for _, band in by_band if band != ALL_BANDS))
        metrics = [m for m in METRICS if m[0] in COMPACT_METRICS]
        rows = []
        for row in (r for r in self.table if r["payload_band"] == ALL_BANDS):
            cells = {**self._config_cells(row), "episodes": row["episodes"],
                     "success": f"{row['success_rate']:.2f} "
                                + _interval(row["success_ci95"])}
            for band in bands:
                b = by_band.get((_config(row, keys), band))
                cells[band] = None if b is None else f"{b['successes']}/{b['episodes']}"
            rows.append({**cells, **_metric_cells(row, metrics)})
        columns = [*config, ("episodes", "n", "d"), ("success", "success [95% Wilson]", "s"),
                   *((b, f"{b} kg", "s") for b in bands),
                   *((k, h, "s") for k, h, _ in metrics),
                   *((k, h, "s") for k, h, _ in LANDING_COLUMNS[:1] + LANDING_COLUMNS[2:])]
        return format_table(rows, columns, markdown)

    def _full_table(self, config: list[tuple[str, str, str]], markdown: bool) -> str:
        rows = []
        for row in self.table:
            cells = {**self._config_cells(row), "payload_band": row["payload_band"],
                     "episodes": row["episodes"],
                     "success": f"{row['successes']} ({row['success_rate']:.2f}) "
                                + _interval(row["success_ci95"]),
                     "terminations": " ".join(f"{k}:{v}" for k, v in
                                              sorted(row["terminations"].items()))}
            rows.append({**cells, **_metric_cells(row, METRICS)})
        columns = [*config, ("payload_band", "payload kg", "s"), ("episodes", "n", "d"),
                   ("success", "success [95% Wilson]", "s"),
                   ("terminations", "terminations", "s"),
                   *((k, h, "s") for k, h, _ in METRICS),
                   *((k, h, "s") for k, h, _ in LANDING_COLUMNS)]
        return format_table(rows, columns, markdown)

    def format_groups(self, markdown: bool = False) -> str:
        """The seed groups' table: per-seed success, mean, IQM and its interval."""
        keys = [k for k in config_keys(self.records) if k != "agent"]
        rows = [{**{k: str(g[k]) for k in keys}, "group": g["group"], "seeds": g["seeds"],
                 "per_seed": " ".join(f"{v:.2f}" for v in g["per_seed_success"]),
                 "mean": g["mean_success"],
                 "iqm": f"{g['iqm_success']:.2f} " + _interval(g["iqm_ci95"])}
                for g in self.groups]
        columns = [("group", "group", "s"), *((k, k, "s") for k in keys),
                   ("seeds", "seeds", "d"), ("per_seed", "success per seed", "s"),
                   ("mean", "mean", ".2f"), ("iqm", "IQM [95% strat. bootstrap]", "s")]
        return format_table(rows, columns, markdown)

    def format_paired(self, markdown: bool = False) -> str:
        """The comparisons' table: pairs, the four counts, the difference, p, verdict."""
        context = [k for k in PAIR_CONTEXT if any(r.get(k) is not None for r in self.paired)]
        rows = [{"agent": short_name(r["agent"]), "filter": r["filter"],
                 **{k: str(r[k]) for k in context}, "reference": r["reference"],
                 "pairs": r["pairs"],
                 "counts": f"{r['both']} / {r['only_agent']} / {r['only_reference']} / "
                           f"{r['neither']}",
                 "diff": _diff_cell(r, "success", "+.2f"),
                 "p": r["p_value"], "verdict": r["verdict"],
                 **{k: _diff_cell(r, k, fmt) for k, _, fmt, _ in PAIRED_METRICS}}
                for r in self.paired]
        columns = [("agent", "agent", "s"), ("filter", "filter", "s"),
                   *((k, k, "s") for k in context), ("reference", "reference", "s"),
                   ("pairs", "pairs", "d"),
                   ("counts", "both / only agent / only ref / neither", "s"),
                   ("diff", "success diff [95% bootstrap]", "s"),
                   ("p", "McNemar exact p", ".3f"), ("verdict", "verdict", "s"),
                   *((k, h, "s") for k, h, _, _ in PAIRED_METRICS)]
        return format_table(rows, columns, markdown)

    def write_json(self, path: str | Path) -> Path:
        """Write settings, table, groups and records as JSON; return the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return p

    @classmethod
    def read_json(cls, path: str | Path) -> Evaluation:
        """An evaluation written by :meth:`write_json`, its report recomputed.

        The table, groups and comparisons are recomputed from the records with this
        version's :func:`summarize` & co (the records are what was measured).
        """
        data = json.loads(Path(path).read_text())
        return cls.from_records(data["settings"], data["records"])

    def write_csv(self, path: str | Path) -> Path:
        """Write the table as CSV (one row per configuration and band); return the path.

        Intervals become ``KEY_low`` / ``KEY_high`` columns, the termination counts a
        JSON object.
        """
        flat = []
        for row in self.table:
            out: dict[str, Any] = {}
            for key, value in row.items():
                if isinstance(value, dict):
                    out[key] = json.dumps(value, sort_keys=True)
                elif isinstance(value, list):
                    out[f"{key}_low"], out[f"{key}_high"] = value
                else:
                    out[key] = value
            flat.append(out)
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(
                k for row in flat for k in row)))
            writer.writeheader()
            writer.writerows(flat)
        return p

    def plot(self, out_dir: str | Path) -> list[Path]:
        """Bar charts with 95 % intervals, success by payload band, landing error vs payload.

        Returns:
            The paths: ``bar_success_rate.png``, ``bar_KEY.png`` per metric of
            :data:`METRICS`, ``success_by_payload_band.png``,
            ``landing_error_vs_payload.png``.
        """
        from matplotlib.figure import Figure

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        keys = [c for c, _, _ in self._config_columns()]
        overall = [r for r in self.table if r["payload_band"] == ALL_BANDS]
        labels = ["\n".join(self._config_cells(r).values()) for r in overall]
        x = np.arange(len(labels))
        paths = []

        def bar(name: str, means: list[float], errs: Any, ylabel: str, title: str) -> None:
            fig = Figure(figsize=(1.6 * len(labels) + 2.0, 3.6))
            ax = fig.subplots()
            ax.bar(x, means, yerr=errs, capsize=4, color="tab:blue")
            ax.set_xticks(x, labels, fontsize=8)
            ax.set(ylabel=ylabel, title=title)
            fig.tight_layout()
            paths.append(out / name)
            fig.savefig(paths[-1], dpi=110)

        rates = [r["success_rate"] for r in overall]
        bar("bar_success_rate.png", rates,
            [[p - r["success_ci95"][0] for p, r in zip(rates, overall, strict=True)],
             [r["success_ci95"][1] - p for p, r in zip(rates, overall, strict=True)]],
            "success", "success rate (95 % Wilson interval)")
        for key, header, _ in METRICS:
            bar(f"bar_{key}.png", [np.nan if r[key] is None else r[key] for r in overall],
                [r[f"{key}_ci95"] or 0.0 for r in overall], header,
                f"{header} (mean, 95 % t interval)")
        bands = list(dict.fromkeys(r["payload_band"] for r in self.table
                                   if r["payload_band"] != ALL_BANDS))
        fig = Figure(figsize=(1.6 * len(labels) + 3.0, 3.8))
        ax = fig.subplots()
        width = 0.8 / max(1, len(bands))
        for j, band in enumerate(bands):
            rows = [next((b for b in self.table if b["payload_band"] == band
                          and _config(b, keys) == _config(r, keys)), None) for r in overall]
            ax.bar(x + (j - 0.5 * (len(bands) - 1)) * width,
                   [np.nan if b is None else b["success_rate"] for b in rows], width,
                   label=f"{band} kg")
        ax.set_xticks(x, labels, fontsize=8)
        ax.set(ylabel="success", title="success rate by payload band")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(out / "success_by_payload_band.png")
        fig.savefig(paths[-1], dpi=110)
        fig = Figure(figsize=(7.0, 4.2))
        ax = fig.subplots()
        for row, label in zip(overall, labels, strict=True):
            eps = [r for r in self.records if _config(r, keys) == _config(row, keys)]
            ax.scatter([r["payload_kg"] for r in eps for _ in r["landing_errors_m"]],
                       [e for r in eps for e in r["landing_errors_m"]], s=10, alpha=0.6,
                       label=label.replace("\n", " "))
        half = max((0.5 * (r["start_window_m"][1] - r["start_window_m"][0])
                    for r in self.records if r["start_window_m"]), default=None)
        if half is not None:  # inside the window: below the stones' half width
            ax.axhspan(0.0, half, color="tab:green", alpha=0.12, zorder=0,
                       label=f"inside the window (half width {100 * half:.1f} cm)")
        ax.set(xlabel="payload (kg)", ylabel="|landing - window centre| (m)",
               title="landing error vs payload")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(out / "landing_error_vs_payload.png")
        fig.savefig(paths[-1], dpi=110)
        return paths


def evaluate(
    agents: Sequence[str],
    filter_modes: Sequence[str] = FILTER_MODES,
    payloads: tuple[float, float] = (0.0, 15.0),
    episodes: int = 10,
    scenario: str = "random",
    seed: int = 0,
    physics: str | Sequence[str] = "hybrid",
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    n_stones: int = 10,
    max_seconds: float = 20.0,
    progress: bool = True,
    groups: Mapping[str, Sequence[str]] | None = None,
    difficulty: str | None = None,
    feasibility: str | None = None,
    reference: Sequence[str] | None = None,
    first_episode: int = 0,
) -> Evaluation:
    """Run every agent with every filter mode on the same seeded episodes.

    Args:
        agents: agent specs (:mod:`agents.factory`): "hzd" (robust, one gait),
            "hzd-nominal", "hzd-library", "hzd-library-nominal", "random", "bang-bang",
            "ppo" (the shipped policy), "ppo:PATH", "sac:PATH", "ppo-residual-library"
            [":PATH"] (the residual on the gait library).
        filter_modes: any of "on" (the filter, tube authority), "off" and
            "predictive" (the filter with predictive authority).
        payloads: payload mass range, kg, sampled per episode.
        episodes: episodes per configuration.
        scenario: "paper", "paper-jitter", "random" or "static".
        seed: master seed of the episode seeds (and of the groups' bootstrap).
        physics: "hybrid" and/or "mujoco" (one name or a sequence).
        workers: parallel episodes (1: in this process).
        backend: "local" (process pool) or "ray" (``ray.init(address)``; a local Ray
            instance with ``workers`` CPUs when ``address`` is None).
        address: Ray cluster address.
        n_stones: stones per episode (at most 10 for "paper").
        max_seconds: episode time limit, simulated s.
        progress: show a progress bar over the episodes.
        groups: label -> learned agent specs of one agent trained with several seeds;
            each member runs as an agent of its own (added to ``agents``), and the
            report aggregates them (:func:`summarize_groups`).
        difficulty: the environment's scenario difficulty (None: the env's default).
        feasibility: None, "tag" or "reject" (:func:`agents.envs.make_env`): tag every
            episode with the gait library's feasibility, or redraw infeasible stones.
        reference: (agent spec, filter label) every other configuration is compared
            with, episode by episode (:func:`summarize_paired`); None: no comparison.
        first_episode: run the master seed's episodes ``first_episode ..
            first_episode + episodes - 1`` (:func:`episode_seeds`): extends an earlier
            evaluation, to be joined with it (:meth:`Evaluation.merge`).

    Returns:
        The settings, the per-episode records, the table, the groups and the
        comparisons.
    """
    groups = {label: list(members) for label, members in (groups or {}).items()}
    for label, members in groups.items():
        if len(members) < 2 or not all(is_learned(m) for m in members):
            raise ValueError(f"group {label!r} needs two or more learned agent specs, "
                             f"got {members}")
    agents = list(dict.fromkeys([*agents, *(m for ms in groups.values() for m in ms)]))
    if not agents:
        raise ValueError("give at least one agent")
    for mode in filter_modes:
        if mode not in FILTER_MODES:
            raise ValueError(f"filter modes must be in {FILTER_MODES}, got {mode!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if episodes < 1 or workers < 1 or first_episode < 0:
        raise ValueError("episodes and workers must be >= 1, first_episode >= 0")
    policies = {}
    for spec in agents:  # fail here, not in a worker: a missing file or package
        check_agent_spec(spec)
        if is_learned(spec):
            policies[spec] = read_policy(learned_spec(spec)[0])
            make_agent(spec, policy=policies[spec])
    seeds = episode_seeds(seed, episodes, first_episode)
    physics = (physics,) if isinstance(physics, str) else tuple(physics)
    configs = [(a, m, ph) for ph in physics for a in agents for m in filter_modes]
    tasks = [EpisodeTask(agent=a, filter_on=m != "off", episode=i, seed=s, scenario=scenario,
                         physics=ph, payload_range=(float(payloads[0]), float(payloads[1])),
                         n_stones=n_stones, max_seconds=float(max_seconds),
                         policy=policies.get(a), difficulty=difficulty,
                         feasibility=feasibility,
                         authority="predictive" if m == "predictive" else "tube")
             for i, s in enumerate(seeds, start=first_episode) for a, m, ph in configs]
    start = time.perf_counter()
    results = parallel_map(run_task, tasks, workers, backend, address)
    records = []
    with tqdm(total=len(tasks), desc="evaluate", unit="episode", disable=not progress) as bar:
        for record in results:
            records.append(record)
            bar.update(1)
    order = {c: k for k, c in enumerate(configs)}
    records.sort(key=lambda r: (order[r["agent"], r["filter"], r["physics"]], r["episode"]))
    settings = {
        "agents": agents, "filter_modes": list(filter_modes),
        "payload_range_kg": list(payloads), "episodes": episodes,
        "first_episode": first_episode, "scenario": scenario,
        "difficulty": difficulty, "feasibility": feasibility, "seed": seed, "episode_seeds": seeds,
        "physics": list(physics), "n_stones": n_stones, "max_seconds": max_seconds,
        "workers": workers, "backend": backend, "groups": groups,
        "reference": list(reference) if reference else None,
        "cost_of_transport": COT_FORMULA,
        "intervals": "success: Wilson score; means: Student-t; group IQM: stratified "
                     "bootstrap over seeds within payload bands (percentile); paired "
                     "difference: percentile bootstrap over pairs, exact McNemar p",
        "wall_s": time.perf_counter() - start,
    }
    return Evaluation.from_records(settings, records)
