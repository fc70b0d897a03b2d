"""What the subcommands share: argument types, the parser class, the table, JSON output.

One grammar for every subcommand: a list is comma-separated (``--payloads 0,5,10``,
``--physics hybrid,mujoco``, ``--filter on,off``; one value is a list of one), a range
is ``LO:HI`` (``--payload-range 0:15``), a count of stones is ``--n-stones`` and a
stones file ``--stones FILE``. Every type below checks its value with the library's
own validation (:mod:`stepstone_gym.validation`), so a bad value stops the command
before anything runs, with argparse's one-line error naming the option and exit code
2. Exit code 1 means "ran, and a constraint was violated or the walk failed".
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stepstone_gym.options import DIFFICULTIES, SCENARIOS
from stepstone_gym.validation import check_number, check_payload_range

__all__ = ["Formatter", "Parser", "add_env_arguments", "choice_list", "env_options",
           "existing_file", "integer", "number", "number_list", "number_range", "on_off",
           "payload_range", "shown_default", "write_json"]


def shown_default(value: Any, parse: Callable[[str], Any] | None = None) -> str:
    """A default as the user would type it on the command line.

    The option's type says how when it can (``parse.show``: a range is ``LO:HI``);
    otherwise a list is comma-separated, a boolean is on/off and a float is ``%g``.
    """
    show = getattr(parse, "show", None)
    if show is not None:
        return show(value)
    if isinstance(value, (list, tuple)):
        return ",".join(shown_default(v) for v in value)
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


class Formatter(argparse.RawDescriptionHelpFormatter):
    """Every ``--help`` shows the defaults, as typed, and keeps the descriptions' breaks.

    An option without a default (None, an empty list, a flag) says in its help what
    happens without it.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (action.nargs == 0 or not action.option_strings or default is None
                or default is argparse.SUPPRESS
                or (isinstance(default, (list, tuple)) and not default)):
            return text
        # argparse %-expands the help text: a literal % in the default must be doubled.
        return f"{text} (default: {shown_default(default, action.type)})".replace("%", "%%")


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error: ``prog: error: ... (see prog --help)``, exit 2."""

    def error(self, message: str) -> None:  # noqa: D102 (argparse's own method)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def write_json(path: str | None, data: dict | list) -> None:
    """Write ``data`` as indented JSON to ``path`` (if given) and say so."""
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {p}")


def _typed(parse: Callable[[str], Any], what: str,
           show: Callable[[Any], str] | None = None) -> Callable[[str], Any]:
    """An argparse type from a parser: ValueError becomes argparse's one-line error.

    ``show`` writes a value back as the user types it (the help's defaults:
    :func:`shown_default`).
    """
    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r} ({err})") from None
    convert.__name__ = what  # argparse names the type in "invalid <name> value"
    if show is not None:
        convert.show = show  # type: ignore[attr-defined]
    return convert


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("not a finite number")
    return value


def number(minimum: float | None = None, maximum: float | None = None,
           strict: bool = False) -> Callable[[str], float]:
    """A finite number within bounds (``strict``: > minimum)."""
    bound = []
    if minimum is not None:
        bound.append(f"{'>' if strict else '>='} {minimum:g}")
    if maximum is not None:
        bound.append(f"<= {maximum:g}")
    what = "a finite number" + (" " + " and ".join(bound) if bound else "")
    return _typed(lambda t: check_number("value", _float(t), minimum, maximum, strict), what)


def integer(minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """An integer within bounds."""
    def parse(text: str) -> int:
        value = int(text)
        if (minimum is not None and value < minimum) or (maximum is not None
                                                          and value > maximum):
            raise ValueError("out of range")
        return value
    bound = " ".join(b for b in (f">= {minimum}" if minimum is not None else "",
                                 f"<= {maximum}" if maximum is not None else "") if b)
    return _typed(parse, f"an integer {bound}".rstrip())


def number_range(minimum: float | None = None) -> Callable[[str], tuple[float, float]]:
    """``LO:HI`` with LO <= HI (and >= minimum)."""
    def parse(text: str) -> tuple[float, float]:
        lo, sep, hi = text.partition(":")
        if not sep:
            raise ValueError("missing ':'")
        low, high = _float(lo), _float(hi)
        if low > high or (minimum is not None and low < minimum):
            raise ValueError("need LO <= HI" + ("" if minimum is None else f", LO >= {minimum:g}"))
        return low, high
    return _typed(parse, "LO:HI", _show_range)


def _show_range(value: Sequence[float]) -> str:
    return ":".join(f"{x:g}" for x in value)


def _payload_range(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    return check_payload_range((_float(lo), _float(hi) if sep else _float(lo)))


payload_range = _typed(_payload_range, "LO:HI in kg with 0 <= LO <= HI", _show_range)


def number_list(minimum: float | None = None) -> Callable[[str], list[float]]:
    """Comma-separated finite numbers (>= minimum)."""
    def parse(text: str) -> list[float]:
        values = [_float(x) for x in text.split(",")]
        if minimum is not None and min(values) < minimum:
            raise ValueError(f"every value must be >= {minimum:g}")
        return values
    return _typed(parse, "comma-separated numbers")


def choice_list(choices: Sequence[str]) -> Callable[[str], tuple[str, ...]]:
    """A comma-separated list of ``choices`` (at least one, no repeats)."""
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v.strip() for v in text.split(","))
        bad = [v for v in values if v not in choices]
        if bad or len(set(values)) != len(values):
            raise ValueError(f"each of {', '.join(choices)}, once")
        return values
    return _typed(parse, "a comma-separated list of " + "|".join(choices))


def _on_off(text: str) -> bool:
    if text not in ("on", "off"):
        raise ValueError("on or off")
    return text == "on"


on_off = _typed(_on_off, "on or off")


def _existing_file(text: str) -> str:
    if not Path(text).is_file():
        raise ValueError("no such file")
    return text


existing_file = _typed(_existing_file, "an existing file")


def add_stone_arguments(parser: argparse.ArgumentParser, scenario: str = "random",
                        difficulty: str = "medium") -> None:
    """``--scenario`` and ``--difficulty`` (for "random"), with these defaults."""
    parser.add_argument("--scenario", choices=SCENARIOS, default=scenario,
                        help="stone scenario")
    parser.add_argument("--difficulty", choices=DIFFICULTIES, default=difficulty,
                        help="envelope of the random stones (stepstone scenarios shows them)")


def add_env_arguments(parser: argparse.ArgumentParser, scenario: str = "random") -> None:
    """The stone options every command that builds episodes shares.

    :func:`add_stone_arguments` and the feasibility tag (``--tag-feasibility``,
    ``--reject-infeasible``); :func:`env_options` turns them into
    :func:`agents.envs.make_env`'s arguments.
    """
    add_stone_arguments(parser, scenario)
    parser.add_argument("--tag-feasibility", action="store_true",
                        help="tag each episode with the gait library's feasibility "
                             "(info['feasible'])")
    parser.add_argument("--reject-infeasible", action="store_true",
                        help="redraw the stones until the gait library's planner finds a "
                             "plan for both ends of the payload set (implies the tag)")


def env_options(args: argparse.Namespace) -> dict[str, Any]:
    """``scenario``, ``difficulty`` and ``feasibility`` for :func:`agents.envs.make_env`."""
    feasibility = ("reject" if args.reject_infeasible
                   else "tag" if args.tag_feasibility else None)
    return {"scenario": args.scenario, "difficulty": args.difficulty,
            "feasibility": feasibility}
