"""The ``stepstone`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _write_json(path: str | None, data: dict | list) -> None:
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {p}")


def _floats(text: str) -> list[float]:
    """Comma-separated numbers, e.g. "0,5,10"."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise SystemExit(f"expected comma-separated numbers, got {text!r}") from None


def _table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Format rows as a fixed-width table; columns are (key, header, format)."""
    head = "  ".join(f"{h:>{max(len(h), 8)}}" for _, h, _ in columns)
    lines = [head, "-" * len(head)]
    for r in rows:
        cells = []
        for key, h, fmt in columns:
            v = r.get(key)
            text = "-" if v is None else format(v, fmt)
            cells.append(f"{text:>{max(len(h), 8)}}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


STEP_COLUMNS = [
    ("index", "step", "d"), ("step_length_m", "length m", ".4f"),
    ("duration_s", "dur s", ".3f"), ("peak_torque_Nm", "max|u| Nm", ".1f"),
    ("min_N_over_mg", "min N/mg", ".3f"), ("max_F_over_N", "max|F/N|", ".3f"),
]


def cmd_walk(args: argparse.Namespace) -> int:
    """Walk with the HZD controller (nominal CLF-QP) through the environment."""
    from agents.experiment import make_env, run_episode, step_table
    from agents.hzd import HZDAgent, HZDConfig, HZDController
    from agents.walking import post_impact_coordinates
    from stepstone_gym.gait import load_gait
    from stepstone_gym.robot import Leg
    from stepstone_gym.stones import static_stones

    gait = load_gait(args.gait)
    agent = HZDAgent(controller=HZDController(HZDConfig(backend=args.backend), gait=gait))
    # Flat ground: static stones at the gait's step length, windows wide open.
    stones = static_stones(args.steps, gait.info["verification"]["step_length_m"], 0.3)
    env = make_env(args.physics, stones, args.payload, max_seconds=3.0 * args.steps,
                   gait=gait)
    log = run_episode(env, agent, max_steps=args.steps, progress=not args.quiet)
    env.close()
    rows = step_table(log)
    print(_table(rows, STEP_COLUMNS))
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
    _write_json(args.json, summary)
    if args.plots:
        from agents.plots import plot_walk

        for p in plot_walk(log, args.plots):
            print(f"wrote {p}")
    return 0 if failure is None else 1


def cmd_gait_optimize(args: argparse.Namespace) -> int:
    """Optimize the periodic gait, verify it in closed loop and save it."""
    from agents.gait_design import GaitSpec, optimize_gait
    from agents.walking import verify_gait
    from stepstone_gym.gait import Gait

    overrides = {k: v for k, v in (("max_F_over_N", args.max_F_over_N),
                                   ("min_N_over_mg", args.min_N_over_mg),
                                   ("max_torque", args.max_torque)) if v is not None}
    for key, value in (("step_length", args.step_length), ("speed", args.speed)):
        if value is not None:
            overrides[key] = tuple(float(v) for v in value.split(":"))
    spec = GaitSpec(degree=args.degree, max_iter=args.max_iter, **overrides)
    x0 = None
    if args.start_from:
        # Continuation from a feasible design: far more reliable than the hand-built
        # initial guess when the requirements change.
        from stepstone_gym.gait import load_gait

        x0 = np.asarray(load_gait(args.start_from).info["decision_vector"])
    gait, ev, ok = optimize_gait(spec, x0=x0, verbose=not args.quiet)
    print(f"optimizer: {gait.info['optimizer']['message']} (constraints met: {ok})")
    if not ok:
        print("gait optimize: the optimum violates the design constraints", file=sys.stderr)
        return 1
    report = verify_gait(gait)
    info = dict(gait.info, verification=report)
    gait = Gait(alpha=gait.alpha, theta_plus=gait.theta_plus, theta_minus=gait.theta_minus,
                info=info)
    out = Path(args.out)
    gait.save(out)
    print(f"wrote {out}")
    _print_verify(report)
    return 0


def _print_verify(report: dict) -> None:
    keys = ["fixed_point_residual", "hzd_fixed_point_residual", "poincare_eig_max",
            "step_length_m", "speed_mps", "step_duration_s", "peak_torque_Nm",
            "min_N_over_mg", "max_F_over_N", "min_swing_clearance_m"]
    for k in keys:
        print(f"{k:>28}: {report[k]:.6g}")
    eig = ", ".join(f"{v:.3g}" for v in report["poincare_eigenvalue_magnitudes"])
    print(f"{'|eig| of the Poincare Jacobian':>28}: {eig}")


def cmd_gait_verify(args: argparse.Namespace) -> int:
    """Verify a gait in the closed-loop hybrid simulation."""
    from agents.walking import verify_gait
    from stepstone_gym.gait import load_gait

    gait = load_gait(args.gait)
    report = verify_gait(gait, warmup_steps=args.warmup)
    _print_verify(report)
    _write_json(args.json, report)
    if args.store:
        from importlib import resources

        from stepstone_gym.gait import GAIT_FILE, Gait

        path = Path(args.gait or resources.files("stepstone_gym") / "data" / GAIT_FILE)
        Gait(alpha=gait.alpha, theta_plus=gait.theta_plus, theta_minus=gait.theta_minus,
             info=dict(gait.info, verification=report)).save(path)
        print(f"stored the verification in {path}")
    return 0 if report["poincare_eig_max"] < 1.0 else 1


REPRODUCE_COLUMNS = [
    ("index", "step", "d"), ("l_min", "l_min m", ".3f"), ("l_max", "l_max m", ".3f"),
    ("landing_m", "landing m", ".3f"), ("margin_m", "margin m", ".4f"),
    ("min_N_over_mg", "min N/mg", ".3f"), ("max_F_over_N", "max|F/N|", ".3f"),
    ("max_torque_Nm", "max|u| Nm", ".1f"), ("infeasible_ticks", "infeas.", "d"),
]


def cmd_reproduce(args: argparse.Namespace) -> int:
    """The paper's Section 6 experiment on the hybrid model."""
    from agents.reproduce import ReproduceSettings, reproduce, settings_agent
    from safety_filter.rabbit import RabbitUncertainty
    from stepstone_gym.gait import load_gait
    from stepstone_gym.stones import StoneSequence, paper_stones

    stones = StoneSequence.load(args.stones) if args.stones else paper_stones()
    # A gait or bounds file of one's own means one gait; otherwise the shipped library.
    settings = ReproduceSettings(controller=args.controller, payload_kg=args.payload,
                                 steps=args.steps,
                                 gait_library=not (args.single_gait or args.gait
                                                   or args.uncertainty))
    unc = RabbitUncertainty.load(args.uncertainty) if args.uncertainty else None
    gait = load_gait(args.gait) if args.gait else None
    agent = settings_agent(settings, stones, unc, backend=args.backend, gait=gait)
    result, report = reproduce(settings, stones, agent, physics=args.physics,
                               progress=not args.quiet)
    rows = [dict(st, l_min=st["window_m"][0], l_max=st["window_m"][1]) for st in report["steps"]]
    print(_table(rows, REPRODUCE_COLUMNS))
    v = report["violations"]
    print(f"\n{args.controller} controller ({report['gaits']}), {args.physics} physics, "
          f"payload {args.payload} kg: "
          f"{report['steps_completed']}/{args.steps} steps, failure {report['failure']}, "
          f"landings inside {report['landings_inside']}/{report['steps_completed']}")
    print("violating ticks: " + ", ".join(f"{k} {n}" for k, n in v.items())
          + f"; infeasible (relaxed) QP ticks {report['infeasible_ticks']}")
    if "gait_choices" in report:
        print("gait per step (library index): " + " ".join(map(str, report["gait_choices"])))
    _write_json(args.json, report)
    if args.figures:
        from agents.plots import plot_contact, plot_stones

        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        tag = f"{args.controller}_{args.payload:g}kg"
        for p in (plot_stones(result, out / f"fig3_stones_{tag}.png"),
                  plot_contact(result, out / f"fig4_contact_{tag}.png")):
            print(f"wrote {p}")
    return 0 if report["total_violations"] == 0 and report["failure"] is None else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    """Reproduce over payloads, controllers and physics: the README's tables."""
    from agents.reproduce import sweep, sweep_table

    for name in args.physics.split(","):
        if name not in ("hybrid", "mujoco"):
            raise SystemExit(f"--physics: hybrid and/or mujoco, got {name!r}")
    reports = sweep(_floats(args.payloads), args.controllers.split(","),
                    args.physics.split(","), gait_library=not args.single_gait,
                    steps=args.steps, workers=args.workers)
    print(sweep_table(reports))
    _write_json(args.json, reports)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate the uncertainty bounds over a payload range."""
    from safety_filter.rabbit import calibrate
    from stepstone_gym.gait import load_gait

    unc = calibrate(payload_range=(args.payload_min, args.payload_max),
                    payload_x_range=(-args.payload_x, args.payload_x), n_states=args.samples,
                    margin=args.margin, seed=args.seed,
                    gait=load_gait(args.gait) if args.gait else None)
    env = unc.envelope()
    for name, b in env.items():
        r = b.box()
        print(f"{name:>8}: |Delta1| <= {np.abs(np.r_[b.Delta1_lo, b.Delta1_hi]).max():9.3g}   "
              f"max Delta2 radius {r.Delta2_max.max():.3g}   (envelope over {len(unc.bins)} "
              "phase bins)")
    unc.save(args.out)
    print(f"wrote {args.out}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """Render an episode of an agent to a video file."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from agents.experiment import make_env
    from agents.reproduce import make_agent
    from stepstone_gym.rendering import write_video
    from stepstone_gym.stones import paper_stones

    if args.agent not in ("hzd", "hzd-nominal"):
        print("render: --agent must be hzd or hzd-nominal", file=sys.stderr)
        return 2
    agent = make_agent("robust" if args.agent == "hzd" else "nominal")
    env = make_env(args.physics, paper_stones(), args.payload, max_seconds=args.seconds,
                   render_mode="rgb_array", width=args.width, height=args.height)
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


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmarks, print a table and write JSON."""
    from agents.bench import run_benchmarks

    results = run_benchmarks(quick=args.quick)
    _write_json(args.json, results)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``stepstone``."""
    parser = argparse.ArgumentParser(prog="stepstone", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("walk", help="walk RABBIT with the HZD controller")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--payload", type=float, default=0.0, help="torso payload, kg")
    p.add_argument("--physics", choices=["hybrid", "mujoco"], default="hybrid")
    p.add_argument("--gait", default=None, help="gait JSON (default: the shipped gait)")
    p.add_argument("--backend", default="daqp", help="QP backend")
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--plots", default=None, help="write plots into this folder")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_walk)

    g = sub.add_parser("gait", help="design or verify the periodic HZD gait")
    gsub = g.add_subparsers(dest="gait_command", required=True)
    o = gsub.add_parser("optimize", help="optimize the gait and save it")
    o.add_argument("--out", default="gait.json")
    o.add_argument("--degree", type=int, default=5)
    o.add_argument("--max-iter", type=int, default=200)
    o.add_argument("--step-length", default=None, help="LO:HI, m")
    o.add_argument("--speed", default=None, help="LO:HI, m/s")
    o.add_argument("--max-F-over-N", dest="max_F_over_N", type=float, default=None)
    o.add_argument("--min-N-over-mg", dest="min_N_over_mg", type=float, default=None)
    o.add_argument("--max-torque", type=float, default=None, help="N m")
    o.add_argument("--start-from", default=None,
                   help="gait JSON whose decision vector starts the optimization")
    o.add_argument("--quiet", action="store_true")
    o.set_defaults(func=cmd_gait_optimize)
    v = gsub.add_parser("verify", help="closed-loop verification of a gait")
    v.add_argument("--gait", default=None, help="gait JSON (default: the shipped gait)")
    v.add_argument("--warmup", type=int, default=30, help="steps to the closed-loop fixed point")
    v.add_argument("--json", default=None)
    v.add_argument("--store", action="store_true",
                   help="write the verification (closed-loop fixed point) into the gait file")
    v.set_defaults(func=cmd_gait_verify)

    r = sub.add_parser("reproduce", help="the paper's Section 6 experiment")
    r.add_argument("--controller", choices=["robust", "nominal"], default="robust")
    r.add_argument("--payload", type=float, default=15.0, help="torso payload, kg")
    r.add_argument("--steps", type=int, default=10)
    r.add_argument("--stones", default=None, help="stone profiles JSON (default: the paper's)")
    r.add_argument("--uncertainty", default=None,
                   help="uncertainty bounds JSON (default: the shipped 0-15 kg calibration)")
    r.add_argument("--gait", default=None,
                   help="gait JSON (default: the shipped gait; recalibrate for another)")
    r.add_argument("--single-gait", action="store_true",
                   help="walk on the shipped gait alone (the paper's setup) instead of "
                        "switching among the shipped gaits (0.425/0.38/0.36 m) by rollouts "
                        "at each step start (agents.gait_library; the default unless "
                        "--gait or --uncertainty is given)")
    r.add_argument("--physics", choices=["hybrid", "mujoco"], default="hybrid")
    r.add_argument("--backend", default=None, help="QP backend (default: daqp)")
    r.add_argument("--json", default=None)
    r.add_argument("--figures", default=None, help="write Fig. 3 / Fig. 4 here")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_reproduce)

    w = sub.add_parser("sweep", help="reproduce over payloads, controllers and physics "
                                     "(a markdown table)")
    w.add_argument("--payloads", default="0,5,10,15,20", help="comma-separated kg")
    w.add_argument("--controllers", default="robust,nominal")
    w.add_argument("--physics", default="hybrid", help="hybrid, mujoco or both (comma)")
    w.add_argument("--single-gait", action="store_true", help="the shipped gait alone")
    w.add_argument("--steps", type=int, default=10)
    w.add_argument("--workers", type=int, default=1, help="processes")
    w.add_argument("--json", default=None, help="write every report here")
    w.set_defaults(func=cmd_sweep)

    c = sub.add_parser("calibrate", help="uncertainty bounds from the model")
    c.add_argument("--payload-min", type=float, default=0.0)
    c.add_argument("--payload-max", type=float, default=15.0)
    c.add_argument("--payload-x", type=float, default=0.0,
                   help="payload x offset range +/- this, m")
    c.add_argument("--samples", type=int, default=8000)
    c.add_argument("--margin", type=float, default=0.1)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--gait", default=None, help="gait JSON whose tube is sampled")
    c.add_argument("--out", default="rabbit_uncertainty.json")
    c.set_defaults(func=cmd_calibrate)

    v = sub.add_parser("render", help="render an episode to a video file")
    v.add_argument("--out", default="walk.mp4")
    v.add_argument("--agent", default="hzd", help="hzd (robust) or hzd-nominal")
    v.add_argument("--physics", choices=["hybrid", "mujoco"], default="mujoco")
    v.add_argument("--payload", type=float, default=0.0)
    v.add_argument("--seconds", type=float, default=5.0)
    v.add_argument("--fps", type=float, default=30.0)
    v.add_argument("--width", type=int, default=480)
    v.add_argument("--height", type=int, default=360)
    v.add_argument("--seed", type=int, default=0)
    v.set_defaults(func=cmd_render)

    from agents.cli_learning import add_subcommands

    add_subcommands(sub)  # train, evaluate

    b = sub.add_parser("bench", help="benchmarks: a table on screen, JSON on disk")
    b.add_argument("--json", default="benchmarks/results.json")
    b.add_argument("--quick", action="store_true", help="fewer repetitions")
    b.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``stepstone`` command."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
