"""``make results``: the result tables of README.md and docs/results.md, from JSON.

Each :class:`Result` names the command that measures it and the JSON file that command
writes; the tables are formatted from that JSON by the library's own report code
(:func:`agents.experiments.sweep.sweep_table`,
:class:`agents.experiments.report.Evaluation`), so no figure is copied by hand.

    python docs/results/build.py            # rewrite the tables from the JSON
    python docs/results/build.py --check    # exit 1 if a table differs from its JSON
    python docs/results/build.py --run NAME # rerun NAME's command first (or "all")

The README holds each headline table between ``<!-- results:NAME -->`` and
``<!-- /results:NAME -->``; each full table is written to ``docs/results/NAME.md``, which
``docs/results.md`` and the other pages include (``--8<-- "docs/results/NAME.md"``).
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "docs" / "results" / "data"
README = ROOT / "README.md"
PAGE = ROOT / "docs" / "results.md"


@dataclass(frozen=True)
class Result:
    """One measured result: the command, its JSON, its tables.

    Attributes:
        name: the README marker's name.
        title: the section's title.
        command: the command that writes ``path`` (run from the repository root).
        path: the JSON file, relative to the repository root.
        full: the results page's section body from the JSON.
        readme: the README's headline table from the JSON (None: not in the README).
        note: what the table shows, one or two sentences (the page and the README).
        exit_codes: the command's exit codes that mean it ran (a falsification
            campaign that finds an exceedance exits 1: that is its result).
        reader: how to read the file (None: as JSON).
    """

    name: str
    title: str
    command: str
    path: str
    full: Callable[[Any], str]
    readme: Callable[[Any], str] | None = None
    note: str = ""
    exit_codes: tuple[int, ...] = (0,)
    reader: Callable[[Path], Any] | None = None

    def load(self) -> Any:
        """What the command wrote: its JSON, or ``reader``'s object of the file."""
        path = ROOT / self.path
        return json.loads(path.read_text()) if self.reader is None else self.reader(path)


def _sweep(data: list[dict]) -> str:
    from agents.experiments.sweep import sweep_table

    return sweep_table(data)


def _sweep_readme(data: list[dict]) -> str:
    """The robust and nominal controllers per payload and physics, without the gaits."""
    table = _sweep(data).split("\n\n")[0].splitlines()
    gaits = [i for i, h in enumerate(table[0].split("|")) if h.strip().startswith("gaits")]
    keep = [i for i in range(len(table[0].split("|"))) if i not in gaits]
    return "\n".join("|".join(cell for i, cell in enumerate(line.split("|")) if i in keep)
                     for line in table)


def _evaluation(path: Path) -> Any:
    from agents.experiments.report import Evaluation

    return Evaluation.read_json(path)


def _evaluation_full(ev: Any) -> str:
    parts = [ev.format_table(markdown=True)]
    if ev.paired:
        parts += ["", "Paired with the reference, episode by episode:", "",
                  ev.format_paired(markdown=True)]
    return "\n".join(parts)


def _evaluation_readme(ev: Any) -> str:
    """Per configuration: success, violating ticks, the filter's interventions, false alarms."""
    from agents.experiments.report import short_name
    from agents.experiments.summary import ALL_BANDS

    lines = ["| agent | filter | physics | episodes | success [95 % Wilson] | "
             "violating ticks / 1000 | torque changed (ticks) | false alarms (episodes) |",
             "|---|---|---|---|---|---|---|---|"]
    for row in (r for r in ev.table if r["payload_band"] == ALL_BANDS):
        lo, hi = row["success_ci95"]

        def mean(key: str, fmt: str, row: dict = row) -> str:
            return "-" if row.get(key) is None else format(row[key], fmt)

        lines.append(f"| {short_name(row['agent'])} | {row['filter']} | {row['physics']} | "
                     f"{row['episodes']} | {row['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | "
                     f"{mean('violations_per_1000_ticks', '.3f')} | "
                     f"{mean('intervention_rate', '.3f')} | " + (
                         "-" if row["false_alarm_rate"] is None else
                         f"{row['false_alarm_rate']:.3f} ({row['false_alarm_episodes']})")
                     + " |")
    return "\n".join(lines)


def _success_readme(ev: Any) -> str:
    """Per agent: success (per payload band), violating and relaxed ticks; the verdict."""
    from agents.experiments.report import short_name
    from agents.experiments.summary import ALL_BANDS

    bands = [b for b in dict.fromkeys(r["payload_band"] for r in ev.table) if b != ALL_BANDS]
    lines = ["| agent | stones | episodes | success [95 % Wilson] | "
             + " | ".join(f"{b} kg" for b in bands)
             + " | violating ticks / 1000 | relaxed ticks |",
             "|" + "---|" * (6 + len(bands))]
    for row in (r for r in ev.table if r["payload_band"] == ALL_BANDS):
        lo, hi = row["success_ci95"]
        per_band = {r["payload_band"]: f"{r['successes']}/{r['episodes']}" for r in ev.table
                    if r["agent"] == row["agent"] and r["payload_band"] != ALL_BANDS}
        # Only the random stones have a difficulty (the env reports its default for all).
        stones = row["scenario"] + (f" {row['difficulty']}" if row["scenario"] == "random"
                                    and row.get("difficulty") else "")
        lines.append(f"| {short_name(row['agent'])} | {stones} | {row['episodes']} | "
                     f"{row['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | "
                     + " | ".join(per_band.get(b, "-") for b in bands)
                     + f" | {row['violations_per_1000_ticks']:.3f} | "
                     f"{row['relaxed_ticks']:.1f} |")
    for pair in ev.paired:
        lo, hi = pair["success_diff_ci95"] or (float("nan"),) * 2
        lines += ["", f"Paired with `{pair['reference']}` on the same episodes: success "
                      f"{pair['success_diff']:+.3f} [{lo:+.3f}, {hi:+.3f}], McNemar p = "
                      f"{pair['p_value']:.2g} ({pair['verdict']})."]
    return "\n".join(lines)


def _family_check(rows: list) -> str:
    """One row per interpolated gait of ``stepstone gait family --check``."""
    lines = ["| parameter m | orbit step m | duration s | peak \\|u\\| N·m | min N/(m g) | "
             "max \\|F/N\\| | closed-loop \\|eig\\| | paper's limits | design margins |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        eig = "-" if r["closed_loop_eig_max"] is None else f"{r['closed_loop_eig_max']:.3f}"
        lines.append(f"| {r['parameter_m']:.4f} | {r['orbit_step_m']:.4f} | "
                     f"{r['orbit_duration_s']:.3f} | {r['peak_torque_Nm']:.1f} | "
                     f"{r['min_N_over_mg']:.3f} | {r['max_F_over_N']:.3f} | {eig} | "
                     f"{'met' if r['within_limits'] else 'missed'} | "
                     f"{'met' if r['within_design'] else 'missed'} |")
    return "\n".join(lines)


def _falsify(data: dict) -> str:
    from agents.experiments.falsify import Falsification

    return Falsification.from_json(data).format_table(markdown=True)


def _bounds(report: dict) -> str:
    from agents.cli.gait import bounds_table

    return bounds_table(report, markdown=True)


def _payloads(report: dict) -> str:
    from agents.cli.gait import payloads_table

    return payloads_table(report, markdown=True)


# (key, header, unit, format): the benchmark figures of the README's headline table.
BENCH_HEADLINE = (
    ("robust_qp_tick_us", "robust CBF-CLF-QP tick, compiled", "us", ".1f"),
    ("filter_us_per_tick", "safety filter tick, planning included", "us", ".0f"),
    ("filtered_env_ticks_per_s", "filtered env (hybrid)", "ticks/s", ",.0f"),
    ("env_ticks_per_s.hybrid", "env, hybrid model", "ticks/s", ",.0f"),
    ("env_ticks_per_s.mujoco", "env, MuJoCo", "ticks/s", ",.0f"),
    ("vector_env_ticks_per_s.64", "batched hybrid env, N = 64", "ticks/s", ",.0f"),
    ("reproduce_realtime_factor", "`stepstone reproduce`, real-time factor", "x", ".1f"),
    ("train_library_ticks_per_s", "PPO residual training through the filter", "ticks/s",
     ",.0f"),
)


def _flat(results: dict, prefix: str = "") -> dict[str, Any]:
    """Benchmark results as ``key[.sub]`` -> number (medians for timing samples)."""
    out: dict[str, Any] = {}
    for key, value in results.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and "median" in value:
            out[name] = value["median"]
        elif isinstance(value, dict):
            out.update(_flat(value, f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = value
    return out


def _bench_readme(results: dict) -> str:
    flat = _flat(results)
    lines = ["| benchmark | value |", "|---|---|"]
    for key, header, unit, fmt in BENCH_HEADLINE:
        lines.append(f"| {header} (`{key}`) | {format(flat[key], fmt)} {unit} |")
    return "\n".join(lines)


def _bench_full(results: dict) -> str:
    flat = _flat({k: v for k, v in results.items() if k != "machine"})
    machine = ", ".join(f"{k} {v}" for k, v in results.get("machine", {}).items())
    lines = [f"Machine: {machine}; medians of timing samples.", "",
             "| benchmark | value |", "|---|---|"]
    lines += [f"| `{key}` | {value:.4g} |" for key, value in flat.items()]
    return "\n".join(lines)


def _extended(name: str, evaluate: str, title: str, note: str,
              readme: Callable[[Any], str] | None = None) -> tuple[Result, Result]:
    """An evaluation's next 100 episodes of the master seed, and both hundreds joined.

    Args:
        name: the first 100 episodes' result; the others are ``{name}_more`` and
            ``{name}_200``.
        evaluate: the ``stepstone evaluate`` arguments of the first hundred, but the
            episodes and the output.
        title: the first hundred's title.
        note: the joined table's note.
        readme: the joined table's README block (None: none).
    """
    data = "docs/results/data"
    more = Result(
        name=f"{name}_more", title=f"{title}: episodes 100-199",
        command=f"stepstone evaluate {evaluate} --episodes 100 --first-episode 100 "
                f"--json {data}/{name}_more.json",
        path=f"{data}/{name}_more.json",
        full=_evaluation_full, reader=_evaluation,
        note=f"The master seed's next 100 episodes of `{name}`.")
    joined = Result(
        name=f"{name}_200", title=f"{title}, 200 episodes",
        command=f"stepstone report {data}/{name}.json {data}/{name}_more.json "
                f"--json {data}/{name}_200.json",
        path=f"{data}/{name}_200.json",
        full=_evaluation_full, readme=readme, reader=_evaluation, note=note)
    return more, joined


RESULTS = (
    Result(
        name="sweep",
        title="The paper's experiment: robust and nominal controllers, by payload",
        command="stepstone sweep --payloads 0,5,10,15,20 --controllers robust,nominal "
                "--physics hybrid,mujoco --json docs/results/data/sweep.json",
        path="docs/results/data/sweep.json",
        readme=_sweep_readme, full=_sweep,
        note="The paper's ten moving stones with the gait library; a cell is steps "
             "completed / landings inside their window / violating ticks. The bounds "
             "are certified for 0-15 kg."),
    Result(
        name="sweep_single_gait",
        title="The paper's experiment with one gait",
        command="stepstone sweep --single-gait --payloads 0,5,10,15,20 "
                "--controllers robust,nominal --physics hybrid,mujoco "
                "--json docs/results/data/sweep_single_gait.json",
        path="docs/results/data/sweep_single_gait.json",
        full=_sweep,
        note="As above, the shipped gait alone (as in the paper)."),
    Result(
        name="sweep_family",
        title="The paper's experiment over the gait family",
        command="stepstone sweep --gaits family --payloads 0,5,10,15 --controllers robust "
                "--physics hybrid --json docs/results/data/sweep_family.json",
        path="docs/results/data/sweep_family.json",
        full=_sweep,
        note="The robust controller over the gait family's members (the indices in the "
             "gaits column, 0 the shipped gait), the planner's widened search included."),
    Result(
        name="falsify_paper",
        title="Any policy through the safety filter, on both physics",
        command="stepstone falsify --agents random,bang-bang,ppo-residual-library "
                "--physics hybrid,mujoco --stones paper --episodes 100 --seed 1 --workers 2 "
                "--json docs/results/data/falsify_paper.json",
        path="docs/results/data/falsify_paper.json",
        full=_falsify, readme=_falsify, exit_codes=(0, 1),
        note="Uniform random torques, bang-bang torques (each joint +-1, held 20-100 ms) "
             "and the shipped learned policy (a PPO residual on the gait library) through "
             "the default filter, on the paper's ten moving stones with a hidden payload "
             "drawn in 0-15 kg per episode, judged per physics: on the rigid hybrid "
             "model (what the rows certify) no violating tick and every episode to the "
             "last stone; on MuJoCo (measured) at most 0.1 % violating ticks and no "
             "failure. The touchdown transient is the soft contact's settling time after "
             "a touchdown."),
    Result(
        name="medium",
        title="Baselines and the learned gait, with and without the filter",
        command="stepstone evaluate --agents hzd,hzd-library,ppo-residual-library "
                "--filter on,off --scenario random --difficulty medium --episodes 8 "
                "--payload-range 0:15 --seed 0 --workers 1 "
                "--json docs/results/data/medium.json",
        path="docs/results/data/medium.json",
        full=_evaluation_full, readme=_evaluation_readme, reader=_evaluation,
        note="The paper's robust controller on one gait (`hzd`) and over the gait library "
             "(`hzd-library`), and the shipped learned residual on the library, on the "
             "same seeded random medium stones (hybrid model, payloads 0-15 kg), each "
             "with and without the filter; the full table pairs every configuration "
             "with the library through the filter, episode by episode. `make evaluate` "
             "runs the larger grid."),
    Result(
        name="hard_library",
        title="The gait library alone, random hard stones",
        command="stepstone evaluate --agents hzd-library --filter off --scenario random "
                "--difficulty hard --episodes 100 --payload-range 0:15 --seed 0 --workers 2 "
                "--json docs/results/data/hard_library.json",
        path="docs/results/data/hard_library.json",
        full=_evaluation_full, reader=_evaluation,
        note="The robust controller over the shipped three gaits (`hzd-library`), alone, on "
             "100 seeded random hard episodes (hybrid model, hidden payload 0-15 kg)."),
    Result(
        name="hard_family",
        title="The gait family alone, random hard stones",
        command="stepstone evaluate --agents hzd-family --filter off --scenario random "
                "--difficulty hard --episodes 200 --payload-range 0:15 --seed 0 --workers 2 "
                "--json docs/results/data/hard_family.json",
        path="docs/results/data/hard_family.json",
        full=_evaluation_full, reader=_evaluation,
        note="The robust controller over the gait family's members (`hzd-family`, the "
             "planner's widened search), alone, on 200 seeded random hard episodes, the "
             "library's 100 among them."),
    Result(
        name="family_hard",
        title="The gait family against the library, random hard stones",
        command="stepstone report docs/results/data/hard_library.json "
                "docs/results/data/hard_family.json --reference hzd-library "
                "--reference-filter off --json docs/results/data/family_hard.json",
        path="docs/results/data/family_hard.json",
        full=_evaluation_full, readme=_success_readme, reader=_evaluation,
        note="The robust controller over the shipped three gaits (`hzd-library`, 100 "
             "seeded episodes) and over the gait family's members (`hzd-family`, 200, the "
             "first 100 the same), alone on random hard stones (hybrid model, hidden "
             "payload 0-15 kg): their two evaluations joined, paired episode by episode "
             "where both ran."),
    Result(
        name="random_family_hard",
        title="Random torques through the family filter, random hard stones",
        command="stepstone evaluate --agents random --filter family --scenario random "
                "--difficulty hard --episodes 100 --payload-range 0:15 --seed 0 --workers 2 "
                "--json docs/results/data/random_family_hard.json",
        path="docs/results/data/random_family_hard.json",
        full=_evaluation_full, reader=_evaluation,
        note="Uniform random torques through the safety filter over the gait family's "
             "backup (`--filter family`, tube authority), on the first 100 of the "
             "episodes of `hard_family` (hybrid model, hidden payload 0-15 kg)."),
    *_extended("random_family_hard", "--agents random --filter family --scenario random "
               "--difficulty hard --payload-range 0:15 --seed 0 --workers 2",
               "Random torques through the family filter, random hard stones",
               note="Uniform random torques through the safety filter over the gait "
                    "family's backup on the 200 episodes of `hard_family` "
                    "(`random_family_hard` and `random_family_hard_more` joined)."),
    Result(
        name="family_wide",
        title="The gait family on wide stones, moving",
        command="stepstone evaluate --agents hzd-family --filter off --scenario wide "
                "--episodes 100 --payload-range 0:15 --seed 0 --workers 2 "
                "--json docs/results/data/family_wide.json",
        path="docs/results/data/family_wide.json",
        full=_evaluation_full, reader=_evaluation,
        note="Stones whose step lengths walk over 0.275-0.575 m (the `wide` family), "
             "moving as medium stones do, 100 seeded episodes, hidden payload 0-15 kg, "
             "hybrid model."),
    *_extended("family_wide", "--agents hzd-family --filter off --scenario wide "
               "--payload-range 0:15 --seed 0 --workers 2",
               "The gait family on wide stones, moving", readme=_success_readme,
               note="Stones whose step lengths walk over 0.275-0.575 m (the `wide` family), "
                    "moving as medium stones do, 200 seeded episodes (`family_wide` and "
                    "`family_wide_more` joined), hidden payload 0-15 kg, hybrid model."),
    Result(
        name="family_wide_static",
        title="The gait family on wide stones, still",
        command="stepstone evaluate --agents hzd-family --filter off --scenario wide-static "
                "--episodes 100 --payload-range 0:15 --seed 0 --workers 2 "
                "--json docs/results/data/family_wide_static.json",
        path="docs/results/data/family_wide_static.json",
        full=_evaluation_full, reader=_evaluation,
        note="The `wide-static` family: the same step lengths, motionless stones, 100 "
             "seeded episodes."),
    *_extended("family_wide_static", "--agents hzd-family --filter off --scenario "
               "wide-static --payload-range 0:15 --seed 0 --workers 2",
               "The gait family on wide stones, still",
               note="The `wide-static` family, 200 seeded episodes (`family_wide_static` "
                    "and `family_wide_static_more` joined)."),
    Result(
        name="family_check",
        title="The gait family's interpolation, checked between the members",
        command="stepstone gait family --check --per-interval 1 "
                "--json docs/results/data/family_check.json",
        path="docs/results/data/family_check.json",
        full=_family_check, exit_codes=(0, 1),
        note="The gait interpolated half way between each pair of neighbouring members: "
             "its hybrid-zero-dynamics orbit (step length and duration, peak torque, "
             "contact forces) and its closed-loop Poincare map under the nominal HZD "
             "controller, against the paper's limits (|u| <= 150 N m, N >= 0.1 m g, "
             "|F/N| <= 0.8, a stable orbit) and the design's margins (95 N m, 0.25 m g, "
             "0.55)."),
    Result(
        name="check_bounds",
        title="Falsification of the certified bounds",
        command="stepstone check-bounds --samples 20000 "
                "--json docs/results/data/check_bounds.json",
        path="docs/results/data/check_bounds.json",
        full=_bounds,
        note="Each robust row's bound against the row's true value from MuJoCo's own "
             "dynamics (the pinned foot's KKT system solved separately), at states on "
             "the gaits, far from them and visited by random and bang-bang torques, "
             "payloads in the declared set; a positive relative excess would break "
             "the claim."),
    Result(
        name="check_bounds_calibrated",
        title="Falsification of the calibrated (sampled) bounds",
        command="stepstone check-bounds --bounds calibrated --samples 2000 "
                "--json docs/results/data/check_bounds_calibrated.json",
        path="docs/results/data/check_bounds_calibrated.json",
        full=_bounds, exit_codes=(0, 1),
        note="The same campaign on the sampled boxes of `stepstone calibrate` "
             "(`bounds=\"calibrated\"`): they hold near the gait's tube only."),
    Result(
        name="check_payloads",
        title="The planning models' verdict at the payloads between them",
        command="stepstone check-payloads --episodes 10 --seed 0 "
                "--json docs/results/data/check_payloads.json",
        path="docs/results/data/check_payloads.json",
        full=_payloads, exit_codes=(0, 1),
        note="From the step starts of seeded random medium walks (the gait library, the "
             "one-gait controller, random torques through the filter; hidden payload "
             "0-15 kg), every plan of the shipped library rolled out on rigid models at "
             "0, 3.75, 7.5, 11.25 and 15 kg: of the plans the two end models (the "
             "planner's) verify, how far an interior payload's smallest landing margin "
             "falls below theirs, and how many it misses."),
    Result(
        name="check_payloads_fine",
        title="The planning models' verdict on a finer payload grid",
        command="stepstone check-payloads --episodes 10 --seed 0 --grid 9 "
                "--json docs/results/data/check_payloads_fine.json",
        path="docs/results/data/check_payloads_fine.json",
        full=_payloads, exit_codes=(0, 1),
        note="The same step starts, every plan rolled out at nine payloads 1.875 kg "
             "apart: `centre verifies too` counts the misses that three planning models "
             "(0, 7.5 and 15 kg) would not have caught."),
    Result(
        name="hzd_margin_medium",
        title="The one-gait controller through predictive authority's margin rule",
        command="stepstone evaluate --agents hzd --filter on,off,predictive --accept margin "
                "--scenario random --difficulty medium --episodes 20 --payload-range 0:15 "
                "--seed 0 --workers 1 --quiet --json docs/results/data/hzd_margin_medium.json",
        path="docs/results/data/hzd_margin_medium.json",
        full=_evaluation_full, reader=_evaluation,
        note="The robust one-gait `hzd` agent on 20 seeded random medium episodes (hybrid "
             "model, hidden payload 0-15 kg) through the tube filter, alone, and through "
             "predictive authority with `accept=\"margin\"` (1 cm): the false-alarm share "
             "and the misses at interior payloads of the margin rule."),
    Result(
        name="hzd_ratchet_medium",
        title="The one-gait controller through predictive authority's ratchet",
        command="stepstone evaluate --agents hzd --filter predictive --scenario random "
                "--difficulty medium --episodes 20 --payload-range 0:15 --seed 0 "
                "--workers 2 --quiet --json docs/results/data/hzd_ratchet_medium.json",
        path="docs/results/data/hzd_ratchet_medium.json",
        full=_evaluation_full, reader=_evaluation,
        note="The same 20 episodes through predictive authority's default rule (the "
             "ratchet)."),
    Result(
        name="hzd_authority_medium",
        title="The one-gait controller's false alarms under each authority rule",
        command="stepstone report docs/results/data/hzd_margin_medium.json "
                "docs/results/data/hzd_ratchet_medium.json "
                "--json docs/results/data/hzd_authority_medium.json",
        path="docs/results/data/hzd_authority_medium.json",
        full=_evaluation_full, reader=_evaluation,
        note="`hzd_margin_medium` and `hzd_ratchet_medium` joined: the tube, the ratchet "
             "and the margin rule on the same 20 episodes, each rule's false-alarm share "
             "on the episodes the agent walks alone (`hzd_margin3_medium` has its own)."),
    Result(
        name="hzd_margin3_medium",
        title="The margin rule verified on three planning models",
        command="stepstone evaluate --agents hzd --filter off,predictive --accept margin "
                "--planning-payloads 0,7.5,15 --scenario random --difficulty medium "
                "--episodes 20 --payload-range 0:15 --seed 0 --workers 2 --quiet "
                "--json docs/results/data/hzd_margin3_medium.json",
        path="docs/results/data/hzd_margin3_medium.json",
        full=_evaluation_full, reader=_evaluation,
        note="The same 20 episodes through the margin rule with the declared set's "
             "centre (7.5 kg) as a third planning model of the backup and the verifier."),
    Result(
        name="falsify_margin3",
        title="Attackers through the margin rule on three planning models",
        command="stepstone falsify --agents random,swing-push,negate --physics hybrid "
                "--stones paper,medium --episodes 10 --accept margin --planning-payloads "
                "0,7.5,15 --workers 2 --quiet --json docs/results/data/falsify_margin3.json",
        path="docs/results/data/falsify_margin3.json",
        full=_falsify, exit_codes=(0, 1),
        note="Uniform random torques, the swing leg pushed forward late in each step and "
             "the last torque negated, through predictive authority's margin rule with "
             "the declared set's centre as a third planning model, on the paper's and "
             "random medium stones (hybrid model, hidden payload 0-15 kg, 10 episodes "
             "each), judged as the default filter's campaigns."),
    Result(
        name="bench",
        title="Benchmarks",
        command="make bench",
        path="benchmarks/results.json",
        readme=_bench_readme, full=_bench_full,
        note="One run of `make bench` on a shared 2-core machine (noisy: compare rows "
             "of one run)."),
)


def _section(result: Result, table: str) -> str:
    return "\n".join([f"*{result.note}* Measured by `{result.command}`.", "", table])


def tables() -> dict[Path, str]:
    """docs/results/NAME.md (every full table) and docs/results.md, from the JSON."""
    out = {ROOT / "docs" / "results" / f"{r.name}.md": _section(r, r.full(r.load())) + "\n"
           for r in RESULTS}
    parts = ["# Results", "",
             "Generated by `make results` from the JSON each command wrote "
             "(`docs/results/data/`, `benchmarks/results.json`); "
             "`python docs/results/build.py --run NAME` reruns a command.", ""]
    for result in RESULTS:
        parts += [f"## {result.title}", "", f'--8<-- "docs/results/{result.name}.md"', ""]
    out[PAGE] = "\n".join(parts)
    return out


def readme(text: str) -> str:
    """The README with every marked block rewritten from its JSON."""
    for result in (r for r in RESULTS if r.readme is not None):
        block = _section(result, result.readme(result.load()))
        pattern = re.compile(rf"(<!-- results:{result.name} -->\n).*?(<!-- /results:"
                             rf"{result.name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"README.md has no block <!-- results:{result.name} -->")
        text = pattern.sub(lambda m, b=block: f"{m.group(1)}{b}\n{m.group(2)}", text)
    return text


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or check) the README's tables and docs/results.md."""
    parser = argparse.ArgumentParser(prog="docs/results/build.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a table differs from what its JSON gives")
    parser.add_argument("--run", default=None,
                        help="rerun this result's command first ('all' for every one)")
    args = parser.parse_args(argv)
    if args.run:
        chosen = [r for r in RESULTS if args.run in ("all", r.name)]
        if not chosen:
            parser.error(f"--run: no result named {args.run!r}")
        for result in chosen:
            print(f"running: {result.command}", flush=True)
            argv_ = shlex.split(result.command)
            if argv_[0] == "stepstone":  # the interpreter's own environment's command
                argv_[0] = str(Path(sys.executable).parent / "stepstone")
            code = subprocess.run(argv_, cwd=ROOT).returncode
            if code not in result.exit_codes:
                raise SystemExit(f"{result.command} failed (exit code {code})")
    wanted = {README: readme(README.read_text()), **tables()}
    stale = [p for p, text in wanted.items() if not p.exists() or p.read_text() != text]
    if args.check:
        for p in stale:
            print(f"{p.relative_to(ROOT)} differs from its JSON: run make results")
        return 1 if stale else 0
    for p in stale:
        p.write_text(wanted[p])
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
