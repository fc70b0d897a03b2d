"""The ``stepstone`` parser is built from light modules; its help prints defaults as typed."""

import argparse
import importlib
import json
import subprocess
import sys

import pytest

from agents.cli import build_parser
from agents.cli.common import number_list, on_off, payload_range, shown_default
from agents.cli.experiments import walk_report

#: Modules whose import takes seconds (compiled kernels, simulators, solvers, learning).
HEAVY = ("numba", "mujoco", "torch", "scipy", "stable_baselines3", "osqp", "daqp",
         "safety_filter.core.qp", "safety_filter.rabbit.fastpath", "safety_filter.filter.wrapper",
         "stepstone_gym.envs", "stepstone_gym.stones", "agents.hzd", "agents.factory",
         "agents.experiments.evaluation")

# Builds the parser, answers a bad argument and formats every subcommand's help, then
# names the heavy modules that got imported.
PROBE = """
import contextlib, io, json, sys
from agents.cli import main
from agents.cli.main import build_parser
codes = []
for argv in (["--help"], ["reproduce", "--bogus"], ["train", "--filter", "maybe"]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            main(argv)
        except SystemExit as stop:
            codes.append(stop.code)
stack = [build_parser()]
while stack:
    parser = stack.pop()
    parser.format_help()
    for action in parser._actions:
        if isinstance(action.choices, dict):
            stack.extend(action.choices.values())
print(json.dumps({"codes": codes, "heavy": [m for m in HEAVY if m in sys.modules]}))
"""


def _parsers() -> list[argparse.ArgumentParser]:
    """The ``stepstone`` parser and every (nested) subcommand's."""
    found, stack = [], [build_parser()]
    while stack:
        parser = stack.pop()
        found.append(parser)
        for action in parser._actions:
            if isinstance(action.choices, dict):
                stack.extend(action.choices.values())
    return found


def test_parsing_and_help_import_no_heavy_module():
    done = subprocess.run([sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{PROBE}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["codes"] == [0, 2, 2]
    assert result["heavy"] == []


def test_every_subcommand_help_works_and_shows_defaults_as_typed():
    parsers = _parsers()
    names = {p.prog for p in parsers}
    assert {"stepstone walk", "stepstone gait verify", "stepstone train"} <= names
    for parser in parsers:
        text = parser.format_help()
        for python_repr in ("(default: (", "(default: [", "default: True", "default: False",
                            "default: None"):
            assert python_repr not in text, f"{parser.prog}: {python_repr!r} in its help"
    helps = {p.prog: " ".join(p.format_help().split()) for p in parsers}
    assert "(default: on,off)" in helps["stepstone evaluate"]
    assert "(default: 0:15)" in helps["stepstone evaluate"]
    assert "(default: 0,5,10,15,20)" in helps["stepstone sweep"]
    assert "--filter on|off train through the safety filter (default: on)" in helps[
        "stepstone train"]
    assert "(default: 0.0003)" in helps["stepstone train"]


@pytest.mark.parametrize("value, parse, typed", [
    ((0.0, 15.0), payload_range, "0:15"),
    ((2.5, 2.5), payload_range, "2.5:2.5"),
    ([0.0, 5.0, 12.5], number_list(0.0), "0,5,12.5"),
    (("on", "off"), None, "on,off"),
    (True, on_off, "on"),
    (False, on_off, "off"),
    (20.0, None, "20"),
    (3e-4, None, "0.0003"),
    (100, None, "100"),
    ("hzd-library", None, "hzd-library"),
])
def test_a_default_is_shown_as_the_user_types_it(value, parse, typed):
    assert shown_default(value, parse) == typed
    if parse is not None:  # and typing it gives the default back
        assert parse(typed) == (list(value) if isinstance(value, list) else value)


def _rows(n: int) -> list[dict]:
    return [{"index": i, "step_length_m": 0.40 + 0.01 * (i % 2), "duration_s": 0.4,
             "peak_torque_Nm": 80.0, "min_N_over_mg": 0.5, "max_F_over_N": 0.2}
            for i in range(1, n + 1)]


def test_a_long_walk_prints_its_ends_and_the_statistics_of_every_step():
    text = walk_report(_rows(100))
    lines = text.splitlines()
    assert len(lines) < 20
    steps = [line.split()[0] for line in lines[2:9]]
    assert steps == ["1", "2", "3", "...", "98", "99", "100"]
    assert "94 more steps" in lines[5]
    speed = next(line for line in lines if line.strip().startswith("speed m/s")).split()
    # lengths alternate 0.40 / 0.41 m over 0.4 s: mean 1.0125 m/s, min 1, max 1.025
    assert [float(x) for x in speed[2:]] == [1.0125, 0.0125, 1.0, 1.025]
    assert "over 100 steps" in text


def test_a_short_walk_prints_every_step():
    lines = walk_report(_rows(7)).splitlines()
    assert [line.split()[0] for line in lines[2:9]] == [str(i) for i in range(1, 8)]
    assert walk_report([]) == "no step completed"


@pytest.mark.parametrize("package", ["agents", "safety_filter"])
def test_every_lazily_exported_name_resolves(package):
    module = importlib.import_module(package)
    for name in module.__all__:
        assert getattr(module, name) is not None, name
    with pytest.raises(AttributeError):
        module.no_such_name  # noqa: B018


def test_the_backend_choices_are_the_registry():
    from safety_filter.core.qp import BACKENDS, available_backends
    from safety_filter.options import QP_BACKENDS, installed_backends

    assert tuple(BACKENDS) == tuple(QP_BACKENDS)
    assert installed_backends() == available_backends()


def test_sigterm_stops_a_command_as_ctrl_c_does_and_the_handler_is_restored(monkeypatch):
    import argparse
    import importlib
    import signal

    cli = importlib.import_module("agents.cli.main")  # the module (agents.cli.main is
    # also the name of the function the package exports)

    seen = []

    def command(args):
        seen.append(signal.getsignal(signal.SIGTERM))
        cli._terminate(signal.SIGTERM, None)  # what a SIGTERM now does inside a command

    parser = argparse.ArgumentParser()
    parser.set_defaults(func=command, command="fake")
    monkeypatch.setattr(cli, "build_parser", lambda: parser)

    def handler(signum, frame):
        raise AssertionError("the caller's handler")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        assert cli.main([]) == 130  # the interrupted exit code, one line on stderr
        assert seen == [cli._terminate]
        assert signal.getsignal(signal.SIGTERM) is handler
    finally:
        signal.signal(signal.SIGTERM, previous)
