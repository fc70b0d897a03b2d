"""``stepstone scenarios``: the table, the JSON and one figure per family."""

import json

import pytest

from agents.cli import main


def test_scenarios_writes_the_table_json_and_figures(capsys, tmp_path):
    out_json = tmp_path / "scenarios.json"
    code = main(["scenarios", "--families", "static,random-easy", "--episodes", "2",
                 "--n-stones", "3", "--seed", "4", "--plots", str(tmp_path / "figs"),
                 "--json", str(out_json)])
    assert code == 0
    out = capsys.readouterr().out
    assert "random-easy" in out and "static" in out and "feasible" in out
    assert (tmp_path / "figs" / "scenario_static.png").stat().st_size > 0
    assert (tmp_path / "figs" / "scenario_random-easy.png").stat().st_size > 0
    data = json.loads(out_json.read_text())
    assert data["episodes"] == 2 and data["seed"] == 4 and data["n_stones"] == 3
    static = data["families"]["static"]
    assert static["episodes"]["centres_m"] == [[static["step_length_m"]] * 3] * 2
    assert static["summary"]["speed_max_mps"] == 0.0
    assert static["summary"]["short_share"] == 0.0
    # Motionless stones at the gait's own step: the library walks them.
    assert static["episodes"]["feasible"] == [True, True]
    assert static["summary"]["feasible_share"] == 1.0
    easy = data["families"]["random-easy"]["episodes"]
    assert len(easy["speeds_mps"]) == 2 and max(map(max, easy["speeds_mps"])) <= 0.1


def test_scenarios_tags_with_the_gait_family(capsys, tmp_path):
    out_json = tmp_path / "scenarios.json"
    code = main(["scenarios", "--families", "wide-static", "--episodes", "1", "--n-stones",
                 "3", "--gaits", "family", "--json", str(out_json)])
    assert code == 0
    assert "the family's tag" in capsys.readouterr().out
    data = json.loads(out_json.read_text())
    assert data["gaits"] == "family"
    assert isinstance(data["families"]["wide-static"]["episodes"]["feasible"][0], bool)


def test_scenarios_help_and_bad_family(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["scenarios", "--help"])
    assert exc.value.code == 0
    help_text = capsys.readouterr().out
    assert "(default:" in help_text and "``" not in help_text
    with pytest.raises(SystemExit) as exc:
        main(["scenarios", "--families", "random-brutal"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--families" in err


def test_shared_env_arguments_map_to_make_env():
    import argparse

    from agents.cli.common import add_env_arguments, env_options

    parser = argparse.ArgumentParser()
    add_env_arguments(parser)
    assert env_options(parser.parse_args([])) == {
        "scenario": "random", "difficulty": "medium", "feasibility": None}
    assert env_options(parser.parse_args(["--scenario", "paper-jitter", "--difficulty", "hard",
                                          "--reject-infeasible"])) == {
        "scenario": "paper-jitter", "difficulty": "hard", "feasibility": "reject"}
    assert env_options(parser.parse_args(["--tag-feasibility"]))["feasibility"] == "tag"
