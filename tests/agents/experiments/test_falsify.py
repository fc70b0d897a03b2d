"""Falsification campaigns: the verdicts, the records they read, the command."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest

from agents.cli import build_parser, main
from agents.experiments.falsify import (
    Falsification,
    FalsifyConfig,
    Targets,
    campaign_rows,
    falsify,
)
from agents.experiments.runner import RunLog, Touchdown
from stepstone_gym.envs.world import TOUCHDOWN_TRANSIENT_S


def _record(agent="random", physics="mujoco", termination="success", ticks=1000,
            violating=0, transient=0, certified=0, episode=0):
    return {"agent": agent, "physics": physics, "termination": termination, "ticks": ticks,
            "episode": episode, "seed": 1000 + episode, "payload_kg": 7.5,
            "violation_ticks": float(violating),
            "violation_ticks_touchdown_transient": transient,
            "violation_ticks_certified": certified, "certified_rate": 0.0,
            "intervention_rate": 0.5}


def result_rows(data):
    """The rows of a campaign's JSON as tuples of JSON values (as they read back)."""
    return tuple(json.loads(json.dumps(row)) for row in data["rows"])


def test_verdicts_name_every_target_missed():
    targets = Targets()
    good = [_record(violating=1, transient=1) for _ in range(100)]  # 0.1 %: at the target
    rows = campaign_rows({"paper": good}, targets)
    assert rows[0]["verdict"] == "holds" and rows[0]["transient_share"] == 1.0
    bad = [_record(violating=3, transient=1) for _ in range(98)] + [
        _record(termination="slip", certified=1) for _ in range(2)]
    (row,) = campaign_rows({"medium": bad}, targets)
    assert row["reached"] == 98 and row["failures"] == {"slip": 2}
    assert row["violating_share"] == pytest.approx(294 / 100000)
    assert row["transient_share"] == pytest.approx(98 / 294)
    assert row["verdict"].startswith("broken") and len(row["missed"]) == 4
    # On the rigid model a single violating tick breaks the promise.
    (hyb,) = campaign_rows({"paper": [_record(physics="hybrid", violating=1)]}, targets)
    assert hyb["missed"] == ["violating 0.100% > 0.0%"]
    # A timeout is not a failure, but the episode did not reach the last stone.
    (slow,) = campaign_rows({"paper": [_record(termination="timeout")]}, targets)
    assert slow["failures"] == {} and slow["missed"] == ["reached 0/1"]


def test_counterexamples_are_the_worst_episodes_with_a_replay_command():
    records = [_record(episode=0, violating=1), _record(episode=1),
               _record(episode=2, termination="slip", violating=2),
               _record(episode=3, violating=9)]
    config = FalsifyConfig(agents=("random",), physics=("mujoco",), stones=("medium",),
                           episodes=4, seed=5)
    result = Falsification(settings=asdict(config), records={"medium": tuple(records)},
                           rows=tuple(campaign_rows({"medium": records}, config.targets)))
    (row,) = result.rows
    assert [ex["episode"] for ex in row["counterexamples"]] == [2, 3, 0]
    command = result.replay_command(row, row["counterexamples"][0])
    assert command == ("stepstone evaluate --agents random --filter on --physics mujoco "
                       "--scenario random --difficulty medium --payload-range 0:15 "
                       "--n-stones 10 --max-seconds 20 --seed 5 --episodes 1 "
                       "--first-episode 2")
    assert build_parser().parse_args(command.split()[1:]).first_episode == 2
    assert result.format_counterexamples().count("\n") == 1  # two per broken row
    # A campaign of predictive authority replays through the same rule.
    margin = Falsification(settings=asdict(replace(config, accept="margin")),
                           records=result.records, rows=result.rows)
    args = build_parser().parse_args(
        margin.replay_command(row, row["counterexamples"][0]).split()[1:])
    assert (args.filter, args.accept) == (("predictive",), "margin")
    three = Falsification(settings=asdict(replace(config, accept="margin",
                                                  planning_payloads=(0.0, 7.5, 15.0))),
                          records=result.records, rows=result.rows)
    args = build_parser().parse_args(
        three.replay_command(row, row["counterexamples"][0]).split()[1:])
    assert args.planning_payloads == [0.0, 7.5, 15.0]


def test_config_refuses_bad_settings():
    with pytest.raises(ValueError, match="unknown agent"):
        FalsifyConfig(agents=("nobody",))
    with pytest.raises(ValueError, match="stones"):
        FalsifyConfig(stones=("moon",))
    with pytest.raises(ValueError):
        FalsifyConfig(episodes=0)
    with pytest.raises(ValueError, match="accept"):
        FalsifyConfig(accept="hope")
    with pytest.raises(ValueError, match="library"):
        FalsifyConfig(accept="margin", backup="family")
    assert FalsifyConfig(stones="paper").evaluation("paper").filter_modes == ("on",)
    predictive = FalsifyConfig(accept="margin", planning_payloads=(0, 7.5, 15)).evaluation("paper")
    assert (predictive.filter_modes, predictive.accept) == (("predictive",), "margin")
    assert predictive.planning_payloads == (0.0, 7.5, 15.0)
    assert FalsifyConfig().evaluation("medium").difficulty == "medium"


def test_since_touchdown_reads_the_touchdown_tick_as_zero():
    n = 10
    log = RunLog(t=np.arange(n) * 1e-3, q=np.zeros((n, 7)), qd=np.zeros((n, 7)),
                 u=np.zeros((n, 4)), contact=np.zeros((n, 2)), swing=np.zeros((n, 2)),
                 tau=np.zeros(n), stance=np.zeros(n, int), windows=np.zeros((n, 2)),
                 step_index=np.zeros(n, int),
                 touchdowns=[Touchdown(index=0, t=4e-3, duration=4e-3, landing=0.4,
                                       margin=0.01)],
                 violations={"friction": np.arange(n) % 3 == 0})
    since = log.since_touchdown(1e-3)
    assert np.all(np.isinf(since[:3]))
    np.testing.assert_allclose(since[3:], np.arange(7) * 1e-3, atol=1e-12)
    np.testing.assert_array_equal(log.violating(), np.arange(n) % 3 == 0)
    assert 0.02 < TOUCHDOWN_TRANSIENT_S < 0.05


@pytest.mark.slow
def test_a_campaign_on_both_physics_keeps_its_promises(tmp_path, capsys):
    """Adversaries through the filter: nothing certified violates, on either physics."""
    config = FalsifyConfig(agents=("swing-push", "negate"), physics=("hybrid", "mujoco"),
                           stones=("paper",), episodes=2, n_stones=3, seed=11)
    result = falsify(config, progress=False)
    assert len(result.rows) == 4
    for row in result.rows:
        assert row["certified_violations"] == 0
        if row["physics"] == "hybrid":
            assert row["violating_ticks"] == 0
        else:  # the soft contact is measured, never certified
            assert row["certified_rate"] == 0.0
    out = tmp_path / "falsify.json"
    code = main(["falsify", "--agents", "random", "--physics", "hybrid", "--stones", "paper",
                 "--episodes", "1", "--n-stones", "2", "--quiet", "--json", str(out)])
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert code == (1 if data["rows"][0]["missed"] else 0)
    again = Falsification.from_json(data)
    assert again.rows == result_rows(data) and again.format_table().count("\n") == 2
    assert "verdict" in printed and len(data["records"]["paper"]) == 1
    assert not (tmp_path / "falsify.paper.jsonl").exists()  # the default stream is dropped
