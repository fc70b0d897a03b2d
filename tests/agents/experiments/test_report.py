"""The evaluation report's figures: short labels, the shared fields in the title."""

from agents.experiments.report import Evaluation
from agents.experiments.summary import METRICS


def _record(agent, filter_, physics, seed):
    return {"agent": agent, "filter": filter_, "physics": physics, "scenario": "random",
            "difficulty": "hard", "feasible": None, "seed": seed, "payload_kg": 2.0 + seed,
            "success": seed % 2 == 0, "termination": "fall", "start_window_m": [0.4, 0.5],
            "landing_errors_m": [0.01 * seed], "landing_margins_m": [0.01],
            "min_landing_margin_m": 0.01, "min_barrier": 0.01,
            **{k: float(seed) for k, _, _ in METRICS}}


def test_plot_labels_name_what_differs_and_the_title_what_is_shared(tmp_path):
    records = [_record(a, f, "hybrid", s) for a in ("hzd-library", "ppo:runs/s0/p.zip")
               for f in ("on", "off") for s in range(3)]
    ev = Evaluation.from_records({"seed": 0}, records)
    labels, shared = ev.plot_labels()
    assert labels == ["hzd-library, on", "hzd-library, off", "ppo:s0/p.zip, on",
                      "ppo:s0/p.zip, off"]
    assert shared == "hybrid, random, difficulty hard"
    one = Evaluation.from_records({"seed": 0}, [r for r in records if r["filter"] == "on"
                                                and r["agent"] == "hzd-library"])
    assert one.plot_labels() == (["hzd-library"], "on, hybrid, random, difficulty hard")
    paths = ev.plot(tmp_path)
    assert len(paths) == len(METRICS) + 3 and all(p.stat().st_size > 0 for p in paths)
