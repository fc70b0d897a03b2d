"""Experiment subcommands: walk, reproduce, sweep, evaluate, report, render."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents.cli.common import (
    Formatter,
    add_env_arguments,
    choice_list,
    env_options,
    existing_file,
    integer,
    number,
    number_list,
    payload_range,
    write_json,
)
from agents.experiments.options import (
    DEFAULT_ATTACKERS,
    DEFAULT_REFERENCE,
    FALSIFY_STONES,
    FILTER_MODES,
    GAIT_SETS,
)
from agents.experiments.tables import format_table
from safety_filter.options import (
    ACCEPT_RULES,
    BACKUP_GAITS,
    CONTROLLERS,
    DEFAULT_BACKEND,
    installed_backends,
)
from stepstone_gym.options import PHYSICS

STEP_COLUMNS = [
    ("index", "step", "d"), ("step_length_m", "length m", ".4f"),
    ("duration_s", "dur s", ".3f"), ("peak_torque_Nm", "max|u| Nm", ".1f"),
    ("min_N_over_mg", "min N/mg", ".3f"), ("max_F_over_N", "max|F/N|", ".3f"),
]
#: Steps ``walk`` prints at each end of a longer walk (the JSON has every step).
WALK_EDGE_STEPS = 3
STATS_COLUMNS = [("figure", "", "s"), ("mean", "mean", ".4f"), ("sd", "sd", ".4f"),
                 ("min", "min", ".4f"), ("max", "max", ".4f")]


def walk_report(rows: list[dict], edge: int = WALK_EDGE_STEPS) -> str:
    """The steps of a walk, compact: the first and last ``edge`` steps and statistics.

    A walk on flat ground settles on its gait's orbit, so its steps repeat: the table
    shows its two ends (all steps when there are few), and the length, duration and
    speed of every step are summarized as mean, standard deviation, min and max.
    """
    if not rows:
        return "no step completed"
    if len(rows) <= 2 * edge + 1:
        table = format_table(rows, STEP_COLUMNS)
    else:
        lines = format_table(rows[:edge] + rows[-edge:], STEP_COLUMNS).splitlines()
        width = max(len("step"), len(str(rows[-1]["index"])))  # the step column's
        lines.insert(2 + edge, f"{'...':>{width}}  ({len(rows) - 2 * edge} more steps; "
                               "--json writes every step)")
        table = "\n".join(lines)
    length = np.array([r["step_length_m"] for r in rows])
    duration = np.array([r["duration_s"] for r in rows])
    stats = [{"figure": name, "mean": x.mean(), "sd": x.std(), "min": x.min(), "max": x.max()}
             for name, x in (("length m", length), ("duration s", duration),
                             ("speed m/s", length / duration))]
    return f"{table}\n\nover {len(rows)} steps:\n{format_table(stats, STATS_COLUMNS)}"


def cmd_walk(args: argparse.Namespace) -> int:
    """Walk with the HZD controller (nominal CLF-QP) through the environment."""
    from agents.envs import make_env
    from agents.experiments.runner import run_episode, step_table
    from agents.gait_design.verify import post_impact_coordinates
    from agents.hzd import HZDAgent, HZDConfig, HZDController
    from stepstone_gym.gait import load_gait
    from stepstone_gym.robot import Leg
    from stepstone_gym.stones import static_stones

    gait = load_gait(args.gait)
    agent = HZDAgent(controller=HZDController(HZDConfig(backend=args.backend), gait=gait))
    # Flat ground: static stones at the gait's step length, windows wide open.
    stones = static_stones(args.steps, gait.info["verification"]["step_length_m"], 0.3)
    env = make_env(args.physics, stones=stones, payload_kg=args.payload,
                   max_seconds=3.0 * args.steps, gait=gait)
    log = run_episode(env, agent, max_steps=args.steps, progress=not args.quiet)
    env.close()
    rows = step_table(log)
    print(walk_report(rows))
    failure = None if log.success else (log.termination or "timeout")
    # Post-impact state (first tick of each step) against the closed-loop fixed point.
    x_star = np.asarray(gait.info["verification"]["fixed_point"])
    dist = None
    if log.touchdowns:
        i = int(np.searchsorted(log.step_index, log.step_index.max(), side="left"))
        x = post_impact_coordinates(log.q[i], log.qd[i], Leg(int(log.stance[i])))
        dist = float(np.linalg.norm(x - x_star))
    summary = {
        "physics": args.physics, "payload_kg": args.payload, "steps_requested": args.steps,
        "steps_completed": len(log.touchdowns), "failure": failure,
        "peak_torque_Nm": float(np.abs(log.u).max()) if len(log.u) else None,
        "min_N_over_mg": min((r["min_N_over_mg"] for r in rows), default=None),
        "max_F_over_N": max((r["max_F_over_N"] for r in rows), default=None),
        "post_impact_distance_to_fixed_point": dist,
        "simulated_s": float(log.t[-1]) if len(log.t) else 0.0,
        "steps": rows,
    }
    print(f"\nsteps completed: {summary['steps_completed']}/{args.steps}   failure: {failure}")
    if rows:
        print(f"peak |u| {summary['peak_torque_Nm']:.1f} N m   min N/mg "
              f"{summary['min_N_over_mg']:.3f}   max |F/N| {summary['max_F_over_N']:.3f}")
    if dist is not None:
        print(f"last post-impact state: distance to the closed-loop fixed point {dist:.2e}")
    write_json(args.json, summary)
    if args.plots:
        from agents.experiments.plots import plot_walk, run_title

        title = run_title("HZD (nominal CLF-QP)", args.payload, args.physics,
                          f"{args.steps} steps on flat ground")
        for p in plot_walk(log, args.plots, title):
            print(f"wrote {p}")
    return 0 if failure is None else 1


REPRODUCE_COLUMNS = [
    ("index", "step", "d"), ("l_min", "l_min m", ".3f"), ("l_max", "l_max m", ".3f"),
    ("landing_m", "landing m", ".3f"), ("margin_m", "margin m", ".4f"),
    ("min_N_over_mg", "min N/mg", ".3f"), ("max_F_over_N", "max|F/N|", ".3f"),
    ("max_torque_Nm", "max|u| Nm", ".1f"), ("relaxed_ticks", "relaxed", "d"),
]


def cmd_reproduce(args: argparse.Namespace) -> int:
    """The paper's Section 6 experiment on the hybrid model."""
    from agents.experiments.reproduce import ReproduceSettings, reproduce, settings_agent
    from safety_filter.rabbit.rows import RabbitUncertainty
    from stepstone_gym.gait import load_gait
    from stepstone_gym.stones import StoneSequence, paper_stones

    stones = StoneSequence.load(args.stones) if args.stones else paper_stones()
    # A gait or bounds file of one's own means one gait.
    settings = ReproduceSettings(controller=args.controller, payload_kg=args.payload,
                                 steps=args.steps,
                                 gaits="single" if args.gait or args.uncertainty
                                 else args.gaits)
    unc = RabbitUncertainty.load(args.uncertainty) if args.uncertainty else None
    gait = load_gait(args.gait) if args.gait else None
    agent = settings_agent(settings, unc, backend=args.backend, gait=gait,
                           physics=args.physics)
    result, report = reproduce(settings, stones, agent, physics=args.physics,
                               progress=not args.quiet)
    rows = [dict(st, l_min=st["window_m"][0], l_max=st["window_m"][1]) for st in report["steps"]]
    print(format_table(rows, REPRODUCE_COLUMNS))
    v = report["violations"]
    print(f"\n{args.controller} controller ({report['gaits']}), {args.physics} physics, "
          f"payload {args.payload} kg: "
          f"{report['steps_completed']}/{args.steps} steps, failure {report['failure']}, "
          f"landings inside {report['landings_inside']}/{report['steps_completed']}")
    slack = ", ".join(f"{k} {x:.3g}" for k, x in report["max_slack"].items())
    print(f"violating ticks {report['violating_ticks']} ("
          + ", ".join(f"{k} {n}" for k, n in v.items())
          + f"); relaxed QP ticks {report['relaxed_ticks']} (max slack: {slack or 'none'})")
    print(f"ticks with a joint at 150 N m: {report['saturated_share']:.1%} "
          f"({report['saturated_late_share']:.0%} of them in a step's last 100 ms)")
    if "gait_choices" in report:
        print("gait per step (library index): " + " ".join(map(str, report["gait_choices"])))
    write_json(args.json, report)
    if args.figures:
        from agents.experiments.plots import plot_contact, plot_stones, plot_torques, run_title

        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        tag = f"{args.controller}_{args.payload:g}kg_{args.physics}"
        title = run_title(args.controller, args.payload, args.physics, report["gaits"])
        for p in (plot_stones(result, out / f"fig3_stones_{tag}.png", title),
                  plot_contact(result, out / f"fig4_contact_{tag}.png", title,
                               report.get("gait_choices")),
                  plot_torques(result, out / f"torques_{tag}.png", title)):
            print(f"wrote {p}")
    return 0 if report["violating_ticks"] == 0 and report["failure"] is None else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    """Reproduce over payloads, controllers and physics: the README's tables."""
    from agents.cli.outputs import check_outputs, drop_default_stream, interrupted

    records = check_outputs(args, stream=True)
    try:
        from agents.experiments.sweep import sweep, sweep_table

        reports = sweep(args.payloads, args.controllers, args.physics,
                        gaits=args.gaits, steps=args.steps,
                        workers=args.workers, records=records, resume=args.resume)
        print(sweep_table(reports))
        write_json(args.json, reports)
        drop_default_stream(args, records)
        return 0
    except KeyboardInterrupt as stop:
        return interrupted("sweep", stop)


EVALUATE_DESCRIPTION = """\
Runs every agent with every filter mode on the same seeded episodes and prints the
report. Every output path is checked before the first episode. With --json (or
--records), each finished episode's record is appended to a JSON-lines stream (by
default the --json path with .jsonl, removed once the report is written), so that no
finished episode is lost: Ctrl-C stops the workers at once, says in one line how many
episodes finished (exit code 130), and the same command with --resume runs only the
episodes the stream lacks and writes the report of the whole run."""
FALSIFY_DESCRIPTION = """\
Runs attacker policies through the default safety filter on each physics and stone
family (payload drawn per episode in the declared 0-15 kg), on the same seeded
episodes for every attacker, and judges each configuration: on the rigid hybrid model
(what the rows certify) no violating tick, no failure, every episode reaching the last
stone; on MuJoCo (measured, not certified) at most 0.1 % violating ticks, no failure.
Exit code 1: some configuration missed a target (the table says which and how)."""
#: The file options of the evaluation report (evaluate, report); --plots is a folder.
REPORT_FILES = ("json", "csv", "markdown")


def policy_group(text: str) -> tuple[str, tuple[str, ...]]:
    """``LABEL=SPEC,SPEC,...``: one learned agent trained with several seeds."""
    from agents.factory import is_learned

    label, sep, specs = text.partition("=")
    members = tuple(m.strip() for m in specs.split(",") if m.strip())
    if not sep or not label.strip() or len(members) < 2:
        raise argparse.ArgumentTypeError(
            f"expected LABEL=SPEC,SPEC,... with two or more specs, got {text!r}")
    bad = [m for m in members if not is_learned(m)]
    if bad:
        raise argparse.ArgumentTypeError(
            f"expected learned agent specs (ppo:PATH, ...), got {', '.join(bad)}")
    return label.strip(), members


def add_reference_arguments(parser: argparse.ArgumentParser) -> None:
    """The reference configuration of the paired comparisons (evaluate, report)."""
    parser.add_argument("--reference", default=DEFAULT_REFERENCE[0],
                        help="the agent every other configuration is compared with, "
                             "episode by episode (skipped when it did not run)")
    parser.add_argument("--reference-filter", choices=FILTER_MODES,
                        default=DEFAULT_REFERENCE[1], help="the reference's filter mode")


def _add_planning_payloads(parser: argparse.ArgumentParser) -> None:
    """``--planning-payloads``: the filter's planning models."""
    parser.add_argument("--planning-payloads", type=number_list(0.0), default=None,
                        metavar="KG,KG,...",
                        help="payloads of the filter's planning models (default: the "
                             "declared set's ends, 0,15)")


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Evaluate agents on the same seeded episodes; print and write the report."""
    from agents.cli.outputs import check_outputs, drop_default_stream, interrupted

    records = check_outputs(args, files=REPORT_FILES, folders=("plots",), stream=True)
    try:
        from agents.experiments.evaluation import EvaluationConfig, evaluate

        config = EvaluationConfig(
            agents=tuple(a.strip() for a in args.agents.split(",") if a.strip()),
            filter_modes=args.filter, payloads=args.payload_range, episodes=args.episodes,
            first_episode=args.first_episode, seed=args.seed, **env_options(args),
            physics=args.physics, n_stones=args.n_stones, max_seconds=args.max_seconds,
            groups=dict(args.policy_group or []),
            reference=(args.reference, args.reference_filter), accept=args.accept,
            planning_payloads=args.planning_payloads)
        result = evaluate(config, workers=args.workers, backend=args.backend,
                          address=args.address, progress=not args.quiet, records=records,
                          resume=args.resume)
        code = _write_report(result, args)
        drop_default_stream(args, records)
        return code
    except KeyboardInterrupt as stop:
        return interrupted("evaluate", stop)


def cmd_falsify(args: argparse.Namespace) -> int:
    """Attack the safety filter; print the verdicts; exit 1 when a target is missed."""
    from agents.cli.outputs import check_outputs, drop_default_stream, interrupted

    records = check_outputs(args, files=("json", "markdown"), stream=True)
    try:
        from agents.experiments.falsify import FalsifyConfig, falsify, family_stream

        config = FalsifyConfig(
            agents=tuple(a.strip() for a in args.agents.split(",") if a.strip()),
            physics=args.physics, stones=args.stones, episodes=args.episodes,
            payloads=args.payload_range, seed=args.seed, n_stones=args.n_stones,
            max_seconds=args.max_seconds, backup=args.backup, accept=args.accept,
            planning_payloads=args.planning_payloads)
        result = falsify(config, workers=args.workers, progress=not args.quiet,
                         records=records, resume=args.resume)
    except KeyboardInterrupt as stop:
        return interrupted("falsify", stop)
    print(result.format_table())
    print("(violating ticks: share of all ticks, the project's one definition; touchdown "
          "transient: within the soft contact's settling time of a touchdown; failures: "
          "episode ends other than the last stone or the time limit)")
    if result.broken:
        print("\ncounterexamples (the worst episodes, each replayed alone by its command):")
        print(result.format_counterexamples())
    if args.markdown:
        md = Path(args.markdown)
        md.parent.mkdir(parents=True, exist_ok=True)
        md.write_text(result.format_table(markdown=True) + "\n")
        print(f"wrote {md}")
    write_json(args.json, result.to_json())
    for stones in config.stones:
        drop_default_stream(args, family_stream(records, stones))
    return 1 if result.broken else 0


def cmd_report(args: argparse.Namespace) -> int:
    """Join evaluations' JSON files into one report; print and write it."""
    from agents.cli.outputs import check_outputs
    from agents.experiments.report import Evaluation

    check_outputs(args, files=REPORT_FILES, folders=("plots",))
    evaluations = []
    for path in args.files:
        try:
            evaluations.append(Evaluation.read_json(path))
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{path}: not an evaluation's JSON ({exc})") from exc
    result = Evaluation.merge(evaluations, reference=(args.reference, args.reference_filter))
    return _write_report(result, args)


def _write_report(result, args: argparse.Namespace) -> int:
    """Print an evaluation's tables and write the files ``args`` names (evaluate, report)."""
    from agents.experiments.paired import PAIRED_ALPHA

    print(result.format_table(report=args.report))
    print("(stones: touchdowns per episode; success: 95 % Wilson score interval; "
          "+- : 95 % Student-t half widths over episodes; KG columns: successes / "
          "episodes per payload band)")
    if result.groups:
        print()
        print(result.format_groups())
        print("(IQM over seeds x payload bands, 95 % stratified bootstrap interval)")
    if result.paired:
        print()
        print(result.format_paired())
        print("(paired by episode seed; 'better': more episodes only the agent succeeds in, "
              f"exact McNemar p < {PAIRED_ALPHA})")
    if args.markdown:
        md = Path(args.markdown)
        md.parent.mkdir(parents=True, exist_ok=True)
        tables = [result.format_table(markdown=True, report=args.report)]
        tables += [result.format_groups(markdown=True)] if result.groups else []
        tables += [result.format_paired(markdown=True)] if result.paired else []
        md.write_text("\n\n".join(tables) + "\n")
        print(f"wrote {md}")
    for path in ([result.write_json(args.json)] if args.json else []) + (
            [result.write_csv(args.csv)] if args.csv else []) + (
            result.plot(args.plots) if args.plots else []):
        print(f"wrote {path}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """Render an episode of an agent to a video file."""
    from agents.envs import make_env
    from agents.factory import check_agent_spec, make_agent
    from stepstone_gym.rendering import write_video
    from stepstone_gym.stones import paper_stones

    check_agent_spec(args.agent)
    agent = make_agent(args.agent, seed=args.seed)
    env = make_env(args.physics, stones=paper_stones(), payload_kg=args.payload,
                   max_seconds=args.seconds, render_mode="rgb_array", width=args.width,
                   height=args.height)
    every = max(1, int(round(1000 / args.fps)))  # the env renders at its 1 kHz tick
    obs, _ = env.reset(seed=args.seed)
    frames = [env.render()]
    for k in range(int(args.seconds * 1000)):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        if k % every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    path = write_video(frames, args.out, fps=1000 / every)
    print(f"wrote {path} ({len(frames)} frames, episode end: "
          f"{info['termination'] or ('success' if info['success'] else 'time')})")
    return 0


def _add_gait_set(parser: argparse.ArgumentParser) -> None:
    """``--gaits`` (and its shorthand ``--single-gait``): the gaits a walk switches among."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--gaits", choices=GAIT_SETS, default="library",
                       help="single: the shipped gait alone (the paper's setup); library: "
                            "the shipped gaits, switched by rollouts at each step start; "
                            "family: the gait family's members, planned likewise")
    group.add_argument("--single-gait", dest="gaits", action="store_const", const="single",
                       help="the same as --gaits single")


def _add_walk_outputs(parser: argparse.ArgumentParser, json_help: str, figures: str,
                      figures_help: str) -> None:
    """``--backend``, ``--json``, the figure folder option ``figures`` and ``--quiet``.

    The options that walk and reproduce end with; only the help of the two outputs and
    the figure option's name differ.
    """
    parser.add_argument("--backend", choices=installed_backends(), default=DEFAULT_BACKEND,
                        help="QP backend")
    parser.add_argument("--json", default=None, help=json_help)
    parser.add_argument(figures, default=None, help=figures_help)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add the experiment subcommands to the ``stepstone`` parser."""
    from agents.cli.outputs import add_stream_arguments

    p = sub.add_parser("walk", help="walk RABBIT with the HZD controller (nominal CLF-QP)",
                       formatter_class=Formatter)
    p.add_argument("--steps", type=integer(1), default=100, help="touchdowns to walk")
    p.add_argument("--payload", type=number(0.0), default=0.0, help="torso payload, kg")
    p.add_argument("--physics", choices=PHYSICS, default="hybrid", help="physics backend")
    p.add_argument("--gait", type=existing_file, default=None,
                   help="gait JSON (default: the shipped gait)")
    _add_walk_outputs(p, "write the results here", "--plots", "write plots into this folder")
    p.set_defaults(func=cmd_walk)

    r = sub.add_parser("reproduce", help="the paper's Section 6 experiment",
                       formatter_class=Formatter,
                       description="Walk the paper's ten moving stones with a torso payload "
                                   "the controller does not know.\nExit code 1: the run "
                                   "violated a constraint or did not reach the last stone.")
    r.add_argument("--controller", choices=CONTROLLERS, default="robust",
                   help="robust (certified bounds) or nominal (the paper's comparison)")
    r.add_argument("--payload", type=number(0.0), default=15.0, help="torso payload, kg")
    r.add_argument("--steps", type=integer(1), default=10, help="stones walked")
    r.add_argument("--stones", type=existing_file, default=None,
                   help="stone profiles JSON (default: the paper's ten)")
    r.add_argument("--uncertainty", type=existing_file, default=None,
                   help="calibrated bounds JSON of one gait (implies one gait)")
    r.add_argument("--gait", type=existing_file, default=None,
                   help="gait JSON (implies one gait)")
    _add_gait_set(r)
    r.add_argument("--physics", choices=PHYSICS, default="hybrid", help="physics backend")
    _add_walk_outputs(r, "write the report here", "--figures",
                      "write Fig. 3 / Fig. 4 into this folder")
    r.set_defaults(func=cmd_reproduce)

    w = sub.add_parser("sweep", help="reproduce over payloads, controllers and physics",
                       formatter_class=Formatter)
    w.add_argument("--payloads", type=number_list(0.0), default=[0.0, 5.0, 10.0, 15.0, 20.0],
                   metavar="KG,KG,...", help="true payloads, kg")
    w.add_argument("--controllers", type=choice_list(CONTROLLERS),
                   default=("robust", "nominal"), metavar="robust,nominal",
                   help="controllers")
    w.add_argument("--physics", type=choice_list(PHYSICS), default=("hybrid",),
                   metavar="hybrid,mujoco", help="physics backends")
    _add_gait_set(w)
    w.add_argument("--steps", type=integer(1), default=10, help="stones per run")
    w.add_argument("--workers", type=integer(1), default=1, help="processes")
    w.add_argument("--json", default=None, help="write every report here")
    add_stream_arguments(w, "run")
    w.set_defaults(func=cmd_sweep)

    _add_evaluate_command(sub)
    _add_falsify_command(sub)
    _add_report_command(sub)

    v = sub.add_parser("render", help="render an episode to a video file",
                       formatter_class=Formatter,
                       description="Headless: MUJOCO_GL=egl is used when no display is "
                                   "set.")
    v.add_argument("--out", default="walk.mp4", help="video file (.mp4 or .gif)")
    v.add_argument("--agent", default="hzd",
                   help="an agent spec, as in evaluate (hzd, hzd-nominal, ppo, ...)")
    v.add_argument("--physics", choices=PHYSICS, default="mujoco", help="physics backend")
    v.add_argument("--payload", type=number(0.0), default=0.0, help="torso payload, kg")
    v.add_argument("--seconds", type=number(0.0, strict=True), default=5.0,
                   help="simulated time, s")
    v.add_argument("--fps", type=number(0.0, 1000.0, strict=True), default=30.0,
                   help="frames per second of the video")
    v.add_argument("--width", type=integer(16, 4096), default=480, help="pixels")
    v.add_argument("--height", type=integer(16, 4096), default=360, help="pixels")
    v.add_argument("--seed", type=int, default=0, help="reset seed")
    v.set_defaults(func=cmd_render)


def _add_evaluate_command(sub: argparse._SubParsersAction) -> None:
    """Add ``evaluate`` (agents compared on the same seeded episodes)."""
    from agents.cli.outputs import add_stream_arguments

    e = sub.add_parser("evaluate", help="compare agents on the same seeded episodes",
                       formatter_class=Formatter, description=EVALUATE_DESCRIPTION)
    e.add_argument("--agents", default="hzd,hzd-nominal",
                   help="comma-separated: hzd, hzd-nominal (one gait), hzd-library, "
                        "hzd-library-nominal (the gait library), hzd-family (the gait "
                        "family), random, bang-bang, swing-push, negate, sinusoid, ppo "
                        "(the shipped policy), ppo:PATH, sac:PATH, ppo-residual-library"
                        "[:PATH] (the residual composed on the gait library), "
                        "random-residual-library (an untrained, random residual on it)")
    e.add_argument("--policy-group", type=policy_group, action="append", default=None,
                   metavar="LABEL=SPEC,SPEC,...",
                   help="one learned agent trained with several seeds (repeatable): each "
                        "policy runs as an agent, and the report gives the IQM of their "
                        "success with a stratified bootstrap interval")
    e.add_argument("--report", choices=("compact", "full"), default="compact",
                   help="compact: one row per configuration; full: every figure per "
                        "configuration and payload band (the JSON/CSV always have all)")
    e.add_argument("--filter", type=choice_list(FILTER_MODES), default=("on", "off"),
                   metavar="on,off,predictive,family",
                   help="with the safety filter (on: tube authority; predictive: blocks "
                        "verified on the backup's planning models; family: tube authority "
                        "over the gait family's backup) and/or without")
    e.add_argument("--accept", choices=ACCEPT_RULES, default=None,
                   help="predictive authority's acceptance rule (default: a learned "
                        "policy's trained rule, else ratchet)")
    _add_planning_payloads(e)
    e.add_argument("--payload-range", type=payload_range, default=(0.0, 15.0),
                   metavar="LO:HI", help="payload range, kg (sampled per episode)")
    e.add_argument("--episodes", type=integer(1), default=10, help="episodes per agent")
    e.add_argument("--first-episode", type=integer(0), default=0,
                   help="the first of the master seed's episodes to run (extend an earlier "
                        "evaluation, then join both with `stepstone report`)")
    add_env_arguments(e)
    e.add_argument("--n-stones", type=integer(1), default=10, help="stones per episode")
    e.add_argument("--seed", type=int, default=0, help="master seed of the episode seeds")
    e.add_argument("--workers", type=integer(1), default=1, help="parallel episodes")
    e.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="where the episodes run")
    e.add_argument("--address", default=None, help="Ray cluster address (default: local)")
    e.add_argument("--physics", type=choice_list(PHYSICS), default=("hybrid",),
                   metavar="hybrid,mujoco", help="physics backends")
    e.add_argument("--max-seconds", type=number(0.0, strict=True), default=20.0,
                   help="episode time limit, simulated s")
    e.add_argument("--json", default=None, help="write the table and the episodes here")
    e.add_argument("--csv", default=None, help="write the table here")
    e.add_argument("--markdown", default=None,
                   help="write the report's table (and the groups') as markdown here")
    e.add_argument("--plots", default=None, help="write the figures into this folder")
    add_stream_arguments(e, "episode")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    add_reference_arguments(e)
    e.set_defaults(func=cmd_evaluate)


def _add_falsify_command(sub: argparse._SubParsersAction) -> None:
    """Add ``falsify`` (attacks on the safety filter, judged per physics)."""
    from agents.cli.outputs import add_stream_arguments

    f = sub.add_parser("falsify", help="attack the safety filter, judge it per physics",
                       formatter_class=Formatter, description=FALSIFY_DESCRIPTION)
    f.add_argument("--agents", default=",".join(DEFAULT_ATTACKERS),
                   help="comma-separated attackers: random, bang-bang, swing-push (the "
                        "swing leg pushed forward late in each step), negate (its last "
                        "torque negated each tick), sinusoid, or any agent spec of evaluate")
    f.add_argument("--physics", type=choice_list(PHYSICS), default=("hybrid", "mujoco"),
                   metavar="hybrid,mujoco", help="physics backends")
    f.add_argument("--stones", type=choice_list(FALSIFY_STONES), default=("paper", "medium"),
                   metavar=",".join(FALSIFY_STONES), help="stone families")
    f.add_argument("--episodes", type=integer(1), default=100,
                   help="episodes per attacker, physics and stones")
    f.add_argument("--payload-range", type=payload_range, default=(0.0, 15.0),
                   metavar="LO:HI", help="hidden payload range, kg (sampled per episode)")
    f.add_argument("--seed", type=int, default=0, help="master seed of the episode seeds")
    f.add_argument("--n-stones", type=integer(1), default=10, help="stones per episode")
    f.add_argument("--max-seconds", type=number(0.0, strict=True), default=20.0,
                   help="episode time limit, simulated s")
    f.add_argument("--backup", choices=BACKUP_GAITS, default="library",
                   help="the filter's backup gaits: the shipped library or the gait family")
    f.add_argument("--accept", choices=ACCEPT_RULES, default=None,
                   help="the filter with predictive authority and this acceptance rule "
                        "(default: the default filter, tube authority)")
    _add_planning_payloads(f)
    f.add_argument("--workers", type=integer(1), default=1, help="parallel episodes")
    f.add_argument("--json", default=None, help="write the verdicts and the records here")
    f.add_argument("--markdown", default=None, help="write the verdict table here")
    add_stream_arguments(f, "episode")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=cmd_falsify)


def _add_report_command(sub: argparse._SubParsersAction) -> None:
    """Add ``report`` (one evaluation report joined from ``evaluate --json`` files)."""
    r = sub.add_parser("report", help="one report over evaluations' JSON files",
                       formatter_class=Formatter,
                       description="Joins the episode records of `evaluate --json` files "
                                   "(run separately, e.g. one agent at a time, on the same "
                                   "seeds) and recomputes the tables, the seed groups and "
                                   "the paired comparisons.")
    r.add_argument("files", nargs="+", help="evaluations' JSON files")
    r.add_argument("--report", choices=("compact", "full"), default="compact",
                   help="compact: one row per configuration; full: per payload band too")
    r.add_argument("--json", default=None, help="write the joined evaluation here")
    r.add_argument("--csv", default=None, help="write the table here")
    r.add_argument("--markdown", default=None, help="write the tables as markdown here")
    r.add_argument("--plots", default=None, help="write the figures into this folder")
    add_reference_arguments(r)
    r.set_defaults(func=cmd_report)
