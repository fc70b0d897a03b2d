"""The report's statistics: per configuration and payload band, and per seed group.

The report (:func:`summarize`) has one row per configuration (agent, filter, physics,
scenario, and difficulty and feasibility when the records carry them) and payload band
(``"all"`` and 0-5, 5-10, 10-15 kg: ``[lo, hi)``, the last band closed): episodes,
successes with the 95 % Wilson score interval, termination counts, the mean of each
per-episode value with its 95 % Student-t half width (:mod:`agents.experiments.stats`),
the mean and max foot-placement error over all landings, and the minimum barrier and
landing margins, and the authority figures: the largest torque change, and the
*false-alarm share*, the mean ``intervention_rate`` of a filtered configuration over
the episodes on which the same agent without the filter (same physics, stones and
seed) succeeds with 0 violating ticks: how often the filter changes a policy that was
already safe (None where the evaluation has no such unfiltered episode). For a
learned agent trained with several seeds (the ``groups`` of
:class:`~agents.experiments.evaluation.EvaluationConfig`), :func:`summarize_groups`
aggregates the per-seed success rates by their interquartile mean with a stratified
bootstrap interval (Agarwal et al. 2021: runs = the policies, tasks = the payload
bands). The records are those of :func:`agents.experiments.evaluation.run_task`.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.experiments.stats import iqm, stratified_bootstrap_interval, t_interval, wilson_interval

#: Payload band edges, kg: bands [0, 5), [5, 10), [10, 15] (and "> 15" beyond).
PAYLOAD_BANDS_KG = (0.0, 5.0, 10.0, 15.0)
#: The band row over every payload.
ALL_BANDS = "all"
#: Record fields that make a configuration; the optional ones only when some record has
#: them.
CONFIG_KEYS = ("agent", "filter", "physics", "scenario", "difficulty", "feasible")
#: The optional configuration fields.
OPTIONAL_KEYS = ("difficulty", "feasible")
#: (key, table header, format): the per-episode values averaged with a Student-t
#: interval, in table order.
METRICS = (
    ("steps_completed", "stones", ".2f"),
    ("violation_ticks", "viol ticks", ".2f"),
    ("violations_per_1000_ticks", "viol/1000 ticks", ".2f"),
    ("intervention_rate", "interv/tick", ".3f"),
    ("torque_change_mean_Nm", "change N m", ".2f"),
    ("certified_rate", "certified", ".4f"),
    ("backup_rate", "backup", ".3f"),
    ("relaxed_ticks", "relaxed", ".2f"),
    ("cost_of_transport", "CoT", ".3f"),
    ("speed_mps", "speed m/s", ".3f"),
    ("wall_s", "wall s", ".2f"),
)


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


def band_labels(records: Sequence[dict[str, Any]]) -> list[str]:
    """The bands the records fall in, in payload order."""
    lightest: dict[str, float] = {}
    for r in records:
        band = payload_band(r["payload_kg"])
        lightest[band] = min(lightest.get(band, math.inf), r["payload_kg"])
    return sorted(lightest, key=lightest.__getitem__)


def config_keys(records: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    """The configuration fields of these records: difficulty, feasible only when present."""
    return tuple(k for k in CONFIG_KEYS if k not in OPTIONAL_KEYS
                 or any(r.get(k) is not None for r in records))


def config_of(record: dict[str, Any], keys: Sequence[str]) -> tuple[Any, ...]:
    """The configuration of an episode record."""
    return tuple(record.get(k) for k in keys)


#: The fields that make an unfiltered episode the twin of a filtered one.
TWIN_KEYS = ("agent", "physics", "scenario", "difficulty", "seed")


def safe_alone(records: Sequence[dict[str, Any]]) -> set[tuple[Any, ...]]:
    """The unfiltered episodes that succeed with 0 violating ticks, by :data:`TWIN_KEYS`."""
    return {config_of(r, TWIN_KEYS) for r in records
            if r["filter"] == "off" and r["success"] and r["violation_ticks"] == 0}


def _false_alarms(eps: Sequence[dict[str, Any]], alone: set[tuple[Any, ...]]
                  ) -> tuple[float | None, int]:
    """The false-alarm share of filtered episodes (module docstring) and its episodes."""
    rates = [r["intervention_rate"] for r in eps if r["filter"] != "off"
             and r.get("intervention_rate") is not None and config_of(r, TWIN_KEYS) in alone]
    return (float(np.mean(rates)) if rates else None), len(rates)


def _stats(eps: Sequence[dict[str, Any]], alone: set[tuple[Any, ...]] = frozenset()
           ) -> dict[str, Any]:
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
    changes = [r["torque_change_max_Nm"] for r in eps if r.get("torque_change_max_Nm") is not None]
    row["torque_change_max_Nm"] = max(changes) if changes else None
    row["false_alarm_rate"], row["false_alarm_episodes"] = _false_alarms(eps, alone)
    return row


def summarize(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Report rows: per configuration, one row over all payloads and one per band.

    Args:
        records: episode records (:func:`agents.experiments.evaluation.run_task`).

    Returns:
        Rows in configuration order, each with the configuration fields
        (:func:`config_keys`), ``payload_band`` and the figures of the module docstring.
    """
    keys = config_keys(records)
    alone = safe_alone(records)
    rows = []
    for config in dict.fromkeys(config_of(r, keys) for r in records):
        eps = [r for r in records if config_of(r, keys) == config]
        for band in (ALL_BANDS, *band_labels(eps)):
            sel = eps if band == ALL_BANDS else [r for r in eps
                                                 if payload_band(r["payload_kg"]) == band]
            rows.append({**dict(zip(keys, config, strict=True)), "payload_band": band,
                         **_stats(sel, alone)})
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
        bands = band_labels(mine)
        for config in dict.fromkeys(config_of(r, keys) for r in mine):
            eps = [r for r in mine if config_of(r, keys) == config]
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

