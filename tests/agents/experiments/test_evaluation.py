"""Agent evaluation: same seeded episodes for every agent, the report, outputs, backends."""

import csv
import json

import numpy as np
import pytest

from agents.cli import build_parser, main
from agents.experiments.evaluation import (
    EpisodeTask,
    EvaluationConfig,
    episode_seeds,
    episode_tasks,
    evaluate,
    filter_config,
    filter_label,
)
from agents.experiments.paired import summarize_paired
from agents.experiments.report import LANDING_COLUMNS, Evaluation, short_name
from agents.experiments.stats import iqm, mcnemar_exact, t_interval, wilson_interval
from agents.experiments.summary import (
    ALL_BANDS,
    METRICS,
    payload_band,
    summarize,
    summarize_groups,
)
from agents.factory import learned_spec, make_agent
from agents.gait_library import GaitLibraryAgent
from agents.hzd import HZDAgent
from agents.training.loading import SHIPPED_POLICY, read_policy
from safety_filter.filter.authority import PredictiveConfig, TubeConfig
from safety_filter.filter.wrapper import FilterConfig

EPISODE_KEYS = ("seed", "payload_kg", "start_window_m")
ROW_KEYS = ("episodes", "successes", "success_rate", "success_ci95", "terminations",
            "landings", *(k for k, _, _ in LANDING_COLUMNS),
            *(k for k, _, _ in METRICS), *(f"{k}_ci95" for k, _, _ in METRICS))


@pytest.fixture(scope="module")
def result():
    return evaluate(EvaluationConfig(["hzd", "hzd-nominal"], filter_modes=("on", "off"),
                                     episodes=2, max_seconds=0.3, seed=7),
                    workers=2, progress=False)


@pytest.fixture(scope="module")
def short_run(library_policy):
    """Library, one gait and the residual on the library, 3 short hybrid episodes."""
    return evaluate(EvaluationConfig(
        ["hzd-library", "hzd", f"ppo-residual-library:{library_policy}"],
        filter_modes=("off",), episodes=3, n_stones=2, max_seconds=2.0, seed=3),
        progress=False)


def _by_episode(records):
    out = {}
    for r in records:
        out.setdefault(r["episode"], []).append(tuple(
            tuple(r[k]) if isinstance(r[k], list) else r[k] for k in EPISODE_KEYS))
    return out


def _record(**kw):
    """A synthetic episode record with every field the report reads."""
    base = {"agent": "a", "filter": "off", "physics": "hybrid", "scenario": "random",
            "difficulty": None, "feasible": None, "payload_kg": 1.0, "success": False,
            "termination": "fall", "landing_errors_m": [], "min_landing_margin_m": None,
            "min_barrier": -0.1, **{k: 0.0 for k, _, _ in METRICS},
            "intervention_rate": None, "certified_rate": None, "backup_rate": None}
    return {**base, **kw}


def test_every_configuration_meets_the_same_episodes(result):
    overall = [r for r in result.table if r["payload_band"] == ALL_BANDS]
    assert [(r["agent"], r["filter"]) for r in overall] == [
        ("hzd", "on"), ("hzd", "off"), ("hzd-nominal", "on"), ("hzd-nominal", "off")]
    assert len(result.records) == 8
    episodes = _by_episode(result.records)
    assert sorted(episodes) == [0, 1]
    for same in episodes.values():
        assert len(same) == 4 and len(set(same)) == 1
    assert episodes[0][0] != episodes[1][0]  # two different stone/payload draws
    assert [s[0][0] for s in episodes.values()] == episode_seeds(7, 2)


def test_a_later_first_episode_runs_the_later_episodes_of_the_same_seed(result):
    later = evaluate(EvaluationConfig(["hzd"], filter_modes=("off",), episodes=1,
                                      first_episode=1, max_seconds=0.3, seed=7),
                     progress=False)
    (record,) = later.records
    (same,) = [r for r in result.records if (r["agent"], r["filter"], r["episode"]) == (
        "hzd", "off", 1)]
    assert record["episode"] == 1 and later.settings["first_episode"] == 1
    assert {k: v for k, v in record.items() if k != "wall_s"} == {
        k: v for k, v in same.items() if k != "wall_s"}
    assert episode_seeds(7, 3, first=2) == episode_seeds(7, 5)[2:]
    with pytest.raises(ValueError, match="first_episode"):
        EvaluationConfig(["hzd"], episodes=1, first_episode=-1)


def test_records_hold_the_metrics(result):
    for r in result.records:
        assert 0 < r["ticks"] <= 300 and r["sim_time_s"] == pytest.approx(r["ticks"] * 1e-3)
        assert (r["intervention_rate"] is None) == (r["filter"] == "off")
        assert 0.0 <= r["violations_per_1000_ticks"] <= 1000.0
        assert r["energy_J"] >= 0.0 and r["min_barrier"] is not None
        # The env reports its difficulty; nothing tags feasibility here.
        assert r["difficulty"] == "medium" and r["feasible"] is None
    assert set(ROW_KEYS) <= set(result.table[0])
    assert "hzd-nominal" in result.format_table()


def test_the_short_run_report_is_complete_and_consistent(short_run, library_policy):
    residual = f"ppo-residual-library:{library_policy}"
    assert {r["agent"] for r in short_run.records} == {"hzd-library", "hzd", residual}
    assert all(len(set(same)) == 1 for same in _by_episode(short_run.records).values())
    for row in short_run.table:
        assert set(ROW_KEYS) <= set(row)
        eps = [r for r in short_run.records if r["agent"] == row["agent"] and (
            row["payload_band"] == ALL_BANDS
            or payload_band(r["payload_kg"]) == row["payload_band"])]
        assert row["episodes"] == len(eps) and row["successes"] == sum(r["success"]
                                                                       for r in eps)
        assert sum(row["terminations"].values()) == len(eps)
        assert row["terminations"].get("success", 0) == row["successes"]
        assert row["success_ci95"] == list(wilson_interval(row["successes"], len(eps)))
        assert row["steps_completed"] == pytest.approx(
            np.mean([r["steps_completed"] for r in eps]))
        assert row["steps_completed_ci95"] == t_interval([r["steps_completed"] for r in eps])
        assert row["landings"] == sum(r["steps_completed"] for r in eps)
        margins = [m for r in eps for m in r["landing_margins_m"]]
        assert row["min_landing_margin_m"] == (min(margins) if margins else None)
        assert row["min_barrier"] == min(r["min_barrier"] for r in eps)
    for agent in ("hzd-library", "hzd", residual):
        bands = [r for r in short_run.table if r["agent"] == agent]
        assert sum(r["episodes"] for r in bands if r["payload_band"] != ALL_BANDS) == 3
    for r in short_run.records:  # success is the env's: only on the last stone
        assert r["success"] == (r["steps_completed"] == 2 and r["termination"] == "success")
    full = short_run.format_table(report="full")
    assert "terminations" in full and "min barrier" in full
    compact = short_run.format_table()
    assert "hzd-library" in compact and short_name(residual) in compact
    with pytest.raises(ValueError, match="report must be one of"):
        short_run.format_table(report="long")


def test_report_groups_by_payload_band_difficulty_and_feasibility():
    assert [payload_band(p) for p in (0.0, 4.99, 5.0, 10.0, 15.0, 16.0)] == [
        "0-5", "0-5", "5-10", "10-15", "10-15", "> 15"]
    records = [_record(payload_kg=2.0, success=True, termination="success",
                       steps_completed=10, landing_errors_m=[0.01, 0.03]),
               _record(payload_kg=7.0, steps_completed=4, landing_errors_m=[0.02]),
               _record(payload_kg=12.0, steps_completed=7, min_barrier=-0.3),
               _record(payload_kg=13.0, success=True, termination="success",
                       steps_completed=10)]
    rows = summarize(records)
    assert [r["payload_band"] for r in rows] == ["all", "0-5", "5-10", "10-15"]
    assert "difficulty" not in rows[0] and "feasible" not in rows[0]
    overall, light, _, heavy = rows
    assert overall["successes"] == 2 and overall["success_rate"] == 0.5
    assert overall["terminations"] == {"success": 2, "fall": 2}
    # Student's t with n - 1 = 3 degrees of freedom, not 1.96.
    assert overall["steps_completed_ci95"] == pytest.approx(
        3.182446 * np.std([10, 4, 7, 10], ddof=1) / 2.0, rel=1e-6)
    assert overall["landing_error_mean_m"] == pytest.approx(0.02)   # per landing
    assert overall["landing_error_max_m"] == 0.03 and overall["min_barrier"] == -0.3
    assert light["episodes"] == 1 and light["success_ci95"] == list(wilson_interval(1, 1))
    assert heavy["episodes"] == 2 and heavy["steps_completed"] == 8.5
    tagged = [dict(r, difficulty=d, feasible=f) for r, d, f in
              zip(records, ("easy", "easy", "hard", "hard"), (True, True, True, False),
                  strict=True)]
    rows = summarize(tagged)
    overall = [r for r in rows if r["payload_band"] == ALL_BANDS]
    assert [(r["difficulty"], r["feasible"], r["episodes"]) for r in overall] == [
        ("easy", True, 2), ("hard", True, 1), ("hard", False, 1)]
    ev = Evaluation(settings={}, records=tuple(tagged), table=tuple(rows))
    assert "difficulty" in ev.format_table() and "feasible" in ev.format_table()


def test_seed_groups_aggregate_by_iqm_over_seeds_and_bands():
    members = ["ppo:s0.zip", "ppo:s1.zip", "ppo:s2.zip"]
    wins = {"ppo:s0.zip": (1, 1, 0, 0), "ppo:s1.zip": (1, 0, 0, 0), "ppo:s2.zip": (1, 1, 1, 1)}
    payloads = (1.0, 2.0, 11.0, 12.0)
    records = [_record(agent=m, payload_kg=p, success=bool(w))
               for m in members for p, w in zip(payloads, wins[m], strict=True)]
    (row,) = summarize_groups(records, {"ppo x3": members}, n_boot=500, seed=1)
    assert row["seeds"] == 3 and row["tasks"] == ["0-5", "10-15"]
    assert row["per_seed_success"] == [0.5, 0.25, 1.0]
    scores = np.array([[1.0, 0.0], [0.5, 0.0], [1.0, 1.0]])   # seeds x bands
    assert row["iqm_success"] == pytest.approx(iqm(scores))
    lo, hi = row["iqm_ci95"]
    assert lo <= row["iqm_success"] <= hi
    assert summarize_groups(records, {"ppo x3": members}, n_boot=500, seed=1) == [row]


def _paired_records(agent, wins, filter_="on", seeds=None):
    seeds = range(len(wins)) if seeds is None else seeds
    return [_record(agent=agent, filter=filter_, seed=s, payload_kg=float(s % 15),
                    start_window_m=[0.4, 0.5], success=bool(w))
            for s, w in zip(seeds, wins, strict=True)]


def test_false_alarms_are_the_interventions_where_the_agent_alone_walks_safely():
    """Seeds 0-2: alone, the agent succeeds cleanly on 0 and 1, violates on 2; the
    filter's interventions count as false alarms on 0 and 1 only (and only per agent)."""
    records = []
    for seed, (ok, viol, rate) in enumerate([(True, 0.0, 0.2), (True, 0.0, 0.4),
                                              (True, 3.0, 0.9)]):
        records.append(_record(seed=seed, success=ok, violation_ticks=viol))
        records.append(_record(seed=seed, filter="on", success=True, intervention_rate=rate,
                               torque_change_max_Nm=10.0 * (seed + 1)))
        records.append(_record(agent="b", seed=seed, filter="on", success=True,
                               intervention_rate=0.5))
    rows = {(r["agent"], r["filter"]): r for r in summarize(records)
            if r["payload_band"] == ALL_BANDS}
    on = rows["a", "on"]
    assert on["false_alarm_rate"] == pytest.approx(0.3) and on["false_alarm_episodes"] == 2
    assert on["torque_change_max_Nm"] == 30.0
    assert rows["a", "off"]["false_alarm_rate"] is None
    assert rows["b", "on"]["false_alarm_rate"] is None  # b never ran alone
    assert "false alarm" in Evaluation.from_records({}, records).format_table()


def test_paired_comparison_counts_tests_and_decides_one_way():
    ref = _paired_records("hzd-library", [1] * 10 + [0] * 10)
    better = _paired_records("ppo:a.zip", [1] * 20, "predictive")      # 10 only it
    tied = _paired_records("ppo:b.zip", [0, 1] * 10)                   # 5 / 5
    worse = _paired_records("random", [0] * 20, "off")                 # 10 only the ref
    rows = {r["agent"]: r for r in summarize_paired(ref + better + tied + worse,
                                                    ("hzd-library", "on"))}
    assert set(rows) == {"ppo:a.zip", "ppo:b.zip", "random"}   # not the reference itself
    a, b, w = rows["ppo:a.zip"], rows["ppo:b.zip"], rows["random"]
    assert (a["pairs"], a["both"], a["only_agent"], a["only_reference"], a["neither"]) == (
        20, 10, 10, 0, 0)
    assert a["p_value"] == pytest.approx(2 * 0.5 ** 10) and a["verdict"] == "better"
    assert a["success_diff"] == 0.5 and a["success_diff_ci95"][0] > 0.0
    assert (b["only_agent"], b["only_reference"], b["verdict"]) == (5, 5, "no difference")
    assert b["p_value"] == 1.0 and b["success_diff"] == 0.0
    assert w["verdict"] == "worse" and w["success_diff"] == -0.5
    # Only shared seeds pair; 5 discordant of 5 is not significant at 0.05 (p = 1/16).
    few = _paired_records("ppo:c.zip", [1] * 5, seeds=range(10, 15))
    (row,) = summarize_paired(ref + few, ("hzd-library", "on"))
    assert row["pairs"] == 5 and row["only_agent"] == 5 and row["verdict"] == "no difference"
    assert summarize_paired(better, ("hzd-library", "on")) == []   # no reference: no rows
    other = [dict(r, payload_kg=r["payload_kg"] + 1.0) for r in better]
    with pytest.raises(ValueError, match="not the same episode"):
        summarize_paired(ref + other, ("hzd-library", "on"))


def test_paired_differences_of_the_gaits_are_over_the_pairs_both_succeed_in():
    # Seeds 0-3 both succeed; the agent alone on 4, the reference alone on 5.
    wins_ref, wins_agent = [1, 1, 1, 1, 0, 1], [1, 1, 1, 1, 1, 0]
    cot_ref, cot_agent = [0.6, 0.6, 0.7, 0.7, 9.0, 0.5], [0.7, 0.7, 0.8, 0.8, 0.1, 9.0]
    ref = [dict(r, cost_of_transport=c, steps_completed=10.0 * w, landing_error_mean_m=0.01)
           for r, c, w in zip(_paired_records("hzd-library", wins_ref), cot_ref, wins_ref,
                              strict=True)]
    agent = [dict(r, cost_of_transport=c, steps_completed=10.0 * w, landing_error_mean_m=None
                  if s == 0 else 0.02)
             for s, (r, c, w) in enumerate(zip(_paired_records("ppo:a.zip", wins_agent),
                                               cot_agent, wins_agent, strict=True))]
    (row,) = summarize_paired(ref + agent, ("hzd-library", "on"))
    # CoT: only seeds 0-3 (the failed episodes' 9.0 never enter), each +0.1.
    assert row["cost_of_transport_diff_pairs"] == 4
    assert row["cost_of_transport_diff"] == pytest.approx(0.1)
    lo, hi = row["cost_of_transport_diff_ci95"]
    assert lo == pytest.approx(0.1) and hi == pytest.approx(0.1)
    # Stones: every pair (+10 on seed 4, -10 on seed 5).
    assert row["steps_completed_diff_pairs"] == 6 and row["steps_completed_diff"] == 0.0
    # A value one record lacks drops the pair; none at all gives None, printed "-".
    assert row["landing_error_mean_m_diff_pairs"] == 3
    assert row["landing_error_mean_m_diff"] == pytest.approx(0.01)
    assert row["min_landing_margin_m_diff"] is None
    table = Evaluation.from_records({"seed": 0, "reference": ["hzd-library", "on"]},
                                    ref + agent).format_paired()
    assert "+0.1000 [0.1000, 0.1000]" in table and "CoT diff, both succeed" in table


def test_mcnemar_exact_against_the_binomial_test():
    from scipy.stats import binomtest

    for b, c in ((0, 0), (3, 0), (7, 2), (2, 9), (15, 15), (40, 25)):
        expected = 1.0 if b + c == 0 else binomtest(b, b + c, 0.5).pvalue
        assert mcnemar_exact(b, c) == pytest.approx(expected, rel=1e-9)
    with pytest.raises(ValueError, match="only_a"):
        mcnemar_exact(-1, 2)


def test_merged_evaluations_report_and_refuse_an_episode_twice(tmp_path, capsys):
    ref = _paired_records("hzd-library", [1, 0, 1, 0, 0, 0])
    learned = _paired_records("ppo:a.zip", [1, 1, 1, 1, 1, 0], "predictive")
    first = Evaluation.from_records({"seed": 0}, ref)
    second = Evaluation.from_records({"seed": 0, "groups": {}}, learned)
    merged = Evaluation.merge([first, second])
    assert len(merged.records) == 12 and merged.settings["reference"] == ["hzd-library", "on"]
    (row,) = merged.paired
    assert (row["only_agent"], row["only_reference"]) == (3, 0)
    assert "3 / 0" in merged.format_paired() and "no difference" in merged.format_paired()
    with pytest.raises(ValueError, match="two evaluations"):
        Evaluation.merge([first, first])
    paths = [ev.write_json(tmp_path / f"{i}.json") for i, ev in enumerate((first, second))]
    assert main(["report", *map(str, paths), "--markdown", str(tmp_path / "r.md"),
                 "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "McNemar" in out and "hzd-library (on)" in out
    assert Evaluation.read_json(tmp_path / "r.json").paired == merged.paired
    assert "both / only agent" in (tmp_path / "r.md").read_text()
    with pytest.raises(SystemExit) as exc:
        main(["report", str(paths[0]), str(paths[0])])
    assert exc.value.code == 2


def test_json_csv_plots_and_the_report_read_back(result, tmp_path):
    data = json.loads(result.write_json(tmp_path / "eval.json").read_text())
    assert data["settings"]["episode_seeds"] == episode_seeds(7, 2)
    assert len(data["records"]) == 8 and len(data["table"]) == len(result.table)
    again = Evaluation.read_json(tmp_path / "eval.json")
    assert again.table == result.table and again.records == result.records
    with result.write_csv(tmp_path / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(result.table)
    assert {"success_ci95_low", "success_ci95_high", "terminations"} <= set(rows[0])
    paths = result.plot(tmp_path / "plots")
    assert len(paths) == len(METRICS) + 3 and all(p.stat().st_size > 0 for p in paths)


def test_agent_specs_of_the_library_and_the_learned_residuals(library_policy):
    assert isinstance(make_agent("hzd-library"), GaitLibraryAgent)
    assert isinstance(make_agent("hzd"), HZDAgent)
    random_residual = make_agent("random-residual-library", seed=1)
    assert isinstance(random_residual.base, GaitLibraryAgent)
    assert random_residual.config.residual_scale == 0.1
    assert learned_spec("ppo-residual-library:x/p.zip") == ("ppo:x/p.zip", "library")
    assert learned_spec("sac:p.zip") == ("sac:p.zip", None)
    assert isinstance(make_agent("ppo").base, HZDAgent)
    # A residual runs on the base it was trained on, whatever the spec's name says.
    assert isinstance(make_agent(f"ppo:{library_policy}").base, GaitLibraryAgent)
    assert isinstance(make_agent(f"ppo-residual-library:{library_policy}").base,
                      GaitLibraryAgent)
    assert isinstance(make_agent("ppo-residual-library").base, GaitLibraryAgent)  # shipped
    with pytest.raises(ValueError, match="names a residual on the library, but the policy "
                                         "is residual on the hzd"):
        make_agent(f"ppo-residual-library:{SHIPPED_POLICY}")


def test_predictive_filter_verifies_each_agent_as_it_acts(library_policy):
    """A residual on the library holds its deviation from the backup over its policy
    step, the library agent a zero one, other agents their torque."""
    def task(agent, policy=None, authority="predictive", gaits="library", accept=None):
        return EpisodeTask(agent=agent, filter_on=True, episode=0, seed=0, scenario="random",
                           physics="hybrid", payload_range=(0.0, 15.0), n_stones=2,
                           max_seconds=1.0, policy=policy, authority=authority, gaits=gaits,
                           accept=accept)

    residual = filter_config(task(f"ppo:{library_policy}", read_policy(f"ppo:{library_policy}")))
    assert residual.authority == PredictiveConfig(hold="deviation", verify_ticks=10)

    def hold(t):
        return filter_config(t).authority.hold

    assert hold(task("ppo", read_policy("ppo"))) == "action"  # on one gait
    assert hold(task("hzd-library")) == "deviation"
    assert hold(task("random")) == "action"
    assert hold(task("random-residual-library")) == "deviation"
    assert filter_config(task("hzd-library", authority="tube")).authority == TubeConfig()
    assert [filter_label(c) for c in (None, FilterConfig(), residual)] == [
        "off", "on", "predictive"]
    family = filter_config(task("random", authority="tube", gaits="family"))
    assert family.gaits == "family" and filter_label(family) == "family"
    # Another acceptance rule or horizon is another configuration, by name.
    assert filter_label(FilterConfig(authority=PredictiveConfig(
        accept="lands", verify_stones=2))) == "predictive (lands, 2 stones)"
    # An evaluation's rule replaces the default and a policy's trained one alike.
    for t in (task("hzd", accept="margin"),
              task(f"ppo:{library_policy}", read_policy(f"ppo:{library_policy}"), accept="margin")):
        assert filter_config(t).authority.accept == "margin"
        assert filter_label(filter_config(t)) == "predictive (margin, planner's horizon)"
    assert filter_config(task(f"ppo:{library_policy}", read_policy(f"ppo:{library_policy}"),
                              accept="margin")).authority.hold == "deviation"
    tasks = episode_tasks(EvaluationConfig(("hzd",), ("on", "predictive"), episodes=1,
                                           accept="margin"), {})
    assert {k[1]: t.accept for k, t in tasks.items()} == {"on": None, "predictive": "margin"}
    with pytest.raises(ValueError, match="authority"):
        task("hzd", authority="always")
    with pytest.raises(ValueError, match="accept"):
        task("hzd", accept="always")
    with pytest.raises(ValueError, match="accept"):
        EvaluationConfig(("hzd",), accept="sometimes")
    with pytest.raises(ValueError, match="'predictive' filter mode"):
        EvaluationConfig(("hzd",), ("on", "off"), accept="margin")
    # The planning models replace the backup planner's, whatever its gaits and rule.
    three = EvaluationConfig(("hzd",), ("on", "off", "family", "predictive"), episodes=1,
                             planning_payloads=[0, 7.5, 15])
    for (_, mode, _, _), t in episode_tasks(three, {}).items():
        if mode == "off":
            assert t.planning_payloads is None
            continue
        planner = filter_config(t).backup_planner
        assert planner.payloads == (0.0, 7.5, 15.0)
        assert filter_label(filter_config(t)) == {
            "on": "on", "family": "family", "predictive": "predictive"}[mode] + \
            ", models 0/7.5/15 kg"
        assert planner.widen == (FilterConfig(gaits=t.gaits).backup_planner.widen)
    for bad in ([], [0.0, 20.0], [float("nan")]):
        with pytest.raises(ValueError, match="planning_payloads"):
            EvaluationConfig(("hzd",), planning_payloads=bad)


def test_rejects_unknown_agents_modes_and_groups():
    with pytest.raises(ValueError, match="unknown agent"):
        EvaluationConfig(["mpc"], episodes=1)
    with pytest.raises(ValueError, match="filter modes"):
        EvaluationConfig(["hzd"], filter_modes=("maybe",), episodes=1)
    with pytest.raises(ValueError, match="two or more learned"):
        EvaluationConfig(["hzd"], groups={"g": ["ppo", "hzd"]}, episodes=1)


def test_learned_agent_is_evaluated_like_the_hzd_agents():
    res = evaluate(EvaluationConfig(["hzd", "ppo"], filter_modes=("on",), episodes=2,
                                    max_seconds=0.2), workers=2, progress=False)
    episodes = _by_episode(res.records)
    assert all(len(set(same)) == 1 for same in episodes.values())
    assert {r["agent"] for r in res.records} == {"hzd", "ppo"}


def test_ray_backend_gives_the_local_results():
    config = EvaluationConfig(["hzd"], filter_modes=("off",), episodes=2, max_seconds=0.2)
    ray_res = evaluate(config, workers=2, backend="ray", progress=False)
    local = evaluate(config, workers=1, progress=False)
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in ray_res.records] == [
        {k: v for k, v in r.items() if k not in drop} for r in local.records]


def test_cli_evaluate_options_parse():
    args = build_parser().parse_args(
        ["evaluate", "--agents", "hzd,hzd-library", "--report", "full",
         "--policy-group", "ppo3=ppo:a.zip,ppo:b.zip,ppo:c.zip",
         "--policy-group", "sac2=sac:a.zip, sac:b.zip"])
    assert args.report == "full"
    assert dict(args.policy_group) == {"ppo3": ("ppo:a.zip", "ppo:b.zip", "ppo:c.zip"),
                                       "sac2": ("sac:a.zip", "sac:b.zip")}
    assert build_parser().parse_args(["evaluate"]).report == "compact"


@pytest.mark.parametrize("argv", [["--policy-group", "ppo:a.zip,ppo:b.zip"],
                                  ["--policy-group", "g=ppo:a.zip"],
                                  ["--policy-group", "g=hzd,ppo:a.zip"],
                                  ["--report", "long"]])
def test_cli_evaluate_refuses_bad_options(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert argv[0] in err and len(err.strip().splitlines()) == 1


def test_cli_evaluate_writes_json_and_csv(tmp_path, capsys):
    code = main(["evaluate", "--agents", "hzd", "--filter", "off", "--episodes", "1",
                 "--max-seconds", "0.2", "--scenario", "paper", "--payload-range", "5:5",
                 "--json", str(tmp_path / "e.json"), "--csv", str(tmp_path / "e.csv"),
                 "--markdown", str(tmp_path / "e.md"), "--quiet"])
    assert code == 0
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["records"][0]["payload_kg"] == 5.0
    assert (tmp_path / "e.csv").is_file()
    assert (tmp_path / "e.md").read_text().startswith("| agent | filter |")
    out = capsys.readouterr().out
    assert "success" in out and "Wilson" in out and "5-10 kg" in out


def test_short_names_tell_runs_of_one_study_apart():
    assert short_name("ppo:runs/train/s0/ppo_residual.zip") == "ppo:s0/ppo_residual.zip"
    assert short_name("ppo:p.zip") == "ppo:p.zip" and short_name("hzd-library") == "hzd-library"
