"""The ``stepstone`` command line: one-line errors with exit code 2, help, JSON keys."""

import json
import subprocess
import sys

import pytest

from agents.cli import build_parser, main

SUBCOMMANDS = ["walk", "reproduce", "sweep", "evaluate", "render", "gait optimize",
               "gait verify", "calibrate", "check-bounds", "train", "report"]


@pytest.mark.parametrize("argv, option", [
    (["reproduce", "--payload", "-5"], "--payload"),
    (["reproduce", "--payload", "nan"], "--payload"),
    (["reproduce", "--steps", "0"], "--steps"),
    (["reproduce", "--stones", "missing.json"], "--stones"),
    (["evaluate", "--payload-range", "5:1"], "--payload-range"),
    (["evaluate", "--payload-range=-1:3"], "--payload-range"),
    (["evaluate", "--filter", "maybe"], "--filter"),
    (["gait", "optimize", "--speed", "0.9"], "--speed"),
    (["render", "--fps", "0"], "--fps"),
    (["sweep", "--physics", "hybrid,gpu"], "--physics"),
    (["sweep", "--payloads", "0,x"], "--payloads"),
    (["check-bounds", "--samples", "-1"], "--samples"),
    (["train", "--residual-scale", "5"], "--residual-scale"),
])
def test_bad_input_is_one_line_and_exit_code_2(capsys, argv, option):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert option in err and "error" in err and "Traceback" not in err


def test_an_error_only_the_library_sees_is_one_line_too(capsys, tmp_path):
    """A stones file that exists but is malformed: no traceback, exit 2."""
    bad = tmp_path / "stones.json"
    bad.write_text('{"half_width": 0.025, "steps": [{"kind": "sine", "offset": 0.4}]}')
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--stones", str(bad), "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "amplitude" in err, err


def test_unknown_agent_is_refused_before_any_episode_runs(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--agents", "hzd,foo", "--episodes", "1"])
    assert exc.value.code == 2
    assert "unknown agent 'foo'" in capsys.readouterr().err


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_has_help_with_defaults(capsys, command):
    with pytest.raises(SystemExit) as exc:
        main([*command.split(), "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "(default:" in out and "``" not in out


def test_every_option_has_a_help_line():
    parser = build_parser()
    stack = [parser]
    while stack:
        p = stack.pop()
        for action in p._actions:
            if action.choices and isinstance(action.choices, dict):  # subparsers
                stack.extend(action.choices.values())
            elif action.dest != "help":
                assert action.help, f"{p.prog} {action.option_strings} has no help"


def test_version_and_no_subcommand(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and "stepstone" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2


def test_reproduce_exit_code_1_is_a_violation_not_bad_input(tmp_path):
    """The nominal QP with the paper's load slips in the first step: ran, failed."""
    out = tmp_path / "r.json"
    code = main(["reproduce", "--controller", "nominal", "--payload", "15", "--steps", "2",
                 "--single-gait", "--quiet", "--json", str(out)])
    report = json.loads(out.read_text())
    assert code == 1 and report["failure"] is not None
    for key in ("violations", "violating_ticks", "relaxed_ticks", "max_slack", "steps"):
        assert key in report


def test_walk_json_keys(tmp_path):
    out = tmp_path / "w.json"
    assert main(["walk", "--steps", "2", "--quiet", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["steps_completed"] == 2 and report["failure"] is None
    for key in ("peak_torque_Nm", "min_N_over_mg", "max_F_over_N", "steps"):
        assert key in report


def test_sweep_and_calibrate_json(tmp_path):
    out = tmp_path / "s.json"
    assert main(["sweep", "--payloads", "0", "--controllers", "robust", "--single-gait",
                 "--steps", "1", "--json", str(out)]) == 0
    (report,) = json.loads(out.read_text())
    assert report["payload_kg"] == 0.0 and report["steps_completed"] == 1
    bounds = tmp_path / "b.json"
    assert main(["calibrate", "--samples", "300", "--out", str(bounds)]) == 0
    assert json.loads(bounds.read_text())["payload_range_kg"] == [0.0, 15.0]


def test_render_without_mujoco_gl_or_display(tmp_path):
    """Headless: the package picks EGL itself before MuJoCo is imported."""
    out = tmp_path / "v.mp4"
    env = {k: v for k, v in __import__("os").environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "agents.cli.main", "render", "--seconds",
                           "0.02", "--physics", "hybrid", "--agent", "random", "--out",
                           str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert out.is_file() and out.stat().st_size > 0
