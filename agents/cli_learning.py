"""``stepstone train`` and ``stepstone evaluate``: learned policies and agent comparisons.

:func:`add_subcommands` adds both to the ``stepstone`` parser (``agents.cli``);
``python -m agents.cli_learning train|evaluate ...`` runs them on their own.
"""

from __future__ import annotations

import argparse
import sys


def _on_off(text: str) -> bool:
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected 'on' or 'off', got {text!r}")
    return text == "on"


def _on_off_list(text: str) -> tuple[str, ...]:
    modes = tuple(m.strip() for m in text.split(",") if m.strip())
    for mode in modes:
        _on_off(mode)
    if not modes:
        raise argparse.ArgumentTypeError("expected on, off or on,off")
    return modes


def _payloads(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        low = float(lo)
        high = float(hi) if sep else low
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI in kg, got {text!r}") from None
    return low, high


def cmd_train(args: argparse.Namespace) -> int:
    """Train a policy and print where it was saved."""
    from agents.learning import train

    path = train(args.out, algo=args.algo, mode=args.mode, filter_on=args.filter,
                 steps=args.steps, n_envs=args.envs, seed=args.seed, log_dir=args.logs,
                 progress=not args.quiet, repeat=args.repeat, physics=args.physics,
                 scenario=args.scenario, residual_scale=args.residual_scale)
    print(f"wrote {path} and {path.with_suffix('.json')}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Evaluate agents on the same seeded episodes; print and write the table."""
    from agents.evaluation import evaluate

    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    result = evaluate(agents, filter_modes=args.filter, payloads=args.payloads,
                      episodes=args.episodes, scenario=args.scenario, seed=args.seed,
                      physics=args.physics, workers=args.workers, backend=args.backend,
                      address=args.address, max_seconds=args.max_seconds,
                      n_stones=args.stones, progress=not args.quiet)
    print(result.format_table())
    for path in ([result.write_json(args.json)] if args.json else []) + (
            [result.write_csv(args.csv)] if args.csv else []) + (
            result.plot(args.plots) if args.plots else []):
        print(f"wrote {path}")
    return 0


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate`` to a ``stepstone`` subparsers object."""
    t = subparsers.add_parser("train", help="train a policy (stable-baselines3)")
    t.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    t.add_argument("--mode", choices=["residual", "direct"], default="residual",
                   help="residual: correction of the HZD torque; direct: the policy alone")
    t.add_argument("--filter", type=_on_off, default=True, metavar="on|off",
                   help="train through the safety filter (default on)")
    t.add_argument("--steps", type=int, default=100_000, help="policy steps in total")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--envs", type=int, default=2, help="parallel environments")
    t.add_argument("--repeat", type=int, default=10, help="ticks per policy step (1 kHz / K)")
    t.add_argument("--residual-scale", type=float, default=0.1,
                   help="largest residual, normalized torque (x 150 N m)")
    t.add_argument("--physics", choices=["hybrid", "mujoco"], default="hybrid")
    t.add_argument("--scenario", choices=["random", "paper", "static"], default="random")
    t.add_argument("--out", default="runs/policy", help="folder of the saved policy")
    t.add_argument("--logs", default=None,
                   help="TensorBoard logs and checkpoints (default: the --out folder)")
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train)

    e = subparsers.add_parser("evaluate", help="compare agents on the same seeded episodes")
    e.add_argument("--agents", default="hzd,hzd-nominal",
                   help="comma-separated: hzd, hzd-nominal, ppo (the shipped policy), "
                        "ppo:PATH, sac:PATH")
    e.add_argument("--filter", type=_on_off_list, default=("on", "off"), metavar="on,off")
    e.add_argument("--payloads", type=_payloads, default=(0.0, 15.0), metavar="LO:HI",
                   help="payload range, kg (sampled per episode)")
    e.add_argument("--episodes", type=int, default=10)
    e.add_argument("--scenario", choices=["random", "paper", "static"], default="random")
    e.add_argument("--stones", type=int, default=10, help="stones per episode")
    e.add_argument("--seed", type=int, default=0, help="master seed of the episode seeds")
    e.add_argument("--workers", type=int, default=1, help="parallel episodes")
    e.add_argument("--backend", choices=["local", "ray"], default="local")
    e.add_argument("--address", default=None, help="Ray cluster address (default: local)")
    e.add_argument("--physics", choices=["hybrid", "mujoco"], default="hybrid")
    e.add_argument("--max-seconds", type=float, default=20.0,
                   help="episode time limit, simulated s")
    e.add_argument("--json", default=None, help="write the table and the episodes here")
    e.add_argument("--csv", default=None, help="write the table here")
    e.add_argument("--plots", default=None, help="write the figures into this folder")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_evaluate)


def main(argv: list[str] | None = None) -> int:
    """Run ``train`` or ``evaluate`` without the rest of ``stepstone``."""
    parser = argparse.ArgumentParser(prog="python -m agents.cli_learning", description=__doc__)
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
