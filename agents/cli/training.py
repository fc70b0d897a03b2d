"""``stepstone train``: stable-baselines3 training with or without the safety filter."""

from __future__ import annotations

import argparse

from agents.cli.common import Formatter, integer, number, on_off
from agents.training.config import ALGOS, MODES
from stepstone_gym.envs.config import PHYSICS, SCENARIOS


def cmd_train(args: argparse.Namespace) -> int:
    """Train a policy and print where it was saved."""
    from agents.training.sb3 import train

    path = train(args.out, algo=args.algo, mode=args.mode, filter_on=args.filter,
                 steps=args.steps, n_envs=args.envs, seed=args.seed, log_dir=args.logs,
                 progress=not args.quiet, repeat=args.repeat, physics=args.physics,
                 scenario=args.scenario, residual_scale=args.residual_scale)
    print(f"wrote {path} and {path.with_suffix('.json')}")
    return 0


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add ``train`` to the ``stepstone`` parser."""
    t = sub.add_parser("train", help="train a policy (stable-baselines3)",
                       formatter_class=Formatter)
    t.add_argument("--algo", choices=ALGOS, default="ppo", help="the RL algorithm")
    t.add_argument("--mode", choices=MODES, default="residual",
                   help="residual: correction of the HZD torque; direct: the policy alone")
    t.add_argument("--filter", type=on_off, default=True, metavar="on|off",
                   help="train through the safety filter")
    t.add_argument("--steps", type=integer(1), default=100_000, help="policy steps in total")
    t.add_argument("--seed", type=int, default=0, help="the run's seed")
    t.add_argument("--envs", type=integer(1), default=2, help="parallel environments")
    t.add_argument("--repeat", type=integer(1), default=10,
                   help="ticks per policy step (1 kHz / K)")
    t.add_argument("--residual-scale", type=number(0.0, 2.0, strict=True), default=0.1,
                   help="largest residual, normalized torque (x 150 N m)")
    t.add_argument("--physics", choices=PHYSICS, default="hybrid", help="physics backend")
    t.add_argument("--scenario", choices=SCENARIOS, default="random", help="stone scenario")
    t.add_argument("--out", default="runs/policy", help="folder of the saved policy")
    t.add_argument("--logs", default=None,
                   help="TensorBoard logs and checkpoints (default: the --out folder)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)
