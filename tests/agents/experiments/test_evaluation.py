"""Agent evaluation: same seeded episodes for every agent, outputs, local and Ray backends."""

import csv
import json

import pytest

from agents.cli import main
from agents.experiments.evaluation import METRICS, episode_seeds, evaluate, summarize

EPISODE_KEYS = ("seed", "payload_kg", "start_window_m")


@pytest.fixture(scope="module")
def result():
    return evaluate(["hzd", "hzd-nominal"], filter_modes=("on", "off"), episodes=2,
                    max_seconds=0.3, workers=2, seed=7, progress=False)


def _by_episode(records):
    out = {}
    for r in records:
        out.setdefault(r["episode"], []).append(tuple(
            tuple(r[k]) if isinstance(r[k], list) else r[k] for k in EPISODE_KEYS))
    return out


def test_every_configuration_meets_the_same_episodes(result):
    assert [(r["agent"], r["filter"]) for r in result.table] == [
        ("hzd", "on"), ("hzd", "off"), ("hzd-nominal", "on"), ("hzd-nominal", "off")]
    assert len(result.records) == 8
    episodes = _by_episode(result.records)
    assert sorted(episodes) == [0, 1]
    for same in episodes.values():
        assert len(same) == 4 and len(set(same)) == 1
    assert episodes[0][0] != episodes[1][0]  # two different stone/payload draws
    assert [s[0][0] for s in episodes.values()] == episode_seeds(7, 2)


def test_records_hold_the_metrics(result):
    for r in result.records:
        assert 0 < r["ticks"] <= 300 and r["sim_time_s"] == pytest.approx(r["ticks"] * 1e-3)
        assert (r["intervention_rate"] is None) == (r["filter"] == "off")
        assert 0.0 <= r["violations_per_1000_ticks"] <= 1000.0
        assert r["energy_J"] >= 0.0
    row = result.table[0]
    assert set(k for k, _, _ in METRICS) <= set(row)
    assert "hzd-nominal" in result.format_table()


def test_json_csv_and_plots_are_written(result, tmp_path):
    data = json.loads(result.write_json(tmp_path / "eval.json").read_text())
    assert data["settings"]["episode_seeds"] == episode_seeds(7, 2)
    assert len(data["records"]) == 8 and len(data["table"]) == 4
    with result.write_csv(tmp_path / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["agent"] for r in rows] == ["hzd", "hzd", "hzd-nominal", "hzd-nominal"]
    paths = result.plot(tmp_path / "plots")
    assert len(paths) == len(METRICS) + 1 and all(p.stat().st_size > 0 for p in paths)


def test_summarize_means_and_confidence_intervals():
    base = {"agent": "a", "filter": "off", "steps_completed": 0, "landing_error_mean_m": None,
            "landing_error_max_m": None, "violations_per_1000_ticks": 0.0,
            "violation_ticks": 0.0, "intervention_rate": None, "certified_rate": None,
            "backup_rate": None, "relaxed_ticks": 0, "cost_of_transport": None,
            "speed_mps": 1.0, "termination": None}
    records = [dict(base, success=True, steps_completed=10, landing_error_mean_m=0.01,
                    landing_error_max_m=0.02),
               dict(base, success=False, steps_completed=4, landing_error_mean_m=0.03,
                    landing_error_max_m=0.04, termination="fall"),
               dict(base, success=False, steps_completed=7, landing_error_mean_m=0.02,
                    landing_error_max_m=0.03, termination="fall")]
    (row,) = summarize(records)
    assert row["success_rate"] == pytest.approx(1 / 3) and row["steps_completed"] == 7.0
    assert row["landing_error_mean_m"] == pytest.approx(0.02)
    assert row["landing_error_max_m"] == 0.04
    # Student's t with n - 1 = 2 degrees of freedom: 4.303 s / sqrt(n), not 1.96.
    assert row["steps_completed_ci95"] == pytest.approx(4.302653 * 3.0 / 3**0.5, rel=1e-6)
    assert row["cost_of_transport"] is None and row["intervention_rate_ci95"] is None
    assert row["terminations"] == {"success": 1, "fall": 2}


def test_rejects_unknown_agents_and_modes():
    with pytest.raises(ValueError, match="unknown agent"):
        evaluate(["mpc"], episodes=1)
    with pytest.raises(ValueError, match="filter modes"):
        evaluate(["hzd"], filter_modes=("maybe",), episodes=1)


def test_learned_agent_is_evaluated_like_the_hzd_agents():
    res = evaluate(["hzd", "ppo"], filter_modes=("on",), episodes=2, max_seconds=0.2,
                   workers=2, progress=False)
    episodes = _by_episode(res.records)
    assert all(len(set(same)) == 1 for same in episodes.values())
    assert {r["agent"] for r in res.records} == {"hzd", "ppo"}


def test_ray_backend_gives_the_local_results():
    kw = {"filter_modes": ("off",), "episodes": 2, "max_seconds": 0.2, "progress": False}
    ray_res = evaluate(["hzd"], workers=2, backend="ray", **kw)
    local = evaluate(["hzd"], workers=1, **kw)
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in ray_res.records] == [
        {k: v for k, v in r.items() if k not in drop} for r in local.records]


def test_cli_evaluate_writes_json_and_csv(tmp_path, capsys):
    code = main(["evaluate", "--agents", "hzd", "--filter", "off", "--episodes", "1",
                 "--max-seconds", "0.2", "--scenario", "paper", "--payload-range", "5:5",
                 "--json", str(tmp_path / "e.json"), "--csv", str(tmp_path / "e.csv"),
                 "--quiet"])
    assert code == 0
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["records"][0]["payload_kg"] == 5.0
    assert (tmp_path / "e.csv").is_file()
    assert "success" in capsys.readouterr().out
