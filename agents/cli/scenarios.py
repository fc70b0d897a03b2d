"""``stepstone scenarios``: the distributions of the scenario families, with figures.

For each family (``paper``, ``paper-jitter``, ``random`` at each difficulty, ``static``)
the command resets the environment (hybrid physics, payload 0-15 kg) on seeds ``S``,
``S + 1``, ... and records, per episode, what the env gait meets at its nominal
touchdown (:func:`stepstone_gym.scenarios.touchdown_summary`: window centres, stone
speeds ``|dl/dtau|``, the share of short stones and the longest run of them) and the
feasibility tag of :class:`safety_filter.rabbit.feasibility.FeasibilityTag` with its wall
time (over the shipped gait library, or with ``--gaits family`` the gait family). It
prints a table, and writes the per-episode values (``--json``) and one PNG of histograms
per family (``--plots``).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from agents.cli.common import Formatter, choice_list, integer, write_json
from safety_filter.options import BACKUP_GAITS

# label -> (scenario, difficulty): every family the environment draws.
FAMILIES = {
    "paper": ("paper", "medium"),
    "paper-jitter": ("paper-jitter", "medium"),
    "random-easy": ("random", "easy"),
    "random-medium": ("random", "medium"),
    "random-hard": ("random", "hard"),
    "static": ("static", "medium"),
    "wide": ("wide", "medium"),
    "wide-static": ("wide-static", "medium"),
}
PAYLOAD_RANGE = (0.0, 15.0)  # kg, the declared set of the library's bounds
#: The per-episode values of a family (:func:`survey`).
EPISODE_FIELDS = ("centres_m", "speeds_mps", "short_share", "longest_short_run", "feasible",
                  "tag_s")
#: The ``stream`` of the command's records stream (:mod:`agents.experiments.records`).
STREAM_KIND = "stepstone scenarios"
DESCRIPTION = """\
Per family, episodes on reset seeds S, S+1, ... (hybrid physics, payload 0-15 kg): the
window centres and stone speeds at the env gait's nominal touchdown, the share of short
stones (window ending before the gait's step) and their longest run, and the
feasibility tag (a plan of the gait library's gaits, or with --gaits family of the gait
family's members, lands every stone at 0 and 15 kg) with its time.
Prints a table; --json writes every episode's values, --plots one PNG per family.
Every output path is checked first; each episode is streamed to --records (default: the
--json path with .jsonl, removed at the end) as it finishes, Ctrl-C keeps them (exit
code 130), and the same command with --resume draws only the episodes missing."""


def survey(label: str, episodes: int, seed: int, n_stones: int,
           stream: Any = None, gaits: str = "library") -> dict[str, Any]:
    """Per-episode touchdown statistics and feasibility tags of one family.

    Args:
        label: a key of :data:`FAMILIES`.
        episodes: episodes to draw (reset seeds ``seed .. seed + episodes - 1``).
        seed: the first reset seed.
        n_stones: stones per episode.
        stream: a :class:`~agents.experiments.records.RecordStream`: its episodes
            (key ``(label, reset seed)``) are not drawn again, each new one is appended
            as it finishes; None: none.
        gaits: the gaits the feasibility tag searches, "library" or "family".

    Returns:
        ``{"summary", "step_length_m", "step_duration_s", "episodes"}``: the env
        gait's step length and duration, per episode ``centres_m`` and
        ``speeds_mps`` (lists of ``n_stones``), ``short_share``, ``longest_short_run``,
        ``feasible``, ``tag_s``; the summary of them (see :func:`summarize`).
    """
    from agents.envs import make_env
    from agents.experiments.records import RecordStream
    from safety_filter.rabbit.feasibility import FeasibilityTag, feasibility_checker
    from stepstone_gym.envs.task import nominal_step_duration
    from stepstone_gym.scenarios import touchdown_summary

    stream = RecordStream() if stream is None else stream
    scenario, difficulty = FAMILIES[label]
    env = FeasibilityTag(make_env("hybrid", scenario=scenario, difficulty=difficulty,
                                  n_stones=n_stones, payload_range=PAYLOAD_RANGE),
                         checker=feasibility_checker(gaits))
    base = env.unwrapped
    step_duration = nominal_step_duration(base.gait)
    keys = [(label, seed + episode) for episode in range(episodes)]
    try:
        for key in (k for k in keys if k not in stream.done):
            _, info = env.reset(seed=key[1])
            touch = touchdown_summary(base.stones, base.gait_step_length, step_duration)
            stream.append(key, {"centres_m": touch.centres.tolist(),
                                "speeds_mps": touch.speeds.tolist(),
                                "short_share": touch.short_share,
                                "longest_short_run": touch.longest_short_run,
                                "feasible": info["feasible"],
                                "tag_s": info["feasibility_seconds"]})
    finally:
        env.close()
    record = {name: [stream.done[k][name] for k in keys] for name in EPISODE_FIELDS}
    return {"summary": summarize(record), "step_length_m": base.gait_step_length,
            "step_duration_s": step_duration, "episodes": record}


def summarize(record: dict[str, list]) -> dict[str, float]:
    """The table's numbers from a family's per-episode record (:func:`survey`)."""
    centres = np.concatenate(record["centres_m"])
    speeds = np.concatenate(record["speeds_mps"])
    return {
        "centre_mean_m": float(centres.mean()), "centre_sd_m": float(centres.std()),
        "centre_min_m": float(centres.min()), "centre_max_m": float(centres.max()),
        "speed_mean_mps": float(speeds.mean()),
        "speed_p90_mps": float(np.percentile(speeds, 90)),
        "speed_max_mps": float(speeds.max()),
        "short_share": float(np.mean(record["short_share"])),
        "longest_short_run_mean": float(np.mean(record["longest_short_run"])),
        "longest_short_run_max": int(np.max(record["longest_short_run"])),
        "feasible_share": float(np.mean(record["feasible"])),
        "tag_mean_s": float(np.mean(record["tag_s"])),
    }


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """One row per family: centre, speed, short stones, feasible share, tag time."""
    header = (f"{'family':<14} {'centre m (sd) [min, max]':<28} {'speed m/s mean/p90/max':<24}"
              f" {'short':>6} {'run mean/max':>12} {'feasible':>8} {'tag s':>6}")
    lines = [header, "-" * len(header)]
    for label, result in results.items():
        s = result["summary"]
        centre = (f"{s['centre_mean_m']:.3f} ({s['centre_sd_m']:.3f}) "
                  f"[{s['centre_min_m']:.3f}, {s['centre_max_m']:.3f}]")
        speed = f"{s['speed_mean_mps']:.2f}/{s['speed_p90_mps']:.2f}/{s['speed_max_mps']:.2f}"
        run = f"{s['longest_short_run_mean']:.1f}/{s['longest_short_run_max']}"
        lines.append(f"{label:<14} {centre:<28} {speed:<24} {s['short_share']:>6.2f} "
                     f"{run:>12} {s['feasible_share']:>8.2f} {s['tag_mean_s']:>6.2f}")
    return "\n".join(lines)


def cmd_scenarios(args: argparse.Namespace) -> int:
    """Survey the families; print the table, write JSON and figures."""
    from agents.cli.outputs import check_outputs, drop_default_stream, interrupted

    records = check_outputs(args, folders=("plots",), stream=True)
    try:
        from agents.experiments.records import Interrupted, RecordStream

        settings = {"families": list(args.families), "episodes": args.episodes,
                    "seed": args.seed, "n_stones": args.n_stones, "gaits": args.gaits}
        with RecordStream.open(records, STREAM_KIND, settings, args.resume) as stream:
            try:
                results = {label: survey(label, args.episodes, args.seed, args.n_stones,
                                         stream, args.gaits) for label in args.families}
            except KeyboardInterrupt:
                raise Interrupted(len(stream.done), args.episodes * len(args.families),
                                  stream.path, "episode") from None
        _write_survey(results, args)
        drop_default_stream(args, records)
        return 0
    except KeyboardInterrupt as stop:
        return interrupted("scenarios", stop)


def _write_survey(results: dict[str, dict[str, Any]], args: argparse.Namespace) -> None:
    """Print the families' table, write the JSON and the figures ``args`` names."""
    print(format_table(results))
    print(f"({args.episodes} episodes per family from seed {args.seed}, {args.n_stones} "
          "stones; centre and speed at the env gait's nominal touchdown; short: the window "
          f"ends before the gait's step; feasible: the {args.gaits}'s tag, 0-15 kg)")
    write_json(args.json, {"episodes": args.episodes, "seed": args.seed,
                           "n_stones": args.n_stones, "gaits": args.gaits,
                           "families": results})
    if args.plots:
        from agents.experiments.plots import plot_scenario_family

        for label, result in results.items():
            path = plot_scenario_family(label, result["episodes"], result["step_length_m"],
                                        args.plots)
            print(f"wrote {path}")


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Register ``scenarios``."""
    from agents.cli.outputs import add_stream_arguments

    s = sub.add_parser("scenarios", help="distributions of the scenario families, with figures",
                       formatter_class=Formatter, description=DESCRIPTION)
    s.add_argument("--families", type=choice_list(tuple(FAMILIES)), default=tuple(FAMILIES),
                   metavar=",".join(FAMILIES), help="the families to survey")
    s.add_argument("--episodes", type=integer(1), default=50, help="episodes per family")
    s.add_argument("--seed", type=int, default=0, help="first reset seed")
    s.add_argument("--n-stones", type=integer(1, 10), default=10, help="stones per episode")
    s.add_argument("--gaits", choices=BACKUP_GAITS, default="library",
                   help="the gaits the feasibility tag searches: the shipped library's, or "
                        "the gait family's members (the six nearest each window)")
    s.add_argument("--plots", default=None, help="write one PNG per family into this folder")
    s.add_argument("--json", default=None, help="write the per-episode values here")
    add_stream_arguments(s, "episode")
    s.set_defaults(func=cmd_scenarios)
