"""evaluate, sweep and scenarios lose no work: outputs checked first, records streamed,
Ctrl-C answered in one line, a stopped run resumed to the report of a whole run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.cli import main
from agents.experiments import evaluation
from agents.experiments.evaluation import EvaluationConfig, evaluate
from agents.experiments.report import Evaluation
from safety_filter.filter.authority import PredictiveConfig
from safety_filter.filter.wrapper import FilterConfig

ROOT = Path(__file__).resolve().parents[3]
STEPSTONE = str(Path(sys.executable).with_name("stepstone"))
#: Six short hybrid episodes (three per agent): a run to stop half way.
EVALUATE = ["evaluate", "--agents", "hzd,random", "--filter", "off", "--episodes", "3",
            "--n-stones", "2", "--max-seconds", "0.6", "--seed", "5", "--quiet"]


def _config():
    return EvaluationConfig(("hzd", "random"), filter_modes=("off",), episodes=3, n_stones=2,
                            max_seconds=0.6, seed=5, scenario="random", difficulty="medium",
                            reference=("hzd-library", "on"))


def _without_wall(records):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def _without_timing(survey):
    """A scenarios JSON without the feasibility tag's wall times."""
    for family in survey["families"].values():
        family["episodes"].pop("tag_s")
        family["summary"].pop("tag_mean_s")
    return survey


def _stream_lines(path):
    return path.read_text().splitlines() if path.exists() else []


def test_sigint_half_way_keeps_the_finished_episodes_and_resume_completes_the_run(tmp_path):
    out = tmp_path / "e.json"
    stream = tmp_path / "e.jsonl"
    proc = subprocess.Popen([STEPSTONE, *EVALUATE,
                             "--workers", "2", "--json", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 50.0
    while len(_stream_lines(stream)) < 1 + 3 and time.monotonic() < deadline:
        time.sleep(0.05)   # header + half of the six episodes
    assert proc.poll() is None, "the run ended before the signal"
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    first = proc.stderr.readline()   # the workers stopped, the records closed
    stopped = time.monotonic() - sent
    err = first + proc.communicate(timeout=10)[1]
    # The rest is the interpreter's own teardown (about 1 s on a loaded 2-core machine).
    assert stopped < 2.0 and time.monotonic() - sent < 5.0
    assert proc.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--resume" in lines[0] and str(stream) in lines[0], err
    kept = len(_stream_lines(stream)) - 1
    assert 3 <= kept < 6 and f"{kept} of 6 episodes finished" in lines[0]
    assert not out.exists()
    before = {(e["key"][0], e["key"][3]): e["record"]
              for e in map(json.loads, _stream_lines(stream)[1:])}
    assert main([*EVALUATE, "--json", str(out), "--resume"]) == 0
    resumed = Evaluation.read_json(out)
    whole = evaluate(_config(), progress=False)
    assert _without_wall(resumed.records) == _without_wall(whole.records)
    assert resumed.table[0]["episodes"] == 3 and len(resumed.records) == 6
    # The kept episodes did not run again (their wall times are the first run's).
    again = {(r["agent"], r["episode"]): r for r in resumed.records}
    assert all(again[key] == record for key, record in before.items())
    assert not stream.exists()   # the default stream goes once the report is written


def test_resume_refuses_a_stream_of_other_settings_and_a_run_over_a_stream(tmp_path, capsys):
    stream = tmp_path / "s.jsonl"
    argv = [*EVALUATE[:5], "--episodes", "1", "--n-stones", "2", "--max-seconds", "0.1",
            "--quiet", "--records", str(stream)]
    assert main(argv) == 0
    capsys.readouterr()
    for again, needle in (([], "exists"), (["--resume", "--seed", "6"], "seed 0 there, 6 now")):
        with pytest.raises(SystemExit) as exc:
            main([*argv, *again])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err


@pytest.mark.parametrize(("option", "bad"), [("--json", "file/e.json"), ("--csv", "dir"),
                                             ("--markdown", "dir"), ("--plots", "file")])
def test_a_bad_output_path_fails_at_once_naming_the_option(tmp_path, option, bad):
    (tmp_path / "file").write_text("a file, not a folder")
    (tmp_path / "dir").mkdir()
    csv = tmp_path / "ok.csv"
    argv = [*EVALUATE, "--episodes", "50", "--csv", str(csv), option, str(tmp_path / bad)]
    if option == "--csv":
        argv = [*EVALUATE, "--episodes", "50", option, str(tmp_path / bad)]
    start = time.monotonic()
    proc = subprocess.run([STEPSTONE, *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert time.monotonic() - start < 15.0
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and f"{option}: " in err[0], proc.stderr
    assert not csv.exists() and proc.stdout == ""


def test_two_options_on_one_path_and_resume_without_a_stream_are_refused(tmp_path, capsys):
    for argv, needle in ((["--json", str(tmp_path / "a"), "--csv", str(tmp_path / "a")],
                          "name the same path"),
                         (["--resume"], "--resume: give --records or --json")):
        with pytest.raises(SystemExit) as exc:
            main([*EVALUATE, *argv])
        assert exc.value.code == 2
        assert needle in capsys.readouterr().err


def test_a_predictive_rule_other_than_the_default_is_reported(monkeypatch):
    """The records carry the rule's label, not the filter mode: the report must sort by
    task (sorting by ``record["filter"]`` raised KeyError)."""
    rule = FilterConfig(authority=PredictiveConfig(accept="lands", verify_stones=2))
    monkeypatch.setattr(evaluation, "filter_config", lambda task: rule)
    config = EvaluationConfig(("random", "hzd"), filter_modes=("predictive", "off"),
                              episodes=1, n_stones=2, max_seconds=0.05, seed=1)
    result = evaluate(config, progress=False)
    assert [(r["agent"], r["filter"]) for r in result.records] == [
        ("random", "predictive (lands, 2 stones)"), ("random", "off"),
        ("hzd", "predictive (lands, 2 stones)"), ("hzd", "off")]
    assert "predictive (lands, 2 stones)" in result.format_table()


def test_sweep_streams_its_runs_and_resumes(tmp_path, capsys):
    out, stream = tmp_path / "w.json", tmp_path / "runs.jsonl"
    argv = ["sweep", "--payloads", "0,5", "--controllers", "robust", "--single-gait",
            "--steps", "1", "--json", str(out)]
    assert main([*argv, "--records", str(stream)]) == 0
    lines = _stream_lines(stream)   # named by --records: kept
    assert len(lines) == 1 + 2 and json.loads(lines[1])["key"] == ["hybrid", "robust", 0.0]
    first = json.loads(out.read_text())
    # Nothing left to run: the same reports, from the stream alone.
    assert main([*argv, "--records", str(stream), "--resume"]) == 0
    assert json.loads(out.read_text()) == first and len(_stream_lines(stream)) == 3
    with pytest.raises(SystemExit) as exc:
        main([*argv[:-1], str(stream / "x.json")])
    assert exc.value.code == 2 and "--json: " in capsys.readouterr().err


def test_scenarios_keep_the_episodes_of_an_interrupted_survey(tmp_path, capsys, monkeypatch):
    from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv as StepStoneEnv

    out = tmp_path / "s.json"
    argv = ["scenarios", "--families", "static,random-easy", "--episodes", "2",
            "--n-stones", "3", "--json", str(out)]
    reset = StepStoneEnv.reset
    calls = []

    def stop_on_the_third(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return reset(self, *args, **kwargs)

    monkeypatch.setattr(StepStoneEnv, "reset", stop_on_the_third)
    assert main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 of 4 episodes finished" in err[0] and not out.exists()
    monkeypatch.setattr(StepStoneEnv, "reset", reset)
    assert len(_stream_lines(tmp_path / "s.jsonl")) == 1 + 2
    assert main([*argv, "--resume"]) == 0
    assert not (tmp_path / "s.jsonl").exists()
    resumed = _without_timing(json.loads(out.read_text()))
    assert main([*argv[:-1], str(tmp_path / "whole.json")]) == 0
    assert _without_timing(json.loads((tmp_path / "whole.json").read_text())) == resumed
    with pytest.raises(SystemExit) as exc:
        main([*argv[:-1], str(tmp_path / "x.json"), "--plots", str(out)])
    assert exc.value.code == 2 and "--plots: " in capsys.readouterr().err
