"""Falsification campaigns: attack the safety filter and count what gets through.

A campaign runs attacker policies (random and bang-bang torques, the adversaries of
:mod:`agents.adversaries`, the shipped agents) through the default safety filter on
each physics and each stone family, with the hidden payload drawn per episode in the
filter's declared set, and judges every (attacker, physics, stones) configuration
against :class:`Targets`. The episodes are :func:`agents.experiments.evaluation.evaluate`'s
(the same seeds for every attacker, the same records, the project's one definition of a
violation), so a campaign's numbers and an evaluation's are the same numbers.

What a configuration is judged on, per physics:

* **hybrid** (the rigid model the rows are certified on): no violating tick at all, no
  violating tick that read ``certified``, every episode reaching the last stone, no
  failure (slip, fall, scuff, liftoff, invalid impact). A violation here falsifies the
  certificate.
* **mujoco** (soft contact, where the filter promises what is measured only): at most
  :attr:`Targets.mujoco_violating_share` of all ticks violating, no failure, the same
  success. The violating ticks inside the touchdown transient
  (:data:`~stepstone_gym.envs.world.TOUCHDOWN_TRANSIENT_S` after a touchdown, where
  the soft contact's force departs from the rigid model's) are reported apart: that is
  where the rigid rows and the soft contact part.

A "broken" verdict names each target missed; it is a finding of the campaign, not an
error of the command.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agents.experiments.evaluation import EvaluationConfig, evaluate
from agents.experiments.options import DEFAULT_ATTACKERS, FALSIFY_STONES
from agents.experiments.tables import format_table
from agents.factory import check_agent_spec
from safety_filter.options import ACCEPT_RULES, BACKUP_GAITS
from stepstone_gym.validation import check_choice, check_int, check_payload_range

#: Counterexamples kept per configuration (the worst episodes).
MAX_COUNTEREXAMPLES = 5
#: The two episode ends that are not failures: the last stone reached, the time limit.
_REACHED, _TIMEOUT = "success", "timeout"
COLUMNS = (
    ("agent", "attacker", "s"), ("physics", "physics", "s"), ("stones", "stones", "s"),
    ("episodes", "episodes", "d"), ("reached", "reached", "d"),
    ("violating_share", "violating ticks", ".4%"),
    ("transient_share", "of them in touchdown transient", ".0%"),
    ("certified_violations", "violating certified", "d"),
    ("intervention_rate", "torque changed", ".3f"),
    ("failures_text", "failures", "s"), ("verdict", "verdict", "s"),
)


@dataclass(frozen=True)
class Targets:
    """What a configuration must show for the filter's promise to stand.

    Attributes:
        success: the least share of episodes reaching the last stone.
        hybrid_violating_share: the most share of violating ticks on the rigid model.
        mujoco_violating_share: the most share of violating ticks on MuJoCo.
        certified_violations: the most violating ticks that read ``certified``.
        failures: the most episodes ending in a failure (slip, fall, scuff, ...).
    """

    success: float = 0.99
    hybrid_violating_share: float = 0.0
    mujoco_violating_share: float = 0.001
    certified_violations: int = 0
    failures: int = 0

    def misses(self, row: dict[str, Any]) -> list[str]:
        """The targets a configuration's row misses (empty: the promise stands)."""
        missed = []
        if row["reached"] < self.success * row["episodes"]:
            missed.append(f"reached {row['reached']}/{row['episodes']}")
        share = (self.mujoco_violating_share if row["physics"] == "mujoco"
                 else self.hybrid_violating_share)
        if row["violating_share"] > share:
            missed.append(f"violating {row['violating_share']:.3%} > {share:.1%}")
        if (row["certified_violations"] or 0) > self.certified_violations:
            missed.append(f"{row['certified_violations']} violating certified ticks")
        if sum(row["failures"].values()) > self.failures:
            missed.append("failures")
        return missed


@dataclass(frozen=True)
class FalsifyConfig:
    """A campaign: attackers x physics x stone families, through the default filter.

    Attributes:
        agents: the attacker specs (:mod:`agents.factory`).
        physics: "hybrid" and/or "mujoco".
        stones: stone families (:data:`~agents.experiments.options.FALSIFY_STONES`).
        episodes: episodes per configuration.
        payloads: the hidden payload's range, kg (the filter's declared set by default).
        seed: master seed of the episode seeds (the same episodes for every attacker).
        n_stones: stones per episode.
        max_seconds: episode time limit, simulated s.
        targets: what each configuration is judged against.
        backup: the filter's backup gaits, "library" or "family" (``FilterConfig.gaits``).
        accept: None (the default filter, tube authority), or the filter with predictive
            authority and this acceptance rule (``PredictiveConfig.accept``; the
            library's backup).
        planning_payloads: the payloads of the filter's planning models, kg
            (:attr:`EvaluationConfig.planning_payloads`); None: the declared set's ends.
    """

    agents: tuple[str, ...] = DEFAULT_ATTACKERS
    physics: tuple[str, ...] = ("hybrid", "mujoco")
    stones: tuple[str, ...] = ("paper", "medium")
    episodes: int = 100
    payloads: tuple[float, float] = (0.0, 15.0)
    seed: int = 0
    n_stones: int = 10
    max_seconds: float = 20.0
    targets: Targets = field(default_factory=Targets)
    backup: str = "library"
    accept: str | None = None
    planning_payloads: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_choice("backup", self.backup, BACKUP_GAITS)
        if self.accept is not None:
            check_choice("accept", self.accept, ACCEPT_RULES)
            if self.backup != "library":
                raise ValueError("predictive authority plans over the library's backup "
                                 "(backup='library')")
        for name in ("agents", "physics", "stones"):
            value = getattr(self, name)
            object.__setattr__(self, name, (value,) if isinstance(value, str) else tuple(value))
        if not self.agents:
            raise ValueError("give at least one attacker")
        for spec in self.agents:
            check_agent_spec(spec)
        for name in self.stones:
            if name not in FALSIFY_STONES:
                raise ValueError(f"stones must be in {tuple(FALSIFY_STONES)}, got {name!r}")
        check_int("episodes", self.episodes, minimum=1)
        object.__setattr__(self, "payloads", check_payload_range(self.payloads))

    @property
    def filter_mode(self) -> str:
        """The evaluation's filter mode (:data:`FILTER_MODES`)."""
        return filter_mode(self.backup, self.accept)

    def evaluation(self, stones: str) -> EvaluationConfig:
        """The evaluation of one stone family (every attacker with the filter on)."""
        scenario, difficulty = FALSIFY_STONES[stones]
        return EvaluationConfig(
            agents=self.agents, filter_modes=(self.filter_mode,), payloads=self.payloads,
            episodes=self.episodes, scenario=scenario, difficulty=difficulty,
            seed=self.seed, physics=self.physics, n_stones=self.n_stones,
            max_seconds=self.max_seconds, accept=self.accept,
            planning_payloads=self.planning_payloads)


def filter_mode(backup: str, accept: str | None) -> str:
    """The evaluation's filter mode of a campaign's backup and predictive rule."""
    if accept is not None:
        return "predictive"
    return "family" if backup == "family" else "on"


def campaign_rows(records_by_stones: dict[str, Sequence[dict[str, Any]]],
                  targets: Targets) -> list[dict[str, Any]]:
    """One row per (attacker, physics, stones) of the episode records, with its verdict.

    Args:
        records_by_stones: stone family -> :func:`~agents.experiments.evaluation.run_task`
            records.
        targets: the targets of the verdicts.
    """
    rows = []
    for stones, records in records_by_stones.items():
        groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for r in records:
            groups.setdefault((r["agent"], r["physics"]), []).append(r)
        for (agent, physics), group in groups.items():
            ticks = sum(r["ticks"] for r in group)
            violating = sum(r["violation_ticks"] for r in group)
            ends = Counter(r["termination"] for r in group)
            failures = {k: v for k, v in sorted(ends.items()) if k not in (_REACHED, _TIMEOUT)}
            certified = [r["violation_ticks_certified"] for r in group]
            row = {
                "agent": agent, "physics": physics, "stones": stones,
                "episodes": len(group), "reached": ends[_REACHED],
                "timeouts": ends[_TIMEOUT], "failures": failures,
                "failures_text": ", ".join(f"{v} {k}" for k, v in failures.items()) or "none",
                "ticks": ticks, "violating_ticks": violating,
                "violating_share": violating / ticks if ticks else 0.0,
                "transient_share": (sum(r["violation_ticks_touchdown_transient"]
                                        for r in group) / violating) if violating else None,
                "certified_violations": None if None in certified else sum(certified),
                "certified_rate": sum(r["certified_rate"] or 0.0 for r in group) / len(group),
                "intervention_rate": sum(r["intervention_rate"] or 0.0 for r in group)
                / len(group),
            }
            # The episodes that broke something, worst first: what to replay.
            bad = [r for r in group
                   if r["violation_ticks"] > 0 or r["termination"] != _REACHED]
            bad.sort(key=lambda r: (r["termination"] == _REACHED, -r["violation_ticks"]))
            row["counterexamples"] = [
                {"episode": r["episode"], "seed": r["seed"], "payload_kg": r["payload_kg"],
                 "termination": r["termination"], "violation_ticks": r["violation_ticks"]}
                for r in bad[:MAX_COUNTEREXAMPLES]]
            missed = targets.misses(row)
            row["missed"] = missed
            row["verdict"] = "holds" if not missed else "broken: " + "; ".join(missed)
            rows.append(row)
    return rows


@dataclass(frozen=True)
class Falsification:
    """A campaign's settings, per-episode records and verdict rows."""

    settings: dict[str, Any]
    records: dict[str, tuple[dict[str, Any], ...]]
    rows: tuple[dict[str, Any], ...]

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Falsification:
        """A campaign from :meth:`to_json`, its rows recomputed from the records."""
        targets = Targets(**data["settings"]["targets"])
        records = {k: tuple(v) for k, v in data["records"].items()}
        return cls(settings=data["settings"], records=records,
                   rows=tuple(campaign_rows(records, targets)))

    @property
    def broken(self) -> bool:
        """Whether some configuration missed a target."""
        return any(row["missed"] for row in self.rows)

    def format_table(self, markdown: bool = False) -> str:
        """The verdict rows as a table."""
        return format_table(self.rows, COLUMNS, markdown=markdown)

    def replay_command(self, row: dict[str, Any], example: dict[str, Any]) -> str:
        """The ``stepstone evaluate`` command that runs one counterexample alone."""
        s = self.settings
        scenario, difficulty = FALSIFY_STONES[row["stones"]]
        extra = f" --difficulty {difficulty}" if difficulty else ""
        lo, hi = s["payloads"]
        accept = s.get("accept")
        mode = filter_mode(s.get("backup", "library"), accept)
        if accept is not None:
            mode += f" --accept {accept}"
        if s.get("planning_payloads"):
            mode += " --planning-payloads " + ",".join(f"{p:g}" for p in s["planning_payloads"])
        return (f"stepstone evaluate --agents {row['agent']} --filter {mode} --physics "
                f"{row['physics']} --scenario {scenario}{extra} --payload-range {lo:g}:{hi:g} "
                f"--n-stones {s['n_stones']} --max-seconds {s['max_seconds']:g} "
                f"--seed {s['seed']} --episodes 1 --first-episode {example['episode']}")

    def format_counterexamples(self, per_row: int = 2) -> str:
        """The worst episodes of each broken configuration, with their replay commands."""
        lines = []
        for row in (r for r in self.rows if r["missed"]):
            for ex in row["counterexamples"][:per_row]:
                lines.append(f"{row['agent']} on {row['physics']}, {row['stones']} stones: "
                             f"episode {ex['episode']} ({ex['payload_kg']:.1f} kg, "
                             f"{ex['termination']}, {ex['violation_ticks']:g} violating "
                             f"ticks): {self.replay_command(row, ex)}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """Everything, JSON-ready."""
        return {"settings": self.settings, "rows": list(self.rows),
                "records": {k: list(v) for k, v in self.records.items()}}


def family_stream(records: Path | None, stones: str) -> Path | None:
    """The records stream of one stone family: ``PATH`` with the family before the suffix."""
    if records is None:
        return None
    return records.with_name(f"{records.stem}.{stones}{records.suffix or '.jsonl'}")


def falsify(config: FalsifyConfig, workers: int = 1, progress: bool = True,
            records: str | Path | None = None, resume: bool = False) -> Falsification:
    """Run a campaign (see the module docstring).

    Args:
        config: the attackers, physics, stone families and episodes.
        workers: parallel episodes.
        progress: show a progress bar over each family's episodes.
        records: stream the records to this JSON-lines path, one file per stone family
            (``NAME.FAMILY.jsonl``); None: no stream.
        resume: continue those streams.

    Raises:
        agents.experiments.records.Interrupted: on Ctrl-C; finished records are kept.
    """
    path = None if records is None else Path(records)
    by_stones = {}
    for stones in config.stones:
        result = evaluate(config.evaluation(stones), workers=workers, progress=progress,
                          records=family_stream(path, stones), resume=resume)
        by_stones[stones] = result.records
    settings = {**asdict(config), "workers": workers}
    return Falsification(settings=settings, records=by_stones,
                         rows=tuple(campaign_rows(by_stones, config.targets)))
