"""The ``stepstone`` command line: experiments, gait design, calibration, training.

One module per group of subcommands (:mod:`agents.cli.experiments`,
:mod:`agents.cli.gait`, :mod:`agents.cli.training`); the benchmarks are ``make bench``.
"""

from __future__ import annotations

import argparse
import sys

from agents.cli import experiments, gait, training

DESCRIPTION = ("RABBIT on moving stepping stones: the paper's experiment, agent "
               "evaluation, gait design, uncertainty calibration and training.")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``stepstone``."""
    parser = argparse.ArgumentParser(prog="stepstone", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True)
    for group in (experiments, gait, training):
        group.add_subcommands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``stepstone`` command."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
