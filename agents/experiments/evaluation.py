"""Compare agents, with and without the safety filter, on the same seeded episodes.

Every (agent, filter) configuration runs the same episodes: episode ``i`` resets the
environment with seed ``seeds[i]``, drawn from the master seed by
``numpy.random.SeedSequence(seed).generate_state(episodes)``, and the environment
draws the payload, the stones and the reset noise from that seed alone, so that every
agent meets the same stones with the same payload. Episodes run in parallel
(``concurrent.futures.ProcessPoolExecutor`` or Ray remote tasks), each in a fresh
environment with a fresh agent, through :func:`agents.experiments.runner.run_episode` (the
loop of ``stepstone walk`` and ``reproduce``).

Per episode (all on the true robot, from the observation and ``info`` only):

* ``success``: the last stone was reached; ``steps_completed``: touchdowns;
* ``landing_errors_m``: ``|l_s - c|`` per landing, the landing position ``l_s`` from
  the window centre ``c`` at touchdown (``= half width - landing margin``);
* ``violations_per_1000_ticks``: 1000 x the sum of ``info["cost"]`` (1 per tick with
  any constraint violated: normal force, friction, torque, footstep) / ticks;
* ``intervention_rate``: ticks where the filter changed the action / ticks (filter on);
* ``cost_of_transport``: ``sum_k sum_j |u_jk qd_jk| dt / (m g d)``, with ``u_jk`` the
  torque APPLIED at tick k on joint j (N m; after the filter), ``qd_jk`` the joint rate
  at the start of the tick (rad/s), ``dt`` the control period (s), ``m`` the true mass
  (robot + payload, kg), ``g = 9.81 m/s^2`` and ``d`` the hip's forward displacement
  (m, the sum of the per-tick displacements behind ``reward_forward``); None when
  ``d <= 0``. Negative joint work is not recovered;
* ``speed_mps``: ``d`` / simulated time.

The table gives, per configuration, the mean over episodes of each per-episode value
(the per-episode mean landing error for ``landing_error_mean_m``; the max over all
landings for ``landing_error_max_m``) and a 95 % confidence half width
``t_{0.975, n-1} s / sqrt(n)`` (Student's t) over the n episodes that have the value.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats
from tqdm import tqdm

from agents.envs import make_env
from agents.experiments.parallel import BACKENDS, parallel_map
from agents.experiments.runner import run_episode
from agents.experiments.tables import format_table
from agents.factory import check_agent_spec, make_agent
from agents.training.config import ALGOS
from agents.training.loading import PolicyFiles, load_agent, read_policy
from stepstone_gym.envs.config import PHYSICS, SCENARIOS
from stepstone_gym.model import GRAVITY
from stepstone_gym.observation import JOINT_SLICE
from stepstone_gym.validation import check_payload_range

FILTER_MODES = ("on", "off")
COT_FORMULA = "sum_k sum_j |u_jk * qd_jk| * dt / (m_true * g * hip_displacement)"
# (key, table header, format): the per-configuration metrics, in table order.
METRICS = (
    ("success_rate", "success", ".2f"),
    ("steps_completed", "steps", ".2f"),
    ("landing_error_mean_m", "land err mean m", ".4f"),
    ("landing_error_max_m", "land err max m", ".4f"),
    ("violation_ticks", "viol ticks", ".2f"),
    ("violations_per_1000_ticks", "viol/1000 ticks", ".2f"),
    ("intervention_rate", "interv rate", ".3f"),
    ("certified_rate", "certified", ".4f"),
    ("backup_rate", "backup", ".3f"),
    ("relaxed_ticks", "relaxed", ".2f"),
    ("cost_of_transport", "CoT", ".3f"),
    ("speed_mps", "speed m/s", ".3f"),
)
# Per-episode value behind each metric (the max is over all landings, not a mean).
_EPISODE_VALUE = {"success_rate": "success", "landing_error_max_m": "landing_error_max_m"}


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

    def __post_init__(self) -> None:
        check_agent_spec(self.agent)
        if self.scenario not in SCENARIOS or self.physics not in PHYSICS:
            raise ValueError(f"unknown scenario {self.scenario!r} or physics {self.physics!r}")
        object.__setattr__(self, "payload_range", check_payload_range(self.payload_range))
        if self.n_stones < 1 or not self.max_seconds > 0.0:
            raise ValueError("n_stones must be >= 1 and max_seconds > 0")


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The reset seeds of the episodes, derived from the master ``seed``."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes)]


def run_task(task: EpisodeTask) -> dict[str, Any]:
    """Run one episode and return its record (see the module docstring)."""
    env = make_env(task.physics, scenario=task.scenario, payload_range=task.payload_range,
                   n_stones=task.n_stones, max_seconds=task.max_seconds,
                   filter_on=task.filter_on)
    agent = make_agent(task.agent, seed=task.seed, policy=task.policy)
    base = env.unwrapped
    forward_weight = base.weights["forward_reward_weight"]
    totals = {"cost": 0.0, "distance": 0.0, "interventions": 0, "backup": 0}
    breakdown: dict[str, float] = {}

    def on_tick(info: dict[str, Any]) -> None:
        totals["cost"] += info["cost"]
        totals["distance"] += info["reward_forward"] / forward_weight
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
    return {
        "agent": task.agent, "filter": "on" if task.filter_on else "off",
        "physics": task.physics, "episode": task.episode, "seed": task.seed,
        "payload_kg": float(base.payload_kg),
        "start_window_m": [float(v) for v in log.windows[0]] if ticks else None,
        "success": bool(log.success),
        "termination": log.termination or (None if log.success else "timeout"),
        "steps_completed": len(log.touchdowns), "ticks": ticks, "sim_time_s": ticks * dt,
        "distance_m": distance, "speed_mps": distance / (ticks * dt) if ticks else 0.0,
        "violation_ticks": totals["cost"],
        "violations_per_1000_ticks": 1000.0 * totals["cost"] / ticks if ticks else 0.0,
        "cost_breakdown_ticks": breakdown,
        "filter_interventions": totals["interventions"] if task.filter_on else None,
        "intervention_rate": totals["interventions"] / ticks if task.filter_on and ticks
        else None,
        "certified_rate": float(log.certified.mean()) if task.filter_on and ticks else None,
        "backup_rate": totals["backup"] / ticks if task.filter_on and ticks else None,
        "relaxed_ticks": int(log.relaxed.sum()),
        "max_slack": log.slack_summary(),
        "energy_J": energy,
        "cost_of_transport": energy / (log.mass * GRAVITY * distance) if distance > 0 else None,
        "landing_errors_m": errors,
        "landing_error_mean_m": float(np.mean(errors)) if errors else None,
        "landing_error_max_m": max(errors) if errors else None,
        "wall_s": wall,
    }


def short_name(spec: str) -> str:
    """A label for an agent spec: a learned policy's file name without its folder."""
    algo, sep, path = spec.partition(":")
    return f"{algo}:{Path(path).name}" if sep else spec


def _ci95(values: Sequence[float]) -> float | None:
    """Half width ``t_{0.975, n-1} s / sqrt(n)`` of the 95 % Student-t interval."""
    if len(values) < 2:
        return None
    n = len(values)
    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))


def _config(record: dict[str, Any]) -> tuple[str, str, str]:
    """The configuration of an episode record: (agent, filter, physics)."""
    return record["agent"], record["filter"], record.get("physics", "hybrid")


def summarize(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-(agent, filter, physics) rows: each metric's mean over episodes and its 95 % CI."""
    configs = list(dict.fromkeys(_config(r) for r in records))
    rows = []
    for agent, mode, physics in configs:
        eps = [r for r in records if _config(r) == (agent, mode, physics)]
        row: dict[str, Any] = {"agent": agent, "filter": mode, "physics": physics,
                               "episodes": len(eps),
                               "terminations": dict(Counter(r["termination"] or "success"
                                                            for r in eps))}
        for key, _, _ in METRICS:
            field = _EPISODE_VALUE.get(key, key)
            values = [float(r[field]) for r in eps if r[field] is not None]
            if key == "landing_error_max_m":
                row[key] = max(values) if values else None
            else:
                row[key] = float(np.mean(values)) if values else None
            row[f"{key}_ci95"] = _ci95(values)
        rows.append(row)
    return rows


@dataclass(frozen=True)
class Evaluation:
    """An evaluation's settings, per-episode records and table.

    Attributes:
        settings: the arguments, the episode seeds, the CoT formula and the wall time.
        records: one dict per episode (see the module docstring), in configuration
            then episode order.
        table: one row per (agent, filter) (:func:`summarize`).
    """

    settings: dict[str, Any]
    records: tuple[dict[str, Any], ...]
    table: tuple[dict[str, Any], ...]

    def format_table(self, markdown: bool = False) -> str:
        """The table as fixed-width text (or markdown), with the 95 % half widths.

        "steps" is the mean number of stones landed on per episode.
        """
        rows = []
        for row in self.table:
            cells = {"agent": short_name(row["agent"]), "filter": row["filter"],
                     "physics": row.get("physics", "hybrid"), "episodes": row["episodes"]}
            for key, _, fmt in METRICS:
                mean, half = row[key], row[f"{key}_ci95"]
                cells[key] = None if mean is None else (
                    format(mean, fmt) + ("" if half is None or key == "landing_error_max_m"
                                         else f"±{half:{fmt}}"))
            rows.append(cells)
        columns = [("agent", "agent", "s"), ("filter", "filter", "s"),
                   ("physics", "physics", "s"), ("episodes", "n", "d"),
                   *((key, header, "s") for key, header, _ in METRICS)]
        return format_table(rows, columns, markdown)

    def write_json(self, path: str | Path) -> Path:
        """Write settings, table and records as JSON; return the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return p

    def write_csv(self, path: str | Path) -> Path:
        """Write the table as CSV (one row per configuration); return the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(self.table[0]))
            writer.writeheader()
            writer.writerows(self.table)
        return p

    def plot(self, out_dir: str | Path) -> list[Path]:
        """Bar charts with 95 % CIs per metric and landing error vs payload; return paths."""
        from matplotlib.figure import Figure

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        labels = [f"{short_name(r['agent'])}\nfilter {r['filter']}\n{r['physics']}"
                  for r in self.table]
        paths = []
        for key, header, _ in METRICS:
            means = [np.nan if r[key] is None else r[key] for r in self.table]
            errs = [0.0 if r[f"{key}_ci95"] is None or key == "landing_error_max_m"
                    else r[f"{key}_ci95"] for r in self.table]
            fig = Figure(figsize=(1.6 * len(labels) + 2.0, 3.6))
            ax = fig.subplots()
            ax.bar(range(len(labels)), means, yerr=errs, capsize=4, color="tab:blue")
            ax.set_xticks(range(len(labels)), labels, fontsize=8)
            ci = "" if key == "landing_error_max_m" else " (mean, 95 % CI)"
            ax.set(ylabel=header, title=f"{header}{ci}")
            fig.tight_layout()
            paths.append(out / f"bar_{key}.png")
            fig.savefig(paths[-1], dpi=110)
        fig = Figure(figsize=(7.0, 4.2))
        ax = fig.subplots()
        for row in self.table:
            eps = [r for r in self.records if _config(r) == _config(row)]
            x = [r["payload_kg"] for r in eps for _ in r["landing_errors_m"]]
            y = [e for r in eps for e in r["landing_errors_m"]]
            ax.scatter(x, y, s=10, alpha=0.6,
                       label=f"{short_name(row['agent'])} filter {row['filter']} "
                             f"{row['physics']}")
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
) -> Evaluation:
    """Run every agent with every filter mode on the same seeded episodes.

    Args:
        agents: agent specs: "hzd" (robust), "hzd-nominal", "ppo" (the shipped policy),
            "ppo:PATH", "sac:PATH".
        filter_modes: "on" and/or "off".
        payloads: payload mass range, kg, sampled per episode.
        episodes: episodes per configuration.
        scenario: "random", "paper" or "static".
        seed: master seed of the episode seeds.
        physics: "hybrid" and/or "mujoco" (one name or a sequence).
        workers: parallel episodes (1: in this process).
        backend: "local" (process pool) or "ray" (``ray.init(address)``; a local Ray
            instance with ``workers`` CPUs when ``address`` is None).
        address: Ray cluster address.
        n_stones: stones per episode (at most 10 for "paper").
        max_seconds: episode time limit, simulated s.
        progress: show a progress bar over the episodes.

    Returns:
        The settings, the per-episode records and the table.
    """
    if not agents:
        raise ValueError("give at least one agent")
    for mode in filter_modes:
        if mode not in FILTER_MODES:
            raise ValueError(f"filter modes must be in {FILTER_MODES}, got {mode!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if episodes < 1 or workers < 1:
        raise ValueError("episodes and workers must be >= 1")
    policies = {}
    for spec in agents:  # fail here, not in a worker: a missing file or package
        check_agent_spec(spec)
        if spec.partition(":")[0] in ALGOS:
            policies[spec] = read_policy(spec)
            load_agent(policies[spec])
    seeds = episode_seeds(seed, episodes)
    physics = (physics,) if isinstance(physics, str) else tuple(physics)
    configs = [(a, m, ph) for ph in physics for a in agents for m in filter_modes]
    tasks = [EpisodeTask(agent=a, filter_on=m == "on", episode=i, seed=s, scenario=scenario,
                         physics=ph, payload_range=(float(payloads[0]), float(payloads[1])),
                         n_stones=n_stones, max_seconds=float(max_seconds),
                         policy=policies.get(a))
             for i, s in enumerate(seeds) for a, m, ph in configs]
    start = time.perf_counter()
    results = parallel_map(run_task, tasks, workers, backend, address)
    records = []
    with tqdm(total=len(tasks), desc="evaluate", unit="episode", disable=not progress) as bar:
        for record in results:
            records.append(record)
            bar.update(1)
    order = {c: k for k, c in enumerate(configs)}
    records.sort(key=lambda r: (order[_config(r)], r["episode"]))
    settings = {
        "agents": list(agents), "filter_modes": list(filter_modes),
        "payload_range_kg": list(payloads), "episodes": episodes, "scenario": scenario,
        "seed": seed, "episode_seeds": seeds, "physics": list(physics), "n_stones": n_stones,
        "max_seconds": max_seconds, "workers": workers, "backend": backend,
        "cost_of_transport": COT_FORMULA, "wall_s": time.perf_counter() - start,
    }
    return Evaluation(settings=settings, records=tuple(records), table=tuple(summarize(records)))
