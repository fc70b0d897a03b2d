"""Gait and bounds subcommands: ``gait optimize``, ``gait verify``, ``calibrate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from agents.cli.common import (
    Formatter,
    choice_list,
    existing_file,
    integer,
    number,
    number_range,
    payload_range,
    write_json,
)
from agents.experiments.options import PAYLOAD_SOURCES
from agents.experiments.tables import format_table
from safety_filter.options import BOUNDS
from stepstone_gym.options import DIFFICULTIES


def cmd_gait_optimize(args: argparse.Namespace) -> int:
    """Optimize the periodic gait, verify it in closed loop and save it."""
    from agents.gait_design.optimize import GaitSpec, optimize_gait
    from agents.gait_design.verify import verify_gait
    from stepstone_gym.gait import Gait

    overrides = {k: v for k, v in (("max_F_over_N", args.max_F_over_N),
                                   ("min_N_over_mg", args.min_N_over_mg),
                                   ("max_torque", args.max_torque)) if v is not None}
    for key, value in (("step_length", args.step_length), ("speed", args.speed)):
        if value is not None:
            overrides[key] = value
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


def cmd_gait_family(args: argparse.Namespace) -> int:
    """Design (or resume) the gait family by continuation and save it, or check it."""
    from agents.gait_design.family import FamilySpec, check_family, design_family
    from safety_filter.rabbit.library import shipped_library

    if args.check:
        from stepstone_gym.family import load_family

        rows = check_family(load_family(args.family), per_interval=args.per_interval,
                            log=lambda line: print(line, flush=True))
        write_json(args.json, rows)
        bad = [r["parameter_m"] for r in rows if not r["within_limits"]]
        print(f"{len(rows) - len(bad)}/{len(rows)} interpolated gaits within the paper's "
              f"limits, {sum(r['within_design'] for r in rows)} within the design margins")
        return 1 if bad else 0
    seeds = [entry.gait for entry in shipped_library(robust=False)]
    family = design_family(FamilySpec(), seeds, args.work_dir,
                           log=lambda line: print(line, flush=True))
    family.save(args.out)
    lo, hi = family.range
    print(f"wrote {args.out}: {len(family.members)} members, {lo:.3f}-{hi:.3f} m")
    missing = family.info["not_designed"]
    if missing:
        print(f"not designed: {', '.join(f'{L:.3f}' for L in missing)} m")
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
    from agents.gait_design.verify import verify_gait
    from stepstone_gym.gait import load_gait

    gait = load_gait(args.gait)
    report = verify_gait(gait, warmup_steps=args.warmup)
    _print_verify(report)
    write_json(args.json, report)
    if args.store:
        from importlib import resources

        from stepstone_gym.gait import GAIT_FILE, Gait

        path = Path(args.gait or resources.files("stepstone_gym") / "data" / GAIT_FILE)
        Gait(alpha=gait.alpha, theta_plus=gait.theta_plus, theta_minus=gait.theta_minus,
             info=dict(gait.info, verification=report)).save(path)
        print(f"stored the verification in {path}")
    return 0 if report["poincare_eig_max"] < 1.0 else 1


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate the uncertainty bounds over a payload range."""
    from safety_filter.rabbit.rows import calibrate
    from stepstone_gym.gait import load_gait

    unc = calibrate(payload_range=args.payload_range,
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


def bounds_table(report: dict, markdown: bool = False) -> str:
    """A check-bounds report as a table per row and per state source, and its summary.

    Args:
        report: :func:`safety_filter.rabbit.certify.check_bounds`'s report (or its JSON).
        markdown: a markdown table instead of fixed-width text.
    """
    rows = [{"row": name, **figures} for name, figures in report["by_row"].items()]
    rows += [{"row": f"[{name}]", **figures} for name, figures in report["by_source"].items()]
    table = format_table(rows, [("row", "row", "s"), ("rows_checked", "checked", "d"),
                                ("exceedances", "exceeded", "d"),
                                ("max_exceedance", "max rel.", ".2e")], markdown=markdown)
    return (f"{table}\n\n{report['bounds']} bounds, payloads {report['payload_range_kg']} kg: "
            f"{report['exceedances']} of {report['rows_checked']} rows exceeded their bound "
            f"(relative tolerance {report['tolerance']:g}); max relative excess "
            f"{report['max_exceedance']:.3g} ({report['wall_s']:.0f} s)")


def cmd_check_bounds(args: argparse.Namespace) -> int:
    """Falsification campaign of the robust rows' bounds; exit 1 if one is exceeded."""
    from safety_filter.rabbit.certify import check_bounds

    report = check_bounds(samples=args.samples, seed=args.seed,
                          payload_range=args.payload_range, bounds=args.bounds)
    print(bounds_table(report))
    write_json(args.json, report)
    return 0 if report["exceedances"] == 0 else 1


def payloads_table(report: dict, markdown: bool = False) -> str:
    """A check-payloads report as a table per source of states, and its summary.

    Args:
        report: :func:`agents.experiments.payloads.check_payloads`'s report (or its JSON).
        markdown: a markdown table instead of fixed-width text.
    """
    rows = [{"source": name, **figures} for name, figures in report["by_source"].items()]
    rows.append({"source": "all", **report["overall"]})
    table = format_table(rows, [("source", "states from", "s"),
                                ("step_starts", "step starts", "d"),
                                ("plans_verified", "plans verified", "d"),
                                ("interior_misses", "interior misses", "d"),
                                ("miss_ends_max_m", "misses' ends max m", ".4f"),
                                ("misses_centre_verified", "centre verifies too", "d"),
                                ("deficit_max_m", "max deficit m", ".4f"),
                                ("deficit_p99_m", "p99 deficit m", ".4f"),
                                ("interior_worse_share", "interior worse", ".2f")],
                         markdown=markdown)
    grid = ", ".join(f"{p:g}" for p in report["payloads_kg"])
    o = report["overall"]
    missed = ("" if o["miss_ends_max_m"] is None else
              f", where the ends' margin was at most {o['miss_ends_max_m']:.4f} m")
    return (f"{table}\n\nplanning models at the ends of {grid} kg: of {o['plans_verified']} "
            f"plans both ends verify, {o['interior_misses']} miss a stone at an interior "
            f"payload{missed}; on the others an interior payload's margin is at most "
            f"{o['deficit_max_m']:.4f} m below the ends' ({report['wall_s']:.0f} s)")


def cmd_check_payloads(args: argparse.Namespace) -> int:
    """The end models' verdict at interior payloads; exit 1 if an interior payload misses."""
    from agents.experiments.payloads import check_payloads

    report = check_payloads(args.sources, episodes=args.episodes, seed=args.seed,
                            difficulty=args.difficulty, grid=args.grid)
    print(payloads_table(report))
    write_json(args.json, report)
    return 0 if report["overall"]["interior_misses"] == 0 else 1


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add the gait and bounds subcommands to the ``stepstone`` parser."""
    g = sub.add_parser("gait", help="design or verify the periodic HZD gait",
                       formatter_class=Formatter)
    gsub = g.add_subparsers(dest="gait_command", required=True)
    o = gsub.add_parser("optimize", help="optimize the gait and save it",
                        formatter_class=Formatter)
    o.add_argument("--out", default="gait.json", help="gait JSON to write")
    o.add_argument("--degree", type=integer(3, 10), default=5, help="Bezier degree")
    o.add_argument("--max-iter", type=integer(1), default=200, help="SLSQP iterations")
    o.add_argument("--step-length", type=number_range(0.0), default=None, metavar="LO:HI",
                   help="step length range, m (default: the design's)")
    o.add_argument("--speed", type=number_range(0.0), default=None, metavar="LO:HI",
                   help="speed range, m/s (default: the design's)")
    o.add_argument("--max-F-over-N", dest="max_F_over_N", type=number(0.0, strict=True),
                   default=None,
                   help="largest |F/N| along the orbit (default: the design's)")
    o.add_argument("--min-N-over-mg", dest="min_N_over_mg", type=number(0.0), default=None,
                   help="smallest N/(m g) along the orbit (default: the design's)")
    o.add_argument("--max-torque", type=number(0.0, strict=True), default=None,
                   help="largest |u| along the orbit, N m (default: the design's)")
    o.add_argument("--start-from", type=existing_file, default=None,
                   help="gait JSON whose decision vector starts the optimization")
    o.add_argument("--quiet", action="store_true", help="no optimizer output")
    o.set_defaults(func=cmd_gait_optimize)
    f = gsub.add_parser("family", help="design the gait family (continuation, resumable)",
                        formatter_class=Formatter)
    f.add_argument("--work-dir", default="gait_family", help="one JSON per member, reused")
    f.add_argument("--out", default="gait_family.json", help="family JSON to write")
    f.add_argument("--check", action="store_true",
                   help="check the interpolated gaits between the members instead "
                        "(exit code 1: one misses the paper's limits)")
    f.add_argument("--family", type=existing_file, default=None,
                   help="family JSON to check (default: the shipped one)")
    f.add_argument("--per-interval", type=integer(1), default=1,
                   help="interpolated gaits checked between neighbouring members")
    f.add_argument("--json", default=None, help="write the check's rows here")
    f.set_defaults(func=cmd_gait_family)
    v = gsub.add_parser("verify", help="closed-loop verification of a gait",
                        formatter_class=Formatter,
                        description="Exit code 1: the closed-loop orbit is not stable.")
    v.add_argument("--gait", type=existing_file, default=None,
                   help="gait JSON (default: the shipped gait)")
    v.add_argument("--warmup", type=integer(1), default=30,
                   help="steps to the closed-loop fixed point")
    v.add_argument("--json", default=None, help="write the report here")
    v.add_argument("--store", action="store_true",
                   help="write the verification (closed-loop fixed point) into the gait file")
    v.set_defaults(func=cmd_gait_verify)

    c = sub.add_parser("calibrate", help="calibrated (sampled) uncertainty bounds",
                       formatter_class=Formatter)
    c.add_argument("--payload-range", type=payload_range, default=(0.0, 15.0),
                   metavar="LO:HI", help="payload range, kg")
    c.add_argument("--payload-x", type=number(0.0), default=0.0,
                   help="payload x offset range +/- this, m")
    c.add_argument("--samples", type=integer(1), default=8000, help="sampled states")
    c.add_argument("--margin", type=number(0.0), default=0.1,
                   help="relative widening of the boxes")
    c.add_argument("--seed", type=int, default=0, help="sampling seed")
    c.add_argument("--gait", type=existing_file, default=None,
                   help="gait JSON whose tube is sampled (default: the shipped gait)")
    c.add_argument("--out", default="rabbit_uncertainty.json", help="bounds JSON to write")
    c.set_defaults(func=cmd_calibrate)

    k = sub.add_parser("check-bounds", help="try to break the robust rows' bounds (sampling)",
                       formatter_class=Formatter,
                       description="Exit code 1: some bound was exceeded.")
    k.add_argument("--samples", type=integer(1), default=10000,
                   help="(state, payload, mu) samples")
    k.add_argument("--seed", type=int, default=0, help="sampling seed")
    k.add_argument("--payload-range", type=payload_range, default=(0.0, 15.0),
                   metavar="LO:HI", help="the declared payload set, kg")
    k.add_argument("--bounds", choices=BOUNDS, default="certified", help="which bounds")
    k.add_argument("--json", default=None, help="write the report here")
    k.set_defaults(func=cmd_check_bounds)
    _add_check_payloads(sub)


def _add_check_payloads(sub: argparse._SubParsersAction) -> None:
    """The ``check-payloads`` subcommand."""
    y = sub.add_parser("check-payloads",
                       help="the planning models' verdict at the payloads between them",
                       formatter_class=Formatter,
                       description="Exit code 1: a plan both ends verify misses a stone at "
                                   "an interior payload.")
    y.add_argument("--sources", type=choice_list(PAYLOAD_SOURCES), default=PAYLOAD_SOURCES,
                   metavar=",".join(PAYLOAD_SOURCES),
                   help="the walks whose step starts are checked")
    y.add_argument("--episodes", type=integer(1), default=10, help="episodes per source")
    y.add_argument("--seed", type=int, default=0, help="the episodes' master seed")
    y.add_argument("--difficulty", choices=DIFFICULTIES, default="medium",
                   help="the random stones' difficulty")
    y.add_argument("--grid", type=integer(3), default=5,
                   help="payloads of the grid over 0-15 kg, ends included (odd)")
    y.add_argument("--json", default=None, help="write the report here")
    y.set_defaults(func=cmd_check_payloads)
