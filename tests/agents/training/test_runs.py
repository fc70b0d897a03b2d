"""Training runs: the library base, resume, progress and evaluation tables, curves, sweeps."""

import csv
import json

import numpy as np
import pytest

from agents.cli.main import main
from agents.gait_library import GaitLibraryAgent
from agents.hzd import HZDAgent
from agents.learned import LearnedAgent
from agents.training.config import TrainConfig
from agents.training.curves import CURVE_COLUMNS, learning_curves
from agents.training.run import EVAL_COLUMNS, PROGRESS_COLUMNS, RunDir, read_rows
from agents.training.sweep import parse_grid, sweep, trial_configs

# A few hundred policy steps on two stones: every run here takes seconds.
TINY = {"steps": 192, "n_envs": 1, "n_steps": 64, "n_stones": 2, "max_seconds": 2.0,
        "checkpoint_every": 128, "eval_every": 128, "eval_episodes": 2}


def test_residual_on_the_library_walks_an_episode_through_the_filter():
    from agents.training.sb3 import make_training_env

    env = make_training_env(TrainConfig(base="library", n_stones=2, max_seconds=3.0))
    obs, _ = env.reset(seed=0)
    wrapper = env.env.env  # Monitor -> ActionRepeat -> Residual
    assert isinstance(wrapper.base, GaitLibraryAgent)
    first_base = wrapper.base
    done, interventions, ticks = False, 0, 0
    while not done:
        obs, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        interventions += info["filter_interventions"]
        ticks += info["ticks"]
        done = terminated or truncated
    assert info["success"] and info["step_index"] == 2
    assert 0 <= interventions <= ticks and "filter" in info
    assert len(wrapper.base.choices) >= 2  # the library planned each step
    env.reset(seed=1)
    assert wrapper.base is not first_base and wrapper.base.choices == []


def test_learned_agent_rebuilds_its_base_per_episode():
    cfg = TrainConfig(base="library")
    agent = LearnedAgent(model=None, config=cfg)
    first = agent.base
    assert isinstance(first, GaitLibraryAgent)
    agent.reset()
    assert agent.base is not first
    assert isinstance(LearnedAgent(None, TrainConfig()).base, HZDAgent)
    assert LearnedAgent(None, TrainConfig(mode="direct")).base is None


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from agents.training.sb3 import train

    out = tmp_path_factory.mktemp("run")
    train(out, **TINY)
    return out


def test_a_run_writes_progress_eval_checkpoints_and_tensorboard(tiny_run):
    run = RunDir(tiny_run)
    progress = read_rows(run.progress_csv)
    assert [r["steps"] for r in progress] == [64, 128, 192]
    assert list(progress[0]) == list(PROGRESS_COLUMNS)
    ticks = [r["ticks"] for r in progress]
    assert ticks[0] == 640 and np.all(np.diff(ticks) > 0)
    assert all(0.0 <= r["intervention_rate"] <= 1.0 and r["ticks_per_s"] > 0 for r in progress)
    lines = run.progress_log.read_text().splitlines()
    assert len(lines) == 3 and lines[1].startswith("steps=128 ticks=")
    evals = read_rows(run.eval_csv)
    assert list(evals[0]) == list(EVAL_COLUMNS)
    assert [r["steps"] for r in evals] == [128] and evals[0]["episodes"] == 2
    assert 0.0 <= evals[0]["success_rate"] <= 1.0
    states = sorted(json.loads(p.read_text())["steps"]
                    for p in run.checkpoints.glob("step_*/state.json"))
    assert states == [128, 192]
    assert list(run.tensorboard.rglob("events.out.tfevents.*"))
    meta = json.loads((tiny_run / "ppo_residual.json").read_text())
    assert meta["policy_steps_done"] == 192 and meta["ticks"] == ticks[-1]


def test_resume_continues_the_step_count_and_refuses_another_config(tiny_run, tmp_path):
    import shutil

    from agents.training.sb3 import train

    with pytest.raises(ValueError, match="already holds a training run"):
        train(tiny_run, **TINY)
    with pytest.raises(ValueError, match=r"another configuration \(learning_rate: saved "
                                         r"0.0003, given 0.001"):
        train(tiny_run, **dict(TINY, learning_rate=1e-3), resume=True)
    run_dir = tmp_path / "copy"
    shutil.copytree(tiny_run, run_dir)
    # A run killed after step 128's checkpoint: the rows after it are logged again.
    shutil.rmtree(run_dir / "checkpoints" / "step_000000000192")
    path = train(run_dir, **dict(TINY, steps=320), resume=True)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["policy_steps_done"] == 320 and meta["steps"] == 320
    run = RunDir(run_dir)
    assert [r["steps"] for r in read_rows(run.progress_csv)] == [64, 128, 192, 256, 320]
    assert [r["steps"] for r in read_rows(run.eval_csv)] == [128, 256]
    ticks = [r["ticks"] for r in read_rows(run.progress_csv)]
    assert np.all(np.diff(ticks) > 0)
    assert run.newest_checkpoint().state["steps"] == 320
    assert run.saved_config().steps == 320


def test_learning_curves_of_seeds_write_png_and_csv(tiny_run, tmp_path):
    png = tmp_path / "curves.png"
    table = learning_curves([tiny_run, tiny_run], png)
    assert png.stat().st_size > 10_000
    with png.with_suffix(".csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CURVE_COLUMNS and len(rows) == 4
    assert list(table["runs"]) == [2, 2, 2]
    np.testing.assert_array_equal(table["progress_intervention_rate_min"],
                                  table["progress_intervention_rate_max"])
    with pytest.raises(ValueError, match="no progress.csv rows"):
        learning_curves([tmp_path], png)


def test_parse_grid_and_trial_names():
    grid = parse_grid(["lr=3e-4,1e-4", "n-envs=1,2", "filter_on=on,off"])
    assert grid == {"learning_rate": [3e-4, 1e-4], "n_envs": [1, 2], "filter_on": [True, False]}
    trials = trial_configs(TrainConfig(), [0, 1], {"learning_rate": [3e-4, 1e-4]})
    assert sorted(trials) == ["learning_rate0.0001_seed0", "learning_rate0.0001_seed1",
                              "learning_rate0.0003_seed0", "learning_rate0.0003_seed1"]
    assert trials["learning_rate0.0001_seed1"].seed == 1
    with pytest.raises(ValueError, match="unknown grid key 'seed'"):
        parse_grid(["seed=1,2"])
    with pytest.raises(ValueError, match="grid key steps: cannot read 'x'"):
        parse_grid(["steps=x"])
    with pytest.raises(ValueError, match="repeat must be >= 1"):
        trial_configs(TrainConfig(), [0], {"repeat": [0]})


def test_sweep_on_a_local_ray_instance(tmp_path):
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        base = TrainConfig(**dict(TINY, steps=64, n_steps=32, eval_every=64, eval_episodes=1))
        result = sweep(tmp_path, base, seeds=[0, 1], backend="ray")
    finally:
        ray.shutdown()
    assert sorted(result["trials"]) == ["seed0", "seed1"] and result["best"] in result["trials"]
    for name, summary in result["trials"].items():
        assert summary["progress"]["steps"] == 64 and summary["eval"]["episodes"] == 1
        assert RunDir(tmp_path / name).saved_config().seed == int(name[-1])
    assert json.loads((tmp_path / "sweep.json").read_text())["best"] == result["best"]


def test_cli_train_resume_and_curves(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train", "--steps", "64", "--envs", "1", "--n-steps", "32", "--n-stones", "2",
            "--max-seconds", "2", "--eval-every", "0", "--quiet", "--out", str(out)]
    assert main(args) == 0
    assert main(args[:1] + ["--steps", "96"] + args[3:] + ["--resume"]) == 0
    assert [r["steps"] for r in read_rows(RunDir(out).progress_csv)] == [32, 64, 96]
    with pytest.raises(SystemExit) as err:
        main(args + ["--resume", "--lr", "1e-3"])
    assert err.value.code == 2
    assert "another configuration (learning_rate" in capsys.readouterr().err
    png = tmp_path / "c.png"
    assert main(["train-curves", str(out), "--out", str(png)]) == 0
    assert png.is_file() and png.with_suffix(".csv").is_file()


@pytest.mark.slow
def test_ctrl_c_during_training_says_where_to_resume_and_resume_continues(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "run"
    args = ["train", "--steps", "100000", "--envs", "1", "--n-steps", "32", "--n-stones",
            "2", "--max-seconds", "2", "--eval-every", "0", "--checkpoint-every", "32",
            "--quiet", "--out", str(out)]
    proc = subprocess.Popen([str(Path(sys.executable).parent / "stepstone"), *args], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 240.0
    while RunDir(out).newest_checkpoint() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[1][-2000:]
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1].strip().splitlines()
    assert proc.returncode == 130, err[-20:]
    assert len(err) == 1 and "--resume" in err[0] and str(out) in err[0], err
    kept = int(RunDir(out).newest_checkpoint().state["steps"])
    assert kept >= 32 and f"checkpoint at {kept} steps" in err[0]
    assert main(["train", *args[1:2], str(kept + 32), *args[3:], "--resume"]) == 0
    assert read_rows(RunDir(out).progress_csv)[-1]["steps"] == kept + 32
