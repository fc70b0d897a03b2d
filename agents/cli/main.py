"""The ``stepstone`` command line: experiments, gait design, calibration, training.

One module per group of subcommands (:mod:`agents.cli.experiments`,
:mod:`agents.cli.gait`, :mod:`agents.cli.training`); the benchmarks are ``make bench``.

The parser is built from light modules only: the options' values come from
:mod:`stepstone_gym.options`, :mod:`safety_filter.options`,
:mod:`agents.experiments.options` and :mod:`agents.training.config`, and each ``cmd_*``
imports what it runs, so ``--help`` and a bad argument answer before numba, MuJoCo, the
QP solvers or torch load.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import stepstone_gym
from agents.cli import experiments, gait, scenarios, training
from agents.cli.common import Formatter, Parser
from agents.cli.outputs import interrupted

DESCRIPTION = ("RABBIT on moving stepping stones: the paper's experiment, agent "
               "evaluation, gait design, uncertainty bounds and training.")
EXIT_CODES = ("exit codes: 0 done; 1 ran, and a constraint was violated or a walk failed; "
              "2 bad input (one line on stderr).")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``stepstone``."""
    parser = Parser(prog="stepstone", description=DESCRIPTION, formatter_class=Formatter,
                    epilog=EXIT_CODES)
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {stepstone_gym.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in (experiments, gait, training, scenarios):
        group.add_subcommands(sub)
    return parser


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM as Ctrl-C: the same clean stop (workers ended, finished records kept)."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``stepstone`` command: 0 done, 1 ran and failed, 2 bad input.

    Bad values are caught by the argument types (argparse's one-line error, exit 2); a
    value that only the library can judge (a malformed stones file, an infeasible
    setting) is reported the same way, in one line, without a traceback. Ctrl-C ends
    any command with one line saying what it kept (exit 130), and so does SIGTERM (a
    ``timeout`` or a job scheduler), so that a process pool's workers are stopped with
    it rather than left running.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as err:
        parser.exit(2, f"{parser.prog} {args.command}: error: {err}\n")
    except KeyboardInterrupt as stop:
        return interrupted(args.command, stop)
    finally:
        # A caller's own handler is back once the command ends (None: one set outside
        # Python, which cannot be put back from here).
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
