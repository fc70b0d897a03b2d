"""``stepstone train``, ``train-curves``, ``train-sweep``: stable-baselines3 training runs."""

from __future__ import annotations

import argparse

from agents.cli.common import (
    Formatter,
    add_stone_arguments,
    integer,
    number,
    on_off,
    payload_range,
)
from agents.training.config import ALGOS, BASES, MODES, TrainConfig
from agents.training.sweep import BACKENDS
from safety_filter.options import ACCEPT_RULES, AUTHORITIES
from stepstone_gym.options import PHYSICS


def _seeds(text: str) -> list[int]:
    """``0,1,2``: distinct integer seeds."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}"
                                         ) from None
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds, got {text!r}")
    return seeds


def _config(args: argparse.Namespace, seed: int) -> TrainConfig:
    """The :class:`TrainConfig` of the shared training options."""
    return TrainConfig(
        algo=args.algo, mode=args.mode, filter_on=args.filter, authority=args.authority,
        verify_stones=args.verify_stones, accept=args.accept,
        steps=args.steps,
        n_envs=args.envs, seed=seed, repeat=args.repeat, residual_scale=args.residual_scale,
        base=args.base, hzd=args.hzd, physics=args.physics, scenario=args.scenario,
        difficulty=args.difficulty,
        payload_range=args.payload_range, n_stones=args.n_stones,
        max_seconds=args.max_seconds, n_steps=args.n_steps, learning_rate=args.lr,
        gamma=args.gamma, checkpoint_every=args.checkpoint_every, eval_every=args.eval_every,
        eval_episodes=args.eval_episodes)


def cmd_train(args: argparse.Namespace) -> int:
    """Train (or resume) a run and print where its policy was saved."""
    from agents.training.sb3 import train

    path = train(args.out, _config(args, args.seed), resume=args.resume,
                 progress=not args.quiet)
    print(f"wrote {path} and {path.with_suffix('.json')} (progress: {path.parent})")
    return 0


def cmd_curves(args: argparse.Namespace) -> int:
    """Write the learning curves of run folders as PNG and CSV."""
    from agents.training.curves import learning_curves

    learning_curves(args.runs, args.out, args.csv)
    print(f"wrote {args.out} and {args.csv or args.out.rsplit('.', 1)[0] + '.csv'}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Train every trial of a seed / hyperparameter grid and name the best."""
    from agents.training.sweep import parse_grid, sweep

    result = sweep(args.out, _config(args, args.seeds[0]), args.seeds,
                   parse_grid(args.grid), backend=args.backend, address=args.address)
    for name, summary in result["trials"].items():
        last = summary["eval"]
        score = "no evaluation" if last is None or last["success_rate"] is None else (
            f"eval success {last['success_rate']:.2f}, stones {last['mean_stones']:.1f}")
        print(f"{name}: {score} ({summary['dir']})")
    print(f"best: {result['best']}; wrote {args.out}/sweep.json")
    return 0


def _training_options(p: argparse.ArgumentParser) -> None:
    """The options of one run, shared by ``train`` and ``train-sweep``."""
    d = TrainConfig()
    p.add_argument("--algo", choices=ALGOS, default=d.algo, help="the RL algorithm")
    p.add_argument("--mode", choices=MODES, default=d.mode,
                   help="residual: correction of the base agent's torque; direct: the policy "
                        "alone")
    p.add_argument("--base", choices=BASES, default=d.base,
                   help="the residual's base agent: one HZD gait, or the gait library")
    p.add_argument("--hzd", choices=("robust", "nominal"), default=d.hzd,
                   help="the base agent's QP")
    p.add_argument("--filter", type=on_off, default=d.filter_on, metavar="on|off",
                   help="train through the safety filter")
    p.add_argument("--authority", choices=AUTHORITIES, default=d.authority,
                   help="the filter's policy authority: the tube on the backup's CLF, or "
                        "predictive (blocks verified on the backup's planning models)")
    p.add_argument("--verify-stones", type=integer(1), default=d.verify_stones,
                   help="predictive: stones a check verifies (default: the planner's horizon)")
    p.add_argument("--accept", choices=ACCEPT_RULES, default=d.accept,
                   help="predictive: accept a block whose verified margin is no lower than "
                        "the step's last accepted one (ratchet), or any that lands")
    p.add_argument("--steps", type=integer(1), default=d.steps, help="policy steps in total")
    p.add_argument("--envs", type=integer(1), default=d.n_envs,
                   help="parallel environments (one process each above 1)")
    p.add_argument("--repeat", type=integer(1), default=d.repeat,
                   help="ticks per policy step (1 kHz / K)")
    p.add_argument("--residual-scale", type=number(0.0, 2.0, strict=True),
                   default=d.residual_scale, help="largest residual, normalized torque "
                                                  "(x 150 N m)")
    p.add_argument("--physics", choices=PHYSICS, default=d.physics, help="physics backend")
    add_stone_arguments(p, d.scenario, d.difficulty)
    p.add_argument("--payload-range", type=payload_range, default=d.payload_range,
                   help="payload mass range LO:HI, kg")
    p.add_argument("--n-stones", type=integer(1), default=d.n_stones,
                   help="stones per episode (without it: unbounded)")
    p.add_argument("--max-seconds", type=number(0.0, strict=True), default=d.max_seconds,
                   help="episode time limit, simulated s")
    p.add_argument("--n-steps", type=integer(1), default=d.n_steps,
                   help="PPO rollout per env, policy steps (also the progress log's period)")
    p.add_argument("--lr", type=number(0.0, strict=True), default=d.learning_rate,
                   help="learning rate")
    p.add_argument("--gamma", type=number(0.0, 1.0, strict=True), default=d.gamma,
                   help="discount per policy step")
    p.add_argument("--checkpoint-every", type=integer(1), default=d.checkpoint_every,
                   help="policy steps between checkpoints")
    p.add_argument("--eval-every", type=integer(0), default=d.eval_every,
                   help="policy steps between held-out evaluations (0: none)")
    p.add_argument("--eval-episodes", type=integer(1), default=d.eval_episodes,
                   help="episodes per evaluation (filter on, deterministic policy)")


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add ``train``, ``train-curves`` and ``train-sweep`` to the ``stepstone`` parser."""
    t = sub.add_parser("train", help="train a policy (stable-baselines3), resumable",
                       formatter_class=Formatter)
    _training_options(t)
    t.add_argument("--seed", type=int, default=0, help="the run's seed")
    t.add_argument("--out", default="runs/policy",
                   help="the run's folder: checkpoints, progress.csv/.log, eval.csv, "
                        "TensorBoard, the final policy")
    t.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its newest checkpoint (same "
                        "options; --steps may grow)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    c = sub.add_parser("train-curves", help="learning curves of training runs (PNG, CSV)",
                       formatter_class=Formatter)
    c.add_argument("runs", nargs="+", help="run folders (one per seed)")
    c.add_argument("--out", default="runs/curves.png", help="the figure")
    c.add_argument("--csv", default=None, help="the table (without it: --out with .csv)")
    c.set_defaults(func=cmd_curves)

    s = sub.add_parser("train-sweep", help="seeds and hyperparameter grids (local or Ray Tune)",
                       formatter_class=Formatter)
    _training_options(s)
    s.add_argument("--seeds", type=_seeds, default=[0], help="comma-separated seeds")
    s.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a hyperparameter's values (a TrainConfig field, lr = learning_rate); "
                        "repeat for more keys")
    s.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: one trial after the other; ray: Ray Tune")
    s.add_argument("--address", default=None,
                   help="Ray cluster address (without it: a local Ray instance)")
    s.add_argument("--out", default="runs/sweep", help="the sweep's folder (one per trial)")
    s.set_defaults(func=cmd_sweep)
