"""Paired comparisons: every configuration against a reference one, episode by episode.

:func:`summarize_paired` compares every configuration with a reference one (by default
the gait library through the filter,
:data:`~agents.experiments.options.DEFAULT_REFERENCE`). Two records are a pair when they
have the same reset seed in the same physics, scenario and difficulty, hence the same
stones and payload (checked). Per comparison: the pairs, the four counts (both succeed,
only the agent, only the reference, neither), the paired difference of the success rates
with its 95 % percentile bootstrap interval over the pairs, and the exact McNemar
p-value of the discordant pairs (:func:`~agents.experiments.stats.mcnemar_exact`). This
is the one definition of "beats" in this project: an agent **beats** the reference
(verdict ``"better"``) when it succeeds alone on more pairs than the reference does and
the exact McNemar test rejects equal success at :data:`PAIRED_ALPHA` (two-sided);
``"worse"`` the other way round, ``"no difference"`` otherwise. Pairing removes the
episodes' own difficulty from the comparison (a hard draw is hard for both), which
unpaired intervals on the two success rates do not: two overlapping Wilson intervals can
still be a significant paired difference, and the other way round. Beside success, each
comparison gives the paired mean difference (agent minus reference) of a few per-episode
values (:data:`PAIRED_METRICS`) with its 95 % percentile bootstrap interval over the
pairs: stones crossed over every pair, and the cost of transport, the mean
foot-placement error and the smallest landing margin over the pairs both succeed in. They
describe how two gaits differ where success ties (on medium stones every agent succeeds
on every episode); they do not enter the verdict.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.experiments.stats import bootstrap_interval, mcnemar_exact
from agents.experiments.summary import config_of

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


def summarize_paired(records: Sequence[dict[str, Any]], reference: Sequence[str],
                     seed: int = 0) -> list[dict[str, Any]]:
    """Every configuration against a reference one, on the episodes they share.

    See the module docstring for the pairing, the figures and the
    verdict.

    Args:
        records: episode records (:func:`agents.experiments.evaluation.run_task`).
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
    ref = {(config_of(r, PAIR_CONTEXT), r["seed"]): r for r in records
           if r["agent"] == ref_agent and r["filter"] == ref_filter}
    by_config: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in records:
        by_config.setdefault(config_of(r, keys), []).append(r)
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

